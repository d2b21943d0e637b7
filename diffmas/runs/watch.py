"""What the launcher hears of each robot's fate and says on the console.

:class:`RobotWatch` follows the plant's Welcomes (who is admitted, who refused and why)
and its Notices (commands refused, robots dropped), logging one line per drop and the
first refused command of each robot as they happen; :func:`outcome_line` is the run's
last line: how it ended.
"""

from __future__ import annotations

from collections.abc import Callable

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Done, Notice, Welcome
from diffmas.bus.transport import Bus

PREFIX = "diffmas run: "


class RobotWatch:
    """Robot → what the plant said of it, filled by the bus handlers.

    ``log`` gets each console line (drops, first refusals), without a trailing newline.
    """

    def __init__(self, bus: Bus, keys: Keys, log: Callable[[str], None]) -> None:
        self.log = log
        self.refused: dict[int, str] = {}
        """Robot → why the plant refused it (its Hello, or a ready token with none); a
        later acceptance removes it."""
        self.accepted: set[int] = set()
        """Robots the plant welcomed (and did not refuse since)."""
        self.dropped: dict[int, Notice] = {}
        """Robot → the notice that dropped it."""
        self.refused_commands: dict[int, Notice] = {}
        """Robot → the first notice of a refused command of its."""
        bus.subscribe(keys.all_welcomes, self._on_welcome)
        bus.subscribe(keys.all_notices, self._on_notice)

    def _on_welcome(self, key: str, payload: bytes) -> None:
        try:
            w = codec.decode(Welcome, payload)
        except codec.MessageError:
            return  # the collector's report counts the node's rejects; this is only a view
        if w.accepted:
            self.refused.pop(w.agent, None)
            self.accepted.add(w.agent)
        else:
            self.refused[w.agent] = w.reason
            self.accepted.discard(w.agent)

    def _on_notice(self, key: str, payload: bytes) -> None:
        try:
            n = codec.decode(Notice, payload)
        except codec.MessageError:
            return
        if n.kind == "dropped" and n.agent not in self.dropped:
            self.dropped[n.agent] = n
            self.log(f"{PREFIX}robot {n.agent} dropped at tick {n.tick} (t = {n.t:.3f} s): {n.reason}")
        elif n.kind == "refused" and n.agent not in self.refused_commands:
            self.refused_commands[n.agent] = n
            self.log(f"{PREFIX}robot {n.agent}: a command was refused at tick {n.tick} (t = {n.t:.3f} s): "
                     f"{n.reason}")

    def why_not_ready(self, robot: int, token_up: bool) -> str:
        """Why ``robot`` did not join, in words, from what the plant said of it."""
        if robot in self.refused:
            return f"refused: {self.refused[robot]}"
        if token_up and robot not in self.accepted:
            return "its ready token is up but the plant heard no Hello"
        if robot in self.accepted:
            return "welcomed, but its ready token never came"
        return "its agent never said Hello"


def outcome_line(done: Done | None, error: str | None = None, interrupted: bool = False) -> str:
    """The run's last console line: ``done``, ``done with faults: ...`` (each robot
    dropped, with tick and why), ``failed: <error>`` or ``interrupted``."""
    if interrupted:
        return f"{PREFIX}interrupted"
    if error is not None:
        return f"{PREFIX}failed: {error}"
    if done is None:
        return f"{PREFIX}failed: the run ended without the plant's Done"
    if done.reason.startswith("fault: "):
        return f"{PREFIX}failed: a controller fault stopped the run at t = {done.t:.6g} s: {done.reason[7:]}"
    if done.dropped:
        faults = "; ".join(f"robot {r} dropped at tick {tick} ({done.dropped_why.get(r, 'dropped')})"
                           for r, tick in sorted(done.dropped.items(), key=lambda kv: int(kv[0])))
        return f"{PREFIX}done with faults: {faults}"
    return f"{PREFIX}done"
