"""Reading recordings made before the radio counters took their names (pure).

The counters of :mod:`plant.radio` used to be named otherwise in the recorded
messages: ``sent`` was the transmitted count in :class:`Status`, :class:`CommDiag` and
:class:`CommTotals` but the offered count in :class:`LinkCounts`; ``sent_by`` and
``samples_sent`` were ``transmitted_by`` and ``samples_offered``; :class:`Done` repeated
the transmitted, heard and offered totals as ``sent``, ``heard``, ``owed`` beside
``comm``.  The nodes refuse a payload with an unknown field, so a recording of that
time is rewritten to the names of this version as it is read — by ``diffmas analyze``
(metrics.json) and by the radio's report (:mod:`recorder.commdiag`).  A payload already
in this version's names is returned as it is (same bytes).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgspec

from bus.messages import CommDiag, Done, Message, Status

_TOTALS = {"sent": "transmitted", "sent_by": "transmitted_by", "samples_sent": "samples_offered"}


def _rename(obj: dict[str, Any], names: dict[str, str]) -> bool:
    """Rename ``obj``'s keys old → new in place (a key already there wins); whether any was."""
    hit = False
    for old, new in names.items():
        if old in obj:
            value = obj.pop(old)
            obj.setdefault(new, value)
            hit = True
    return hit


def _status(obj: dict[str, Any]) -> bool:
    return _rename(obj, {"sent": "transmitted"})


def _comm_diag(obj: dict[str, Any]) -> bool:
    hit = _rename(obj, {"sent": "transmitted"})
    links = obj.get("links")
    return (_rename(links, {"sent": "offered"}) if isinstance(links, dict) else False) or hit


def _done(obj: dict[str, Any]) -> bool:
    old = {k: obj.pop(k) for k in ("sent", "heard", "owed") if k in obj}
    comm = obj.get("comm")
    if isinstance(comm, dict):
        return _rename(comm, _TOTALS) or bool(old)
    if comm is None and old:  # a Done from before the radio medium kept its totals
        sent, heard, owed = (old.get(k, 0) for k in ("sent", "heard", "owed"))
        if all(isinstance(v, int) for v in (sent, heard, owed)):
            obj["comm"] = {"transmitted": sent, "offered": owed, "delivered": heard, "dropped": max(owed - heard, 0)}
    return bool(old)


_UPGRADES: dict[type[Message], tuple[bytes, Callable[[dict[str, Any]], bool]]] = {
    Status: (b'"sent"', _status),
    CommDiag: (b'"sent"', _comm_diag),
    Done: (b'', _done),
}
"""Type → (a byte string every old payload of it holds, the rewrite of its decoded object)."""


def upgrade(cls: type[Message], payload: bytes) -> bytes:
    """``payload`` (a recorded ``cls``) in this version's field names.

    Anything that is not an older payload of ``cls`` — this version's, another type's,
    not JSON — comes back unchanged, for the decoder to judge."""
    rule = _UPGRADES.get(cls)
    if rule is None or rule[0] not in payload:
        return payload
    try:
        obj = msgspec.json.decode(payload)
    except (msgspec.DecodeError, RecursionError):  # RecursionError: nested deeper than msgspec reads
        return payload
    if not isinstance(obj, dict) or not rule[1](obj):
        return payload
    return msgspec.json.encode(obj)
