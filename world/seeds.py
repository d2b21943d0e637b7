"""Random streams derived from the scenario seed.

Every random stream of a run is ``stream(seed, "purpose", ...)``: a NumPy generator
seeded by the scenario seed and a spawn key derived from the stream's names, so that
streams are independent of each other and of process start order.
"""

from __future__ import annotations

import zlib

import numpy as np


def seed_sequence(seed: int, *names: str | int) -> np.random.SeedSequence:
    """The seed sequence of (seed, names...): the scenario seed as entropy, the names'
    CRC-32s as spawn key."""
    key = tuple(zlib.crc32(str(n).encode()) for n in names)
    return np.random.SeedSequence(entropy=seed, spawn_key=key)


def stream(seed: int, *names: str | int) -> np.random.Generator:
    """An independent generator for (seed, names...)."""
    return np.random.default_rng(seed_sequence(seed, *names))
