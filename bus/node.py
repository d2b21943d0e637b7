"""What a node offers the runner (:mod:`diffmas.bus.runner`): one base class, :class:`Node`.

Every node class the runner serves (the plant's, the agent's, the recorder's, the view's)
inherits :class:`Node`, so the runner reads each capability directly and mypy checks
every one of them against it.  A node keeps only the handlers it subscribed when it was
built; the members below are what the runner's own thread reads and calls.
"""

from __future__ import annotations

IDLE_WAKE = 0.5
"""Seconds between wake-ups of the main thread of a node without timers (an agent, the
router): it only watches for the end — Shutdown and readiness wake it at once, and with
hundreds of agents on one machine a short wake-up period would cost CPU for nothing."""


class Node:
    """A node under :func:`diffmas.bus.runner.serve`: its handlers on the bus, and these.

    The defaults are a node that never finishes of itself (it runs until Shutdown, a
    signal or its deadline), with no timers and no handshake.  The data members are
    read-only properties here: a node may override one with a property, or keep it as a
    plain attribute — then with a value at class level too (``finished: bool = False``),
    which hides the property so that the node can assign it.
    """

    @property
    def finished(self) -> bool:
        """Its part of the run is over (with ``exit_when_finished`` the runner ends once
        every node it serves is finished)."""
        return False

    @property
    def welcomed(self) -> bool:
        """Its ``ready`` token may go up: a node with a handshake is welcomed by its peer
        (an agent by the plant), the plant once it has admitted every robot."""
        return True

    @property
    def refused(self) -> str | None:
        """Why its peer refused it (the runner then ends the process with status 1), or None."""
        return None

    @property
    def poll_interval(self) -> float:
        """Longest wall time (s) the runner may wait between two calls of :meth:`poll`
        (the runner waits the shortest of its nodes')."""
        return IDLE_WAKE

    def announce(self) -> None:
        """Called once, under the bus lock, when the peers' ``alive`` tokens are seen (an
        agent says Hello): from then on the runner waits for :attr:`welcomed`."""

    def poll(self, now: float) -> None:
        """Called under the bus lock with the wall time (s, ``time.monotonic``) on every
        turn of the runner's loop, at least every :attr:`poll_interval`: its timers."""

    def reject(self, key: str) -> None:
        """A payload on ``key``, a key the runner heard for this node (``launcher/shutdown``),
        was not the message it must be: count it with those the node itself refused."""


__all__ = ["IDLE_WAKE", "Node"]
