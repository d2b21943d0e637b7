"""The decoder rejects every payload of tests/malformed.py (the robustness runs' junk).

tests/malformed.py builds its payloads without the project's codec; here the codec is
checked against them: each one, on its key, must raise :class:`diffmas.bus.codec.MessageError`
(a tick: or have readings that are not whole and finite; an agent's tick: or beacon
columns that are not whole, finite and of one length), while the hand-written
sample of each kind decodes.  A decoder that wrongly accepted bad input would pass the
live runs' counts only if the generator filtered it out; it does not, and this fails.
"""

from __future__ import annotations

import json
from collections import Counter

import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick, Command, CommDiag, Done, Message, Rejected, Shutdown, Start, Status, Tick
from diffmas.recorder.messages import RunInfo
from tests.malformed import CORPUS, malformed, sample_documents, targets

KIND: dict[str, type[Message]] = {
    "start": Start, "tick": Tick, "agent_tick": AgentTick, "cmd": Command, "status": Status, "done": Done,
    "shutdown": Shutdown, "diag": CommDiag, "rejected": Rejected, "": RunInfo,
}
"""The message type of each kind of :func:`malformed.targets`, as bus/messages.py defines it."""

M = 841
KEYS = Keys("corpus")


def _accepted(cls: type[Message], payload: bytes) -> bool:
    try:
        msg = codec.decode(cls, payload)
        if isinstance(msg, (Tick, AgentTick)):
            msg.readings()
        if isinstance(msg, AgentTick):
            msg.heard()
            msg.expected()
    except codec.MessageError:
        return False
    except ValueError as exc:  # the packed readings of a tick, the packed beacons of an agent's tick
        assert cls in (Tick, AgentTick), exc
        return False
    return True


@pytest.mark.parametrize("kind", sorted(sample_documents(M)))
def test_the_samples_are_valid_messages(kind):
    """The generator's 'valid message of another type' cases are valid messages."""
    assert _accepted(KIND[kind], json.dumps(sample_documents(M)[kind]).encode())


@pytest.mark.parametrize("payload", CORPUS, ids=range(len(CORPUS)))
def test_every_type_rejects_every_corpus_entry(payload):
    for cls in KIND.values():
        assert not _accepted(cls, payload), (cls.__name__, payload[:80])


def test_the_decoder_rejects_every_generated_payload_on_its_key():
    junk = malformed(KEYS, 4, 98, M)
    kind_of = dict(targets(KEYS, 4))
    accepted = [(key, payload[:120]) for key, payload in junk if _accepted(KIND[kind_of[key]], payload)]
    assert not accepted, accepted[:5]
    # every key kind got junk, and no payload was swapped for a blank one
    assert set(kind_of) == {key for key, _ in junk}
    assert Counter(p for _, p in junk)[b""] < len(junk) // 20


def test_the_agent_ticks_junk_includes_well_formed_json_with_broken_beacon_columns():
    """The dangerous kind for an agent: JSON its decoder takes, beacons that are not columns."""
    junk = [p for key, p in malformed(KEYS, 4, 98, M) if key == KEYS.agent_tick(2)]
    broken = []
    for payload in junk:
        try:
            msg = codec.decode(AgentTick, payload)
        except codec.MessageError:
            continue
        with pytest.raises(ValueError) as why:
            msg.readings(), msg.heard(), msg.expected()
        broken.append(str(why.value))
    assert any("different lengths" in w for w in broken)
    assert any("NaN or infinite" in w for w in broken)
    assert any("not a whole number" in w for w in broken)


def test_the_recording_readers_pass_every_junk_payload_through():
    """``diffmas analyze`` rewrites older recordings' payloads before decoding them
    (recorder.legacy.upgrade): junk must come back unchanged, for the decoder to refuse,
    whatever it is (e.g. an array nested 2,000 deep on clock/done)."""
    from diffmas.recorder.legacy import upgrade

    for cls in (Status, CommDiag, Done):
        for payload in CORPUS:
            assert upgrade(cls, payload) == payload, (cls.__name__, payload[:40])
        for payload in (b'{"sent":' + b"[" * 5000, b'["sent",' + b"[" * 5000 + b"]" * 5001):
            assert upgrade(cls, payload) == payload, cls.__name__
