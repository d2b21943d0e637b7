"""The run's PNGs, drawn by a plot worker: a process forked before the run starts that
imports matplotlib while the nodes start and the run goes, then draws from the metrics.

Importing matplotlib costs about as much as a small run's simulation; in a worker it runs
on another core beside the run instead of after it (or, on a thread, against the launcher's
GIL). The worker is forked from the warm parent while it has no thread of its own; when the
parent already has one, the plots are drawn in the parent instead (never fork a threaded
process).
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
from pathlib import Path
from typing import Any

from .procs import Child, Supervisor
from .scenario import Scenario


def write_run_plots(metrics: dict[str, Any], s: Scenario, out: Path) -> None:
    """``pollution.png``, ``trajectories.png`` and, with obstacles, the obstacle plots in ``out``."""
    from .obstacle_plots import plot_obstacles
    from .plots import plot_pollution, plot_trajectories

    plot_pollution(metrics, out / "pollution.png")
    plot_trajectories(metrics, [src.position for src in s.plant.sources], out / "trajectories.png")
    plot_obstacles(metrics, s, out)


class PlotWorker:
    """A forked process that draws one run's plots once :meth:`draw` hands it the metrics.

    The metrics go over a pipe (pickled); closing the pipe without metrics (:meth:`close`,
    a failed run) ends the worker with nothing drawn.
    """

    DRAW_TIMEOUT = 600.0
    """Wall seconds the worker may take to draw once it has the metrics."""

    END = ((signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0))
    """How :meth:`close` ends a worker still importing or drawing: nothing of it is needed."""

    def __init__(self, s: Scenario, out: Path) -> None:
        r, w = os.pipe()
        self._sup = Supervisor(log=lambda msg: None)

        def target() -> int:
            os.close(w)
            from .plots import load_matplotlib

            load_matplotlib()
            from . import obstacle_plots  # noqa: F401  - imported while the run goes

            with os.fdopen(r, "rb") as fh:
                data = fh.read()
            if data:
                write_run_plots(pickle.loads(data), s, out)
            return 0

        self._child: Child = self._sup.spawn("plots", target)
        os.close(r)
        self._w: int | None = w

    def draw(self, metrics: dict[str, Any]) -> bool:
        """Hand over ``metrics`` and wait for the PNGs; True once the worker wrote them."""
        assert self._w is not None, "draw() is called once"
        with os.fdopen(self._w, "wb") as fh:
            self._w = None
            fh.write(pickle.dumps(metrics, protocol=pickle.HIGHEST_PROTOCOL))
        if not self._sup.wait(self.DRAW_TIMEOUT, [self._child]):
            self._sup.shutdown(0.0, [self._child], self.END)
            return False
        return self._child.status == 0

    def close(self) -> None:
        """End the worker without drawing, at once (no-op once it has drawn)."""
        if self._w is not None:
            os.close(self._w)
            self._w = None
        self._sup.shutdown(0.0, [self._child], self.END)


def start_plot_worker(s: Scenario, out: Path) -> PlotWorker | None:
    """A :class:`PlotWorker` for the run, or None when this process has threads (the
    plots are then drawn in this process with :func:`write_run_plots`)."""
    if threading.active_count() > 1:
        return None
    return PlotWorker(s, out)
