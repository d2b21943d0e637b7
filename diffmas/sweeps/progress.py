"""The sweep's progress line (runs done / running / failed, ETA) and its closing summary.

One object counts what the runners (local forks or Dask workers) report; it prints a
line on every change: ``[3/9] 4x4 mobile: 16 agents, 12.3 s | 2 running, 0 failed,
ETA 0:41``. The ETA is the runs still to do over the rate runs have finished at in this
sweep (so it includes the parallelism and the machine's load); none before the first
run finishes.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def _clock(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """Counts of one sweep's runs; ``say`` gets each progress line (stderr, or nothing with --quiet).

    ``total`` counts every planned run, ``skipped`` those ``--resume`` found finished.
    """

    def __init__(self, total: int, say: Callable[[str], None], skipped: int = 0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total = total
        self.skipped = skipped
        self.done = skipped
        self.failed: dict[str, str] = {}
        self.retried: dict[str, int] = {}
        self.running: set[str] = set()
        self.say = say
        self._clock = clock
        self._t0 = clock()

    def eta(self) -> float | None:
        """Seconds until every run is through, at this sweep's rate so far (None before any finished)."""
        finished_here = self.done - self.skipped + len(self.failed)
        if finished_here <= 0:
            return None
        left = self.total - self.done - len(self.failed)
        return left * (self._clock() - self._t0) / finished_here

    def status(self) -> str:
        eta = self.eta()
        return (f"{len(self.running)} running, {len(self.failed)} failed"
                + ("" if eta is None or self.done + len(self.failed) == self.total else f", ETA {_clock(eta)}"))

    def started(self, name: str) -> None:
        self.running.add(name)

    def stopped(self, name: str) -> None:
        """A run's attempt ended without a result (it may be retried)."""
        self.running.discard(name)

    def retry(self, name: str, why: str) -> None:
        self.running.discard(name)
        self.retried[name] = self.retried.get(name, 0) + 1
        self.say(f"  {name}: {why}; starting it again | {self.status()}")

    def finished(self, name: str, what: str) -> None:
        self.running.discard(name)
        self.done += 1
        self.say(f"  [{self.done}/{self.total}] {what} | {self.status()}")

    def fail(self, name: str, why: str) -> None:
        self.running.discard(name)
        self.failed[name] = why
        self.say(f"  {name}: {why} | {self.status()}")

    def summary(self) -> list[str]:
        """The closing lines: retries and failures (each failed run named, with why)."""
        ran = self.total - self.skipped
        lines = [f"{self.done - self.skipped} of {ran} runs finished"
                 + (f" ({self.skipped} already finished, skipped by --resume)" if self.skipped else "")
                 + f"; retries: {sum(self.retried.values())}"
                 + (" (" + ", ".join(f"{k} x{v}" for k, v in sorted(self.retried.items())) + ")"
                    if self.retried else "")
                 + f"; failed: {len(self.failed)}"]
        lines += [f"  failed: {name}: {why}" for name, why in self.failed.items()]
        return lines
