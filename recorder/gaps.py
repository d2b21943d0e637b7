"""Per-publisher sequence checking: what the recorder received versus what was sent.

Each bus message carries (publisher id, sequence number per key); a hole in a
publisher's numbers is a lost message.  ``first`` > 0 means the recorder joined
after that publisher had started (reported apart from gaps).
"""

from __future__ import annotations

from typing import Any


class SeqTracker:
    def __init__(self) -> None:
        # (key, publisher) -> [first, last, received, gaps, out_of_order]
        self.pubs: dict[tuple[str, int], list[int]] = {}
        self.unnumbered = 0

    def update(self, key: str, ident: tuple[int, int] | None) -> None:
        if ident is None:
            self.unnumbered += 1
            return
        self.number(key, ident[0], ident[1])

    def number(self, key: str, pub: int, seq: int) -> None:
        st = self.pubs.get((key, pub))
        if st is None:
            self.pubs[(key, pub)] = [seq, seq, 1, 0, 0]
            return
        st[2] += 1
        expected = st[1] + 1
        if seq == expected:
            st[1] = seq
        elif seq > expected:
            st[3] += seq - expected
            st[1] = seq
        else:
            st[4] += 1

    @property
    def gaps(self) -> int:
        return sum(st[3] for st in self.pubs.values())

    def summary(self) -> dict[str, Any]:
        return {
            "gaps": self.gaps,
            "out_of_order": sum(st[4] for st in self.pubs.values()),
            "missed_before_start": sum(st[0] for st in self.pubs.values()),
            "unnumbered": self.unnumbered,
            "publishers": [
                {"key": key, "publisher": f"{pub:016x}", "first": st[0], "last": st[1], "received": st[2],
                 "gaps": st[3], "out_of_order": st[4]}
                for (key, pub), st in sorted(self.pubs.items())
            ],
        }
