"""Counting what a node refuses: payloads that do not decode, or do not fit the run.

A malformed message on the bus is counted and skipped, never fatal to a node.  Each
node keeps one :class:`Rejects`; the count is per key *kind* (``clock/tick``,
``agent/*/cmd``: agent ids folded, so a flood of bad keys cannot grow the table) and
is reported at the end of the run in a :class:`diffmas.bus.messages.Rejected` message on
``diag/rejected`` (``metrics.json`` → ``rejected``).
"""

from __future__ import annotations

from typing import TypeVar

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Message, Rejected
from diffmas.bus.transport import Bus

M = TypeVar("M", bound=Message)


class Rejects:
    """Per-kind counts of the payloads one node refused."""

    def __init__(self, keys: Keys, node: str) -> None:
        """``node``: the reporting node, "role/id" (e.g. "agent/3", "plant/0")."""
        self.keys, self.node = keys, node
        self.by_kind: dict[str, int] = {}

    def count(self, key: str) -> None:
        kind = self.keys.kind(key)
        self.by_kind[kind] = self.by_kind.get(kind, 0) + 1

    def decode(self, cls: type[M], key: str, payload: bytes) -> M | None:
        """``payload`` as ``cls``, or None (counted) if it is not one."""
        try:
            return codec.decode(cls, payload)
        except codec.MessageError:
            self.count(key)
            return None

    @property
    def total(self) -> int:
        return sum(self.by_kind.values())

    def report(self) -> Rejected:
        return Rejected(node=self.node, total=self.total, by_kind=dict(sorted(self.by_kind.items())))

    def publish(self, bus: Bus) -> None:
        """Publish the report on ``diag/rejected`` (once a node's part of the run is over)."""
        bus.publish(self.keys.rejected, codec.encode(self.report()))
