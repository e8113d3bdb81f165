"""Withheld draws: the test set a ranked record is scored on, generated after the methods are
built, from a seed that exists nowhere before.

The public split of a dataset is fixed, and its config is documented, so a method can be tuned
to it or even rebuild it (``cli.py generate`` with the public config gives the public bytes). A
withheld draw generates, at evaluation time, a test split with the public dataset's config
(body, queries, observation profiles, frames per sequence) but a seed drawn then from the
operating system's randomness (:func:`fresh_seed`):

- procedural motion: new subjects and motions, every sequence in the splits the track scores
  on (the test split; calibration and streaming fit margins on a val split of the same draw);
- recorded takes: the public dataset's takes of those splits (``split_seed`` keeps its split),
  and new frames, shape variants, camera placements, noise and query points.

Every track that ranks (evaluate, calibrate, gradients, plan, stream) builds its methods, then
draws (:func:`withheld_draw`), then scores, then seals.

Every record scored on a draw names it (``draw``, :func:`draw_block`), with the seed only once
scoring has finished (:func:`sealed`), so that ``verify`` can regenerate the draw from the
record alone (:func:`regenerate`) and recompute every figure. A record scored on a public
split says so (:func:`public_block`) and is never ranked.
"""

from __future__ import annotations

import secrets
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from core.errors import UserError
from dataset.reader import read_card
from generators import protocol_version
from generators.pipeline import generate
from generators.plan import GenerateConfig
from generators.splits import SPLITS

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


def fresh_config(public: dict, seed: int, sequences: int = FRESH_SEQUENCES,
                 splits: tuple[str, ...] = ("test",)) -> GenerateConfig:
    """The config of a withheld draw of ``splits`` beside a public dataset whose card config is
    ``public["config"]`` and name ``public["name"]`` (see the module); a procedural draw of
    ``sequences`` sequences shares them equally among ``splits``."""
    config = dict(public["config"])
    config.update(seed=seed, observations=tuple(config.get("observations", ("ideal",))),
                  split_ratios=tuple(config.get("split_ratios", (0.9, 0.05, 0.05))))
    if public["name"] == PROCEDURAL:
        config.update(sequences=sequences, split_ratios=tuple(float(s in splits) / len(splits) for s in SPLITS))
    else:
        config.update(split_seed=public["config"].get("split_seed", public["config"]["seed"]), only_splits=splits)
    return GenerateConfig(**config)


def default_public(**config) -> dict:
    """The public dataset a draw stands beside when none is given: the default config's, with
    ``config``'s fields changed (the streaming track's contiguous takes)."""
    made = GenerateConfig(**config)
    return {"name": made.dataset, "version": protocol_version(made.dataset), "content_hash": None,
            "config": made.to_dict()}


@dataclass(frozen=True)
class Draw:
    """The set a track scores on: its dataset folder, the records' ``draw`` block while scoring
    goes on (a withheld draw's without its seed) and the seed (``None``: a public split), revealed
    by :meth:`sealed` when scoring has finished."""

    path: Path
    block: dict
    seed: int | None

    def sealed(self) -> dict:
        return self.block if self.seed is None else sealed(self.block, self.seed)


def withheld_draw(public: dict, draw_dir: Path, splits: tuple[str, ...] = ("test",),
                  sequences: int = FRESH_SEQUENCES, workers: int = 1, progress: bool = False) -> Draw:
    """Generate a withheld draw of ``splits`` beside ``public`` (a dataset card, or
    :func:`default_public`) into ``draw_dir/seed-S/``, from a seed drawn now from the OS.
    Call it only once every method of the run is built."""
    seed = fresh_seed(public["config"]["seed"])
    config = fresh_config(public, seed, sequences, splits)
    print(f"withheld draw: generating {' and '.join(splits)} beside {public['name']} {public['version']} (its seed is "
          "revealed in the records once scoring has finished)", file=sys.stderr)
    started = time.monotonic()
    report = generate(config, Path(draw_dir) / f"seed-{seed}", workers=workers, progress=progress)
    print(f"withheld draw: {report.samples} samples generated in {time.monotonic() - started:.1f} s", file=sys.stderr)
    counts = read_card(report.path)["counts"]
    empty = [s for s in splits if not counts[s]["samples"]]
    if empty:
        raise UserError(f"the withheld draw's {' and '.join(empty)} split is empty: give more --draw-sequences (a split "
                        f"keeps each subject whole, and a procedural subject performs about 4 sequences)")
    return Draw(report.path, draw_block(config, public), seed)


def draw_block(config: GenerateConfig, public_card: dict) -> dict:
    """The record's ``draw`` while scoring goes on: what it stands beside, its config without
    the seed (:func:`sealed` adds it when scoring has finished)."""
    shown = {k: v for k, v in config.to_dict().items() if k != "seed"}
    return {"kind": WITHHELD, "seed": None, "config": shown,
            "public": {k: public_card.get(k) for k in ("name", "version", "content_hash")}}


def procedural_block(what: str, count: int) -> dict:
    """The ``draw`` of a track whose cases are generated from the seed alone (planning's scenes
    with a procedural person): nothing is written, the seed regenerates them."""
    return {"kind": WITHHELD, "seed": None, "config": {"cases": count, "what": what},
            "public": {"name": what, "version": None, "content_hash": None}}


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
