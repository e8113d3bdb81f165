"""Leakage-free split assignment: whole sequences, or whole subjects, go to one split, decided by a seeded hash."""

from __future__ import annotations

import hashlib

SPLITS = ("train", "val", "test")
SPLIT_UNITS = ("sequence", "subject")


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


def assign_splits(sequence_ids: list[str], ratios: tuple[float, float, float], seed: int,
                  groups: dict[str, str] | None = None) -> dict[str, str]:
    """``sequence_id -> split``. Deterministic in (ids, ratios, seed, groups), independent of the ids' order.

    Without ``groups`` each sequence is a unit (the paper's split by sequence); with ``groups``
    (``sequence_id -> subject``) whole groups go to one split, so no subject is in two splits,
    and the ratios count groups.
    """
    if len(set(sequence_ids)) != len(sequence_ids):
        raise ValueError("sequence ids must be unique")
    unit = {s: s for s in sequence_ids} if groups is None else {s: groups[s] for s in sequence_ids}
    units = sorted(set(unit.values()), key=lambda u: hashlib.sha256(f"{seed}:{u}".encode()).hexdigest())
    n_train, n_val, _ = split_counts(len(units), ratios)
    split_of = {u: ("train" if i < n_train else "val" if i < n_train + n_val else "test") for i, u in enumerate(units)}
    return {s: split_of[unit[s]] for s in sequence_ids}
