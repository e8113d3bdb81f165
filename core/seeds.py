"""Seeded random streams: one generator per purpose, named by keys, so that adding a draw in
one place never shifts the draws of another (and any worker count draws the same)."""

from __future__ import annotations

import hashlib

import numpy as np


def rng_for(seed: int, *keys: str | int) -> np.random.Generator:
    """A generator determined by the seed and the keys (strings are hashed stably)."""
    words = [seed] + [k if isinstance(k, int) else int(hashlib.sha256(k.encode()).hexdigest()[:15], 16) for k in keys]
    return np.random.default_rng(words)
