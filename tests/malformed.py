"""Malformed payloads for every key a node of a run subscribes to (robustness tests).

:func:`malformed` returns a deterministic list of (key, payload) from a seed: empty
payloads, random bytes, JSON of the wrong shape, valid messages of the *wrong* type for
the key, messages of the right type and real tick numbers whose numbers are NaN,
±Infinity or overflow (``1e999``), and a few oversized (1 MB) ones.  None of them is a
valid message for its key, so a run they are published into must behave exactly as a
clean run, and each subscriber must count every one it received as rejected.
:func:`expected_rejects` says how many each node must count.
"""

from __future__ import annotations

import json
import random
from collections import Counter
from typing import Iterable

import numpy as np

from bus import codec
from bus.catalog import type_for_key
from bus.keys import Keys
from bus.messages import (Beacon, BodyState, Command, CommDiag, Done, LinkCounts, Rejected, Shutdown, Start, Status,
                          Tick, pack_readings)

_NONFINITE = [b"NaN", b"Infinity", b"-Infinity", b"1e999", b"-1e999", b"nan", b"inf"]
OVERSIZED = 1 << 20


def _samples(m: int) -> dict[str, codec.Message]:
    """One valid message of each type, with real-looking tick numbers and sizes."""
    return {
        "start": Start(expect=("agent/0",), wall_time=1.0),
        "tick": Tick(tick=3, t=1.0, live=(0, 1), sensors=pack_readings(np.full(m, 0.5))),
        "state": BodyState(tick=3, t=1.0, agent=0, position=(0.5, 0.5), velocity=(0.0, 0.0),
                           heard=(Beacon(agent=1, seq=3, t=1.0, position=(0.25, 0.5)),)),
        "cmd": Command(tick=3, t=1.0, agent=0, acceleration=(0.1, -0.2), spray=1.0, target=(0.5, 0.5), cell_size=4,
                       heard=1, known=(1,), known_seq=(3,), radius=0.5),
        "status": Status(tick=3, t=(1.0, 1.002), P=(2.0, 2.1), traj_t=(1.0,), positions=(((0.5, 0.5),),),
                         sprayed=0.3, overdose=0.0),
        "done": Done(t=5.0, ticks=23, dropped={}, rejected=0, samples=2501),
        "shutdown": Shutdown(reason="done"),
        "diag": CommDiag(tick=3, t=1.0, transmitted=2, offered=2, delivered=2, dropped=0, in_flight=0,
                         links=LinkCounts(src=(0,), dst=(1,), offered=(1,), delivered=(1,), dropped=(0,)), agents=()),
        "rejected": Rejected(node="agent/0", total=1, by_kind={"clock/tick": 1}),
    }


def _nonfinite_variants(msg: codec.Message, rng: random.Random, tick: int) -> bytes:
    """``msg`` (re-ticked to ``tick``) with one of its numbers replaced by a non-finite literal."""
    doc = json.loads(codec.encode(msg))
    if "tick" in doc:
        doc["tick"] = tick
    text = json.dumps(doc, separators=(",", ":"))
    # every float-looking token: replace one at random
    spots = [i for i in range(len(text) - 1) if text[i] in ":,[" and (text[i + 1].isdigit() or text[i + 1] == "-")]
    if not spots:
        return text.encode()[:-1] + b',"t":NaN}'
    i = rng.choice(spots) + 1
    j = i
    while j < len(text) and text[j] not in ",]}":
        j += 1
    return text[:i].encode() + rng.choice(_NONFINITE) + text[j:].encode()


def malformed(keys: Keys, n_agents: int, n_ticks: int, m: int, count: int = 5000,
              seed: int = 0) -> list[tuple[str, bytes]]:
    """``count`` (key, payload) pairs spread over every key kind nodes subscribe to.

    ``m``: sensors per tick (a tick of the right size is the dangerous kind);
    ``n_ticks``: tick numbers drawn for the messages that carry one.
    """
    rng = random.Random(seed)
    samples = _samples(m)
    by_type = {type(v): v for v in samples.values()}
    targets = [keys.tick, keys.start, keys.done, keys.shutdown, keys.status, keys.diag_comm, keys.rejected,
               keys.diag("run")]
    for i in range(n_agents):
        targets += [keys.cmd(i), keys.state(i)]
    out: list[tuple[str, bytes]] = []
    for k in range(count):
        key = targets[k % len(targets)]
        own = type_for_key(keys, key)
        kind = k // len(targets) % 5
        if k % 500 == 499:  # oversized: ten of them in 5000
            payload = b'{"tick":1,"t":' + b"9" * OVERSIZED + b"}" if k % 1000 == 999 else rng.randbytes(OVERSIZED)
        elif kind == 0:
            payload = b"" if rng.random() < 0.5 else bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
        elif kind == 1:
            payload = rng.choice([b"[]", b"{}", b"1", b'"x"', b"null", b"true", b'{"tick":"a"}', b"[1,2,3]",
                                  b'{"tick":-1,"t":0}', b"{" * 2000])
        elif kind == 2:  # a valid message of another type
            other = rng.choice([v for t, v in by_type.items() if t is not own])
            payload = codec.encode(other)
        elif kind == 3 and own is Tick and k % 2:  # a packed reading that is not finite
            values = np.full(m, 0.5)
            values[rng.randrange(m)] = rng.choice([np.nan, np.inf, -np.inf])
            payload = codec.encode(Tick(tick=rng.randrange(max(1, n_ticks)), t=1.0, live=(0, 1),
                                        sensors=pack_readings(values)))
        elif kind == 3 and own is not None and own in by_type:  # right type, a non-finite number
            payload = _nonfinite_variants(by_type[own], rng, rng.randrange(max(1, n_ticks)))
        else:  # truncated valid message
            raw = codec.encode(by_type.get(own, samples["tick"]) if own else samples["tick"])
            payload = raw[:rng.randrange(len(raw))]
        if own is not None and decodes(own, payload):
            # e.g. ``{}`` is a valid Shutdown (every field has a default): not malformed
            payload = b""
        out.append((key, payload))
    return out


def decodes(cls: type[codec.Message], payload: bytes) -> bool:
    """Whether a node would take ``payload`` as a ``cls`` (a tick: also its readings)."""
    try:
        msg = codec.decode(cls, payload)
        if isinstance(msg, Tick):
            msg.readings()
    except (codec.MessageError, ValueError):
        return False
    return True


def expected_rejects(keys: Keys, injected: Iterable[tuple[str, bytes]], n_agents: int,
                     runner: bool) -> dict[str, int]:
    """How many of ``injected`` each node must count as rejected ("plant/0", "agent/3",
    "launcher/0"); ``runner``: the nodes run under :func:`bus.runner.serve` (real
    processes), which also guards ``clock/shutdown``."""
    per_key = Counter(key for key, _ in injected)
    shutdown = per_key[keys.shutdown] if runner else 0
    out = {"plant/0": per_key[keys.start] + sum(per_key[keys.cmd(i)] for i in range(n_agents)) + shutdown,
           "launcher/0": per_key[keys.status] + per_key[keys.done] + per_key[keys.rejected]}
    for i in range(n_agents):
        out[f"agent/{i}"] = per_key[keys.tick] + per_key[keys.state(i)] + per_key[keys.done] + shutdown
    return out
