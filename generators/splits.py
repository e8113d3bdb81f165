"""Leakage-free split assignment: whole sequences go to one split, decided by a seeded hash."""

from __future__ import annotations

import hashlib

SPLITS = ("train", "val", "test")


def split_counts(total: int, ratios: tuple[float, float, float]) -> tuple[int, int, int]:
    """Sequences per split: val and test get round(ratio * total), at least one each when their
    ratio is positive and there are enough sequences; train gets the rest (at least one unless
    its ratio is 0: a test-only dataset)."""
    if total < 1:
        return 0, 0, 0
    wanted = [max(1, round(r * total)) if r > 0 else 0 for r in ratios[1:]]
    keep = 1 if ratios[0] > 0 else 0
    while sum(wanted) > total - keep and max(wanted) > 0:  # train keeps its one; test gives way first
        wanted[len(wanted) - 1 - wanted[::-1].index(max(wanted))] -= 1
    return total - sum(wanted), wanted[0], wanted[1]


def assign_splits(sequence_ids: list[str], ratios: tuple[float, float, float], seed: int) -> dict[str, str]:
    """``sequence_id -> split``. Deterministic in (ids, ratios, seed), independent of the ids' order."""
    if len(set(sequence_ids)) != len(sequence_ids):
        raise ValueError("sequence ids must be unique")
    order = sorted(sequence_ids, key=lambda s: hashlib.sha256(f"{seed}:{s}".encode()).hexdigest())
    n_train, n_val, _ = split_counts(len(order), ratios)
    return {s: ("train" if i < n_train else "val" if i < n_train + n_val else "test") for i, s in enumerate(order)}
