"""When what a collector holds of a run is complete: one rule for every node that gathers
the plant's reports — the launcher's :class:`diffmas.runs.collector.RunResult` and the
recorder (:class:`diffmas.recorder.node.RecorderNode`).

Delivery across two keys is not ordered, so the plant's Done may come before the last
status samples or obstacle frames it counts; a collector is complete once it holds them
all.  Each node that lived to the run's end also sends its report of what it refused
(``diag/rejected``); :func:`reporting_nodes` names the nodes whose report to wait for.
"""

from __future__ import annotations

from collections.abc import Iterable

from diffmas.bus.messages import Done


def plant_complete(done: Done | None, samples: int, obstacle_frames: int | None = None) -> bool:
    """The plant's Done is in (``done``), and every status sample it counts (``samples``:
    the P(t) samples held) and, when ``obstacle_frames`` is given (the frames held), every
    :class:`diffmas.bus.messages.ObstacleFrame` it counts."""
    return (done is not None and samples >= done.samples
            and (obstacle_frames is None or obstacle_frames >= done.obstacle_frames))


def reporting_nodes(agents: Iterable[int | str], done: Done | None) -> list[str]:
    """The nodes whose ``diag/rejected`` report a complete run holds: the plant and each of
    ``agents`` (robot ids) that the plant's Done does not count dropped (each node sends its
    report as its part of the run ends; the dead send none)."""
    dropped = done.dropped if done is not None else {}
    return ["plant/0", *(f"agent/{a}" for a in agents if str(a) not in dropped)]


__all__ = ["plant_complete", "reporting_nodes"]
