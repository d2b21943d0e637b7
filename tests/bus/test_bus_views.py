"""bus.messages.view_of: a decoding view of a message type, derived from it (not re-typed)."""

from __future__ import annotations

import msgspec
import pytest

from diffmas.bus import codec
from diffmas.bus.messages import Command, CommandView, Done, view_of

CMD = Command(tick=4, t=0.8, agent=2, acceleration=(0.1, -0.2), spray=1.5, target=(0.3, 0.4), cell_size=7, heard=3,
              known=(0, 1), known_seq=(4, 4), cell=b"\x0f\xf0", samples=9)


def test_a_view_reads_its_fields_as_the_full_type_does():
    view = msgspec.json.decode(codec.encode(CMD), type=CommandView)
    assert [(f, getattr(view, f)) for f in CommandView.__struct_fields__] == \
        [(f, getattr(CMD, f)) for f in ("tick", "agent", "spray", "target")]
    for f in CommandView.__struct_fields__:  # the field types are the command's own
        assert msgspec.structs.fields(CommandView)[CommandView.__struct_fields__.index(f)].type == \
            next(g.type for g in msgspec.structs.fields(Command) if g.name == f)


def test_a_view_keeps_the_constraints_and_skips_the_rest():
    bad = codec.encode(CMD).replace(b'"spray":1.5', b'"spray":-1.0')
    with pytest.raises(msgspec.ValidationError):
        msgspec.json.decode(bad, type=CommandView)
    # a field the view leaves out is not looked at (here: not base64)
    junk = codec.encode(CMD).replace(b'"cell":"D/A="', b'"cell":7')
    assert msgspec.json.decode(junk, type=CommandView).spray == 1.5
    with pytest.raises(codec.MessageError, match="cell"):
        codec.decode(Command, junk)


def test_defaults_and_default_factories_carry_over():
    v = view_of(Done, "t", "dropped_t", "comm", "reason")
    got = msgspec.json.decode(b'{"t": 1.0}', type=v)
    assert (got.dropped_t, got.comm, got.reason) == ({}, None, "complete")
    with pytest.raises(msgspec.ValidationError):
        msgspec.json.decode(b"{}", type=v)  # t is required, as in Done
