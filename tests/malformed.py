"""Malformed payloads for every key a node of a run subscribes to (robustness tests).

:func:`malformed` returns a deterministic list of (key, payload) from a seed.  It is
independent of the code under test: every payload is built here from bytes and JSON
written by hand — a fixed :data:`CORPUS` that no message type accepts, plus generated
cases — and none is encoded by, or filtered through, the project's codec.  Each is
malformed for its key *by construction* (the reason is stated with each kind below):

- random bytes whose first byte (0x80-0xff) cannot start any JSON text;
- an entry of :data:`CORPUS` (JSON of the wrong shape, truncated or invalid JSON);
- a valid message of another type (:func:`sample_documents`): the message types
  forbid unknown fields, and each sample has a field the other types lack or lacks
  one they require;
- a message of the right type with one of its numbers replaced by NaN, ±Infinity or a
  literal out of float range (``1e999``), or, for a tick, a packed reading that is not
  finite; for an agent's tick also packed beacon columns that disagree in length, are
  not whole values, or hold a value that is not finite;
- a message of the right type with one field out of its range (:data:`OUT_OF_RANGE`);
- a valid message cut short (a strict prefix of a JSON object is not JSON);
- a few oversized (1 MB) ones (random bytes, or a number of a million digits).

So a run they are published into must behave exactly as a clean run, and each
subscriber must count every one it received as rejected (:func:`expected_rejects` says
how many each node must count).  ``tests/bus/test_malformed_corpus.py`` checks that the
decoder does reject each of them.
"""

from __future__ import annotations

import base64
import json
import random
from collections import Counter
from collections.abc import Iterable
from typing import Any

import numpy as np

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick, Tick

_NONFINITE = [b"NaN", b"Infinity", b"-Infinity", b"1e999", b"-1e999", b"nan", b"inf"]
OVERSIZED = 1 << 20

CORPUS: tuple[bytes, ...] = (
    b"", b" ", b"\n", b"[]", b"1", b"-0", b"1e999", b'"x"', b"null", b"true", b"[1,2,3]", b"{" * 2000, b"[" * 2000,
    b'{"tick":"a"}', b'{"tick":-1,"t":0}', b'{"t":NaN}', b'{"t":Infinity}', b'{"t":1e999}', b'{"reason":5}',
    b'{"no_such_field":1}', b'{"reason":"done"', b'{"reason":"done"}x', b"{}}", b'{"reason":"done",}',
    b"\xff\xfe{}", b'\xef\xbb\xbf{"reason":"\xff"}', b'{"reason":"\\ud800"', b"\x00",
    # a tick whose one packed reading (base64 of float64 little-endian) is NaN, +Infinity
    b'{"tick":3,"t":1.0,"live":[0],"sensors":"AAAAAAAA+H8="}', b'{"tick":3,"t":1.0,"live":[0],"sensors":"AAAAAAAA8H8="}',
    # ... and a tick whose readings are not whole float64 values (5 bytes)
    b'{"tick":3,"t":1.0,"live":[0],"sensors":"AAAAAAA="}',
    # an agent's tick whose one beacon's stamp is NaN; whose senders (2) and seqs (1) disagree;
    # whose senders column is 5 bytes (not whole uint32)
    b'{"tick":3,"t":1.0,"agent":0,"position":[0.5,0.5],"velocity":[0,0],"sensors":"","heard_from":"AQAAAA==",'
    b'"heard_seq":"AwAAAA==","heard_t":"AAAAAAAA+H8=","heard_position":"AAAAAAAA0D8AAAAAAADgPw=="}',
    b'{"tick":3,"t":1.0,"agent":0,"position":[0.5,0.5],"velocity":[0,0],"sensors":"","heard_from":"AQAAAAIAAAA=",'
    b'"heard_seq":"AwAAAA==","heard_t":"AAAAAAAA8D8=","heard_position":"AAAAAAAA0D8AAAAAAADgPw=="}',
    b'{"tick":3,"t":1.0,"agent":0,"position":[0.5,0.5],"velocity":[0,0],"sensors":"","heard_from":"AQAAAAA="}',
)
"""Payloads no message type accepts: not JSON, not an object, an unknown or mistyped
field, non-finite numbers (in JSON or packed), trailing bytes, cut short.  (``{}`` is not here: a Shutdown
has no required field, so ``{}`` is a valid one.)"""


def _packed(values: np.ndarray | list, dtype: str = "<f8") -> str:
    """Readings as :class:`diffmas.bus.messages.Tick` carries them — float64 little-endian, base64 —
    or another packed column of an agent's tick (``dtype`` "<u4": ids, seqs)."""
    return base64.b64encode(np.asarray(values, dtype=dtype).tobytes()).decode()


_COLUMNS = {"heard_from": "<u4", "heard_seq": "<u4", "heard_t": "<f8", "heard_position": "<f8"}
"""An agent's tick's packed beacon columns and their element types (docs/protocol.md)."""


def _bad_columns(doc: dict[str, Any], rng: random.Random) -> dict[str, Any]:
    """``doc`` (an agent's tick) with its beacon columns broken: of different lengths,
    not whole values, or holding a value that is not finite."""
    doc = dict(doc)
    k = rng.randint(1, 5)
    cols: dict[str, np.ndarray] = {"heard_from": np.arange(k), "heard_seq": np.full(k, 3), "heard_t": np.full(k, 1.0),
                                   "heard_position": np.full((k, 2), 0.5)}
    how = rng.randrange(3)
    name = rng.choice(sorted(_COLUMNS))
    if how == 0:  # one column one entry short
        cols[name] = cols[name][:-1]
    elif how == 1 and name in ("heard_t", "heard_position"):
        cols[name] = cols[name].astype(float)
        cols[name].flat[rng.randrange(cols[name].size)] = rng.choice([np.nan, np.inf, -np.inf])
    for n, values in cols.items():
        doc[n] = _packed(values, _COLUMNS[n])
    if how == 2 or (how == 1 and name not in ("heard_t", "heard_position")):  # bytes that are not whole values
        raw = base64.b64decode(doc[name])
        doc[name] = base64.b64encode(raw + b"\x00" * rng.randint(1, 3)).decode()
    return doc


def sample_documents(m: int) -> dict[str, dict[str, Any]]:
    """One valid message of each kind a node subscribes to, as a JSON document written
    out field by field (the schema of bus/messages.py, read by a person, not by code)."""
    return {
        "start": {"expect": ["agent/0"], "wall_time": 1.0},
        "tick": {"tick": 3, "t": 1.0, "live": [0, 1], "sensors": _packed(np.full(m, 0.5))},
        "agent_tick": {"tick": 3, "t": 1.0, "agent": 0, "position": [0.5, 0.5], "velocity": [0.0, 0.0],
                       "sensors": _packed(np.full(m, 0.5)), "heard_from": _packed([1], "<u4"),
                       "heard_seq": _packed([3], "<u4"), "heard_t": _packed([1.0]), "heard_position": _packed([0.25, 0.5])},
        "cmd": {"tick": 3, "t": 1.0, "agent": 0, "acceleration": [0.1, -0.2], "spray": 1.0, "target": [0.5, 0.5],
                "cell_size": 4, "heard": 1, "known": [1], "known_seq": [3], "radius": 0.5},
        "status": {"tick": 3, "t": [1.0, 1.002], "P": [2.0, 2.1], "traj_t": [1.0], "positions": [[[0.5, 0.5]]],
                   "sprayed": 0.3, "overdose": 0.0},
        "done": {"t": 5.0, "ticks": 23, "dropped": {}, "rejected": 0, "samples": 2501},
        "shutdown": {"reason": "done"},
        "diag": {"tick": 3, "t": 1.0, "transmitted": 2, "offered": 2, "delivered": 2, "dropped": 0, "in_flight": 0,
                 "links": {"src": [0], "dst": [1], "offered": [1], "delivered": [1], "dropped": [0]}, "agents": []},
        "rejected": {"node": "agent/0", "total": 1, "by_kind": {"clock/tick": 1}},
    }


OUT_OF_RANGE: dict[str, tuple[str, Any]] = {
    "start": ("expect", [3]), "tick": ("tick", -1), "agent_tick": ("agent", -1), "cmd": ("spray", -1.0),
    "status": ("tick", -1), "done": ("ticks", -1), "shutdown": ("reason", None), "diag": ("transmitted", -2),
    "rejected": ("total", -1),
}
"""Per kind, a field and a value outside what its type allows (negative counts, ticks,
ids and spray rates; a number or null where a string must be)."""


def _dump(doc: dict[str, Any]) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


def _nonfinite(doc: dict[str, Any], rng: random.Random, tick: int) -> bytes:
    """``doc`` (re-ticked to ``tick``) with one of its numbers replaced by a non-finite literal."""
    doc = dict(doc)
    if "tick" in doc:
        doc["tick"] = tick
    text = _dump(doc).decode()
    # every number token (strings start with a quote, so none is inside one)
    spots = [i for i in range(len(text) - 1) if text[i] in ":,[" and (text[i + 1].isdigit() or text[i + 1] == "-")]
    if not spots:  # a document without numbers (a Shutdown): add one it does not have
        return text.encode()[:-1] + b',"t":' + rng.choice(_NONFINITE) + b"}"
    i = rng.choice(spots) + 1
    j = i
    while j < len(text) and text[j] not in ",]}":
        j += 1
    return text[:i].encode() + rng.choice(_NONFINITE) + text[j:].encode()


def targets(keys: Keys, n_agents: int) -> list[tuple[str, str]]:
    """(key, kind) for every key kind nodes subscribe to; kind names a :func:`sample_documents`
    entry (None for ``diag/run``, which no node but the recorder decodes)."""
    out = [(keys.tick, "tick"), (keys.start, "start"), (keys.done, "done"), (keys.shutdown, "shutdown"),
           (keys.status, "status"), (keys.diag_comm, "diag"), (keys.rejected, "rejected"), (keys.run_info, "")]
    for i in range(n_agents):
        out += [(keys.cmd(i), "cmd"), (keys.agent_tick(i), "agent_tick")]
    return out


def malformed(keys: Keys, n_agents: int, n_ticks: int, m: int, count: int = 5000,
              seed: int = 0) -> list[tuple[str, bytes]]:
    """``count`` (key, payload) pairs spread over every key kind nodes subscribe to.

    ``m``: sensors per tick (a tick of the right size is the dangerous kind);
    ``n_ticks``: tick numbers drawn for the messages that carry one.
    """
    rng = random.Random(seed)
    docs = sample_documents(m)
    where = targets(keys, n_agents)
    out: list[tuple[str, bytes]] = []
    for k in range(count):
        key, own = where[k % len(where)]
        doc = docs.get(own)
        kind = k // len(where) % 6
        if k % 500 == 499:  # oversized: ten of them in 5000
            payload = (b'{"tick":1,"t":' + b"9" * OVERSIZED + b"}" if k % 1000 == 999
                       else bytes([rng.randrange(0x80, 0x100)]) + rng.randbytes(OVERSIZED - 1))
        elif kind == 0:
            n = rng.randint(0, 200)
            payload = bytes([rng.randrange(0x80, 0x100)]) + rng.randbytes(n) if n else b""
        elif kind == 1:
            payload = rng.choice(CORPUS)
        elif kind == 2:  # a valid message of another type
            payload = _dump(docs[rng.choice([d for d in docs if d != own])])
        elif kind == 3 and own == "tick" and rng.random() < 0.5:  # a packed reading that is not finite
            values = np.full(m, 0.5)
            values[rng.randrange(m)] = rng.choice([np.nan, np.inf, -np.inf])
            payload = _dump(dict(docs["tick"], tick=rng.randrange(max(1, n_ticks)), sensors=_packed(values)))
        elif kind == 3 and own == "agent_tick" and rng.random() < 0.5:  # packed beacons that are not columns
            payload = _dump(dict(_bad_columns(docs["agent_tick"], rng), tick=rng.randrange(max(1, n_ticks))))
        elif kind == 3 and doc is not None:  # right type, a non-finite number
            payload = _nonfinite(doc, rng, rng.randrange(max(1, n_ticks)))
        elif kind == 4 and doc is not None:  # right type, a field out of range
            field, value = OUT_OF_RANGE[own]
            payload = _dump(dict(doc, **{field: value}))
        else:  # a valid message cut short
            raw = _dump(doc if doc is not None else docs["tick"])
            payload = raw[:rng.randrange(len(raw))]
        out.append((key, payload))
    return out


def decodes(cls: type[codec.Message], payload: bytes) -> bool:
    """Whether a node would take ``payload`` as a ``cls`` (a tick: also its readings; an
    agent's tick: also its packed beacons)."""
    try:
        msg = codec.decode(cls, payload)
        if isinstance(msg, (Tick, AgentTick)):
            msg.readings()
        if isinstance(msg, AgentTick):
            msg.heard()
            msg.expected()
    except (codec.MessageError, ValueError):
        return False
    return True


def expected_rejects(keys: Keys, injected: Iterable[tuple[str, bytes]], n_agents: int,
                     runner: bool) -> dict[str, int]:
    """How many of ``injected`` each node must count as rejected ("plant/0", "agent/3",
    "launcher/0"); ``runner``: the nodes run under :func:`diffmas.bus.runner.serve` (real
    processes), which also guards ``clock/shutdown``."""
    per_key = Counter(key for key, _ in injected)
    shutdown = per_key[keys.shutdown] if runner else 0
    out = {"plant/0": per_key[keys.start] + sum(per_key[keys.cmd(i)] for i in range(n_agents)) + shutdown,
           "launcher/0": per_key[keys.status] + per_key[keys.done] + per_key[keys.rejected]}
    for i in range(n_agents):
        out[f"agent/{i}"] = per_key[keys.agent_tick(i)] + per_key[keys.done] + shutdown
    return out
