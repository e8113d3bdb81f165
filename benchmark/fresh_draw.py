"""Withheld draws: the test set a ranked record is scored on, generated after the methods are
built, from a seed that exists nowhere before.

The public split of a dataset is fixed, and its config is documented, so a method can be tuned
to it or even rebuild it (``cli.py generate`` with the public config gives the public bytes). A
withheld draw generates, at evaluation time, a test split with the public dataset's config
(body, queries, observation profiles, frames per sequence) but a seed drawn then from the
operating system's randomness (:func:`fresh_seed`):

- procedural motion: new subjects and motions, every sequence in the test split;
- recorded takes: the public dataset's test takes (``split_seed`` keeps its split), and new
  frames, shape variants, camera placements, noise and query points.

Every record scored on a draw names it (``draw``, :func:`draw_block`), with the seed only once
scoring has finished (:func:`sealed`), so that ``verify`` can regenerate the draw from the
record alone (:func:`regenerate`) and recompute every figure. A record scored on a public
split says so (:func:`public_block`) and is never ranked.
"""

from __future__ import annotations

import secrets
from pathlib import Path

from generators import protocol_version
from generators.pipeline import generate
from generators.plan import GenerateConfig

FRESH_SEQUENCES = 8
PROCEDURAL = "synthetic"
WITHHELD, PUBLIC = "withheld", "public split"
DRAW_KINDS = (WITHHELD, "fresh")             # "fresh": the kind's name before protocol 1.7.0's records were re-run


def fresh_seed(public_seed: int) -> int:
    """A seed drawn from the operating system's randomness now (never the public dataset's)."""
    while True:
        seed = secrets.randbelow(2**31 - 1) + 1
        if seed != public_seed:
            return seed


def fresh_config(public: dict, seed: int, sequences: int = FRESH_SEQUENCES) -> GenerateConfig:
    """The config of a withheld test draw beside a public dataset whose card config is
    ``public["config"]`` and name ``public["name"]`` (see the module)."""
    config = dict(public["config"])
    config.update(seed=seed, observations=tuple(config.get("observations", ("ideal",))),
                  split_ratios=tuple(config.get("split_ratios", (0.9, 0.05, 0.05))))
    if public["name"] == PROCEDURAL:
        config.update(sequences=sequences, split_ratios=(0.0, 0.0, 1.0))
    else:
        config.update(split_seed=public["config"].get("split_seed", public["config"]["seed"]), only_split="test")
    return GenerateConfig(**config)


def default_public() -> dict:
    """The public dataset a draw stands beside when none is given: the default config's."""
    config = GenerateConfig()
    return {"name": config.dataset, "version": protocol_version(config.dataset), "content_hash": None,
            "config": config.to_dict()}


def draw_block(config: GenerateConfig, public_card: dict) -> dict:
    """The record's ``draw`` while scoring goes on: what it stands beside, its config without
    the seed (:func:`sealed` adds it when scoring has finished)."""
    shown = {k: v for k, v in config.to_dict().items() if k != "seed"}
    return {"kind": WITHHELD, "seed": None, "config": shown,
            "public": {k: public_card.get(k) for k in ("name", "version", "content_hash")}}


def sealed(block: dict, seed: int) -> dict:
    """``block`` with its seed revealed (scoring has finished)."""
    return {**block, "seed": int(seed)}


def public_block(card: dict) -> dict:
    """The ``draw`` of a record scored on a public split: never ranked."""
    return {"kind": PUBLIC, "public": {k: card[k] for k in ("name", "version", "content_hash")}}


def ranked_draw(record: dict) -> bool:
    """Whether ``record`` was scored on a withheld draw whose seed is revealed."""
    draw = record.get("draw") or {}
    return draw.get("kind") in DRAW_KINDS and draw.get("seed") is not None


def regenerate(block: dict, out: Path, workers: int = 1, progress: bool = False) -> Path:
    """The dataset of a sealed draw, generated again from its block into ``out`` (the same bytes:
    generation is deterministic in its config); an existing complete copy is reused."""
    config = GenerateConfig(**{**block["config"], "seed": block["seed"],
                               **{k: tuple(v) for k, v in block["config"].items() if isinstance(v, list)}})
    return generate(config, out, workers=workers, progress=progress).path
