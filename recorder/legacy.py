"""Reading recordings of earlier versions of the protocol (pure).

**Counters.**
The counters of :mod:`diffmas.plant.radio` used to be named otherwise in the recorded
messages: ``sent`` was the transmitted count in :class:`Status`, :class:`CommDiag` and
:class:`CommTotals` but the offered count in :class:`LinkCounts`; ``sent_by`` and
``samples_sent`` were ``transmitted_by`` and ``samples_offered``; :class:`Done` repeated
the transmitted, heard and offered totals as ``sent``, ``heard``, ``owed`` beside
``comm``.  The nodes refuse a payload with an unknown field, so a recording of that
time is rewritten to the names of this version as it is read — by ``diffmas analyze``
(metrics.json) and by the radio's report (:mod:`diffmas.recorder.commdiag`).  A payload already
in this version's names is returned as it is (same bytes).

**Two messages a tick.**  Protocol version 1 gave each agent its tick in two messages: the
shared :class:`diffmas.bus.messages.Tick` on ``clock/tick`` (readings, manifest) and its own
:class:`BodyState` on ``agent/<id>/state`` (odometry, the beacons heard as a list of
:class:`diffmas.bus.messages.Beacon`, keyed-transport fields, obstacles).  :func:`agent_tick`
joins the two into the one :class:`diffmas.bus.messages.AgentTick` this version's agent takes,
the same numbers bit for bit (``diffmas openloop`` of an old recording);
:func:`is_state_key` tells the old per-robot key (the Foxglove views of such a file).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

import msgspec
import numpy as np
from msgspec import Meta

from diffmas.bus.keys import Keys
from diffmas.bus.messages import (
    AgentId,
    AgentTick,
    Beacon,
    CommDiag,
    Done,
    Message,
    ObstacleState,
    SimTime,
    Status,
    Tick,
    TickIndex,
    Vec2,
    pack_floats,
    pack_ids,
)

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


def is_state_key(keys: Keys, key: str) -> bool:
    """Whether ``key`` is a protocol version 1 ``agent/<id>/state`` key of this run."""
    agent = keys.agent_of(key)
    return agent is not None and key == keys.state_v1(agent)


class BodyState(Message, frozen=True):
    """Protocol version 1, plant → agent (``agent/<id>/state``): the robot's odometry at a
    tick and the beacons its radio heard, one struct each (with the tick's readings on
    ``clock/tick``).  Read from old recordings only."""

    tick: TickIndex
    t: SimTime
    agent: AgentId
    position: Vec2
    velocity: Vec2
    heard: tuple[Beacon, ...]
    expect: tuple[AgentId, ...] = ()
    expect_seq: tuple[Annotated[int, Meta(ge=0)], ...] = ()
    keep_from: Annotated[int, Meta(ge=0)] = 0
    transmit: bool = True
    obstacles: tuple[ObstacleState, ...] = ()


def agent_tick(tick: Tick, state: BodyState) -> AgentTick:
    """The :class:`AgentTick` a version-1 tick and robot state of the same tick amount to
    (ValueError if their ticks differ)."""
    if tick.tick != state.tick:
        raise ValueError(f"a tick {tick.tick} and a state of tick {state.tick} do not make one AgentTick")
    h = state.heard
    return AgentTick(tick=state.tick, t=state.t, agent=state.agent, position=state.position, velocity=state.velocity,
                     sensors=tick.sensors, heard_from=pack_ids(np.array([b.agent for b in h], dtype=np.int64)),
                     heard_seq=pack_ids(np.array([b.seq for b in h], dtype=np.int64)),
                     heard_t=pack_floats(np.array([b.t for b in h], dtype=float)),
                     heard_position=pack_floats(np.array([b.position for b in h], dtype=float).reshape(-1, 2)),
                     expect=pack_ids(np.array(state.expect, dtype=np.int64)),
                     expect_seq=pack_ids(np.array(state.expect_seq, dtype=np.int64)), keep_from=state.keep_from,
                     transmit=state.transmit, obstacles=state.obstacles)
