"""The streaming track's takes: a split of a contiguous set (``generate --stream-frames``) as
one sequence under one fixed shape variant after another, each take's frames in time order
(metres, seconds, world frame)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.errors import UserError
from dataset.frames import EvalSet, load_eval_set
from dataset.reader import read_card, read_manifest, require_dataset
from generators.plan import STREAM_FPS


@dataclass(frozen=True)
class Take:
    """One sequence under one shape: ``frames`` its rows of the stream's :class:`EvalSet`, in
    time order, at ``times (n,)`` seconds from the take's first frame."""

    name: str
    frames: tuple[int, ...]
    times: np.ndarray


@dataclass(frozen=True)
class Stream:
    """A split of a contiguous set under one observation profile: ``data`` (its frames ordered
    take by take, each in time order), ``takes`` and the frame rate ``fps``."""

    data: EvalSet
    takes: tuple[Take, ...]
    fps: float


def require_contiguous(root: Path) -> dict:
    """The card of the dataset at ``root``, if it is a contiguous set (else a :class:`UserError`)."""
    card = read_card(require_dataset(Path(root)))
    if not card["config"].get("stream_frames"):
        raise UserError(f"{root} is not a contiguous set: the streaming track replays consecutive frames; generate one "
                        "with --stream-frames N (docs/streaming.md)")
    return card


def load_stream(root: Path, split: str, observation: str, queries: int = 1000, seed: int = 0) -> Stream:
    """Every frame of ``split`` of the contiguous set at ``root``, observed as ``observation``,
    ``queries`` stored queries per frame (as :func:`dataset.frames.load_eval_set` subsamples them)."""
    card = require_contiguous(Path(root))
    data = load_eval_set(Path(root), split, frames=card["counts"][split]["samples"], queries=queries, seed=seed,
                         observation=observation)
    rows = read_manifest(Path(root), ["sample_id", "shape_variant", "time_s"])
    at = {sid: (v, t) for sid, v, t in zip(rows["sample_id"], rows["shape_variant"], rows["time_s"])}
    key = [(data.sequence_ids[i], at[sid][0], at[sid][1]) for i, sid in enumerate(data.sample_ids)]
    order = sorted(range(len(key)), key=lambda i: key[i])
    data = data.subset(order)
    takes, start = [], 0
    for end in range(1, len(order) + 1):
        if end == len(order) or key[order[end]][:2] != key[order[start]][:2]:
            seq, variant = key[order[start]][:2]
            times = np.array([key[order[i]][2] for i in range(start, end)])
            takes.append(Take(f"{seq}-v{variant}", tuple(range(start, end)), times - times[0]))
            start = end
    return Stream(data, tuple(takes), STREAM_FPS)
