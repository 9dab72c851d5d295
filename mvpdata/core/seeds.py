"""Seeds from keys, on contract.key_digest's one rule, without torch (build workers import this)."""

from __future__ import annotations

import numpy as np

from mvpdata.contract import key_digest


def seed_for(*parts) -> int:
    """A 63-bit seed from any parts, each taken as its text."""
    return int.from_bytes(key_digest(*(str(p) for p in parts))[:8], "little") >> 1


def item_rng(seed: int, *keys: str | int) -> np.random.Generator:
    """An RNG seeded by (seed, keys...): the same object gets the same draws in any worker or order."""
    h = key_digest(seed, *keys)
    return np.random.default_rng([int.from_bytes(h[i:i + 8], "little") for i in range(0, 32, 8)])
