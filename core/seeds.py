"""Seeded random streams: one generator per purpose, named by keys, so that adding a draw in
one place never shifts the draws of another (and any worker count draws the same)."""

from __future__ import annotations

import hashlib
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=1 << 14)
def _word(key: str) -> int:
    """A string key as a 60-bit word: the first 15 hex digits of its sha256 (stable across runs)."""
    return int(hashlib.sha256(key.encode()).hexdigest()[:15], 16)


def rng_for(seed: int, *keys: str | int) -> np.random.Generator:
    """A generator determined by the seed and the keys (strings are hashed stably)."""
    return np.random.default_rng([seed] + [k if isinstance(k, int) else _word(k) for k in keys])
