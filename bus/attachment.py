"""The attachment of every bus message, declared once.

Every message :class:`diffmas.bus.zenoh_bus.ZenohBus` publishes carries (publisher id, sequence
number per key) — and, for a message with a simulated time, that time too (s, float64,
the same number as the payload's ``t``, its last entry for a list), so the recorder need
not parse it out of the payload.  A foreign publisher's 24-byte attachment is read the
same way: its time, if it is one in [0, T_MAX), becomes the message's publish_time.

The layouts are numpy record types (the recorder reads a batch's attachments, joined,
as one array of them); the :mod:`struct` formats the bus packs and unpacks single
attachments with are derived from them.
"""

from __future__ import annotations

import struct

import numpy as np

ATTACHMENT_FIELDS = np.dtype([("pub", "<u8"), ("seq", "<u8")])
"""An untimed message's attachment, and the start of a timed one's."""
TIMED_FIELDS = np.dtype([*ATTACHMENT_FIELDS.descr, ("t", "<f8")])
"""The attachment of a message with a simulated time (s)."""

_CODES = {("u", 8): "Q", ("f", 8): "d"}


def _struct_of(layout: np.dtype) -> struct.Struct:
    """The little-endian, unpadded :class:`struct.Struct` of a numpy record layout."""
    fields = [layout[name] for name in layout.names or ()]
    return struct.Struct("<" + "".join(_CODES[(f.kind, f.itemsize)] for f in fields))


ATTACHMENT = _struct_of(ATTACHMENT_FIELDS)
TIMED = _struct_of(TIMED_FIELDS)
ATTACHMENT_SIZES = (ATTACHMENT.size, TIMED.size)
"""Byte lengths of the two attachments (16, 24)."""


def parse_attachment(attachment: bytes | None) -> tuple[int, int] | None:
    """(publisher id, sequence number) from a bus attachment, or None if it is not one."""
    if attachment is None or len(attachment) not in ATTACHMENT_SIZES:
        return None
    pub, seq = ATTACHMENT.unpack_from(attachment)
    return pub, seq
