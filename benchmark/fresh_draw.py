"""``evaluate --fresh-seed``: a test set drawn on the spot, which no method can have seen.

The public split of a procedural dataset is fixed, so a method can be tuned to it. A fresh draw
generates, at evaluation time, a new test split with the public dataset's config (body, queries,
observation profiles, frames per sequence) but a seed chosen only then (:func:`fresh_seed`): new
procedural subjects and motions. Every record scored on it names the draw (``draw``: the seed
and the public dataset it stands beside), so that the leaderboard can show each method's public
MAE next to its fresh-draw MAE, the generalisation gap.
"""

from __future__ import annotations

import secrets

from core.errors import UserError
from generators.plan import GenerateConfig

FRESH_SEQUENCES = 8
PROCEDURAL = "synthetic"


def fresh_seed(public_seed: int) -> int:
    """A seed drawn from the operating system's randomness now (never the public dataset's)."""
    while True:
        seed = secrets.randbelow(2**31 - 1) + 1
        if seed != public_seed:
            return seed


def fresh_config(card: dict, seed: int, sequences: int = FRESH_SEQUENCES) -> GenerateConfig:
    """The config of a fresh test split beside the public dataset of ``card``: its config with
    ``seed``, ``sequences`` sequences, every subject in the test split."""
    if card["name"] != PROCEDURAL:
        raise UserError(f"--fresh-seed draws new procedural subjects and motions; {card['name']} is recorded motion "
                        f"(evaluate on a {PROCEDURAL} dataset, or on another take of your own)")
    config = dict(card["config"])
    config.update(seed=seed, sequences=sequences, split_ratios=(0.0, 0.0, 1.0),
                  observations=tuple(config.get("observations", ("ideal",))))
    return GenerateConfig(**config)


def draw_block(seed: int, public_card: dict) -> dict:
    """The record's ``draw``: a fresh draw of ``seed`` beside the public dataset of ``public_card``."""
    return {"kind": "fresh", "seed": seed,
            "public": {k: public_card[k] for k in ("name", "version", "content_hash")}}
