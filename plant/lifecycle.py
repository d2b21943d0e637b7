"""The plant node's lifecycle: one state, and the transitions it may take (pure).

A run goes ``WAITING → RUNNING → FINISHED``:

- ``WAITING``: the node is up and gathers the ``ready`` tokens of the nodes it must see
  (the ``expect`` list, given or taken from the launcher's Start) before tick 0;
- ``RUNNING``: the plant advances and publishes ticks; commands are taken;
- ``FINISHED``: Done is published; every later command is refused.

No other transition exists (a finished run does not restart, a run does not finish
before it began); asking for one raises :class:`LifecycleError`, which is a bug in the
node, never a bad message (messages that do not fit the state are counted and refused
by the node before it asks).
"""

from __future__ import annotations

from enum import Enum


class Phase(Enum):
    WAITING = "waiting"
    RUNNING = "running"
    FINISHED = "finished"


ALLOWED: dict[Phase, frozenset[Phase]] = {
    Phase.WAITING: frozenset({Phase.RUNNING}),
    Phase.RUNNING: frozenset({Phase.FINISHED}),
    Phase.FINISHED: frozenset(),
}
"""State → the states it may go to."""


class LifecycleError(RuntimeError):
    """A transition :data:`ALLOWED` does not list."""


class Lifecycle:
    """The current :class:`Phase` and every phase so far (``history``, in order)."""

    def __init__(self) -> None:
        self.phase = Phase.WAITING
        self.history: list[Phase] = [Phase.WAITING]

    def to(self, phase: Phase) -> None:
        """Go to ``phase``; :class:`LifecycleError` unless :data:`ALLOWED` from the current one."""
        if phase not in ALLOWED[self.phase]:
            raise LifecycleError(f"plant lifecycle: {self.phase.value} → {phase.value} is not allowed")
        self.phase = phase
        self.history.append(phase)

    @property
    def waiting(self) -> bool:
        return self.phase is Phase.WAITING

    @property
    def running(self) -> bool:
        return self.phase is Phase.RUNNING

    @property
    def finished(self) -> bool:
        return self.phase is Phase.FINISHED
