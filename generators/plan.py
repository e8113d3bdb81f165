"""What a dataset holds, decided up front: every sample's sequence, frame, shape, split, shard and row.

The plan depends only on the config (never on the worker count or on what is already on
disk), so every shard can be built, rebuilt or resumed independently and identically.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field

import numpy as np

from generators.bodies.base import BodyModel
from generators.errors import UserError
from generators.motion import MotionSequence, procedural_sequence
from generators.splits import SPLITS, assign_splits

DATASETS = ("synthetic",)


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a dataset's bytes (the worker count does not).

    ``queries`` is Q, the query points per sample (default 8,192: 4,096 near, 1,638 mid,
    2,458 uniform; the paper evaluates on 1,000 per frame and trains on subsets).
    """

    dataset: str = "synthetic"
    body: str = "anny"
    sequences: int = 40
    frames_per_sequence: int = 4
    queries: int = 8192
    surface_points: int = 2048
    variants: int = 5
    seed: int = 0
    split_ratios: tuple[float, float, float] = (0.9, 0.05, 0.05)
    train_vertices: bool = False
    shard_size: int = 50

    def __post_init__(self) -> None:
        if self.dataset not in DATASETS:
            raise UserError(f"unknown dataset {self.dataset!r}; choose one of: {', '.join(DATASETS)}")
        for name in ("sequences", "frames_per_sequence", "queries", "surface_points", "variants", "shard_size"):
            if getattr(self, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if len(self.split_ratios) != 3 or min(self.split_ratios) < 0 or abs(sum(self.split_ratios) - 1) > 1e-9:
            raise UserError(f"split ratios must be 3 non-negative numbers adding up to 1, got {self.split_ratios}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["split_ratios"] = list(self.split_ratios)
        return d


def rng_for(seed: int, *keys: str | int) -> np.random.Generator:
    """A generator determined by the seed and the keys (strings are hashed stably)."""
    words = [seed] + [k if isinstance(k, int) else int(hashlib.sha256(k.encode()).hexdigest()[:15], 16) for k in keys]
    return np.random.default_rng(words)


def load_motion(config: GenerateConfig, index: int) -> MotionSequence:
    """Sequence ``index`` of the dataset's motion source."""
    return procedural_sequence(index, config.sequences, config.seed)


def select_frames(num_frames: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` sorted distinct frames, one drawn uniformly in each of ``count`` equal stretches
    of the clip (all frames if the clip is shorter)."""
    if num_frames <= count:
        return np.arange(num_frames)
    bounds = np.round(np.linspace(0, num_frames, count + 1)).astype(int)   # integer stretches, none empty
    return bounds[:-1] + np.floor(rng.random(count) * np.diff(bounds)).astype(int)


@dataclass(frozen=True)
class SampleSpec:
    sample_id: str
    split: str
    sequence_index: int
    sequence_id: str
    subject: str
    motion: str
    frame_index: int
    shape_variant: int
    shape: tuple[float, ...]
    shard: str = ""
    row: int = -1


@dataclass
class Plan:
    config: GenerateConfig
    motions: list[MotionSequence]
    samples: list[SampleSpec] = field(default_factory=list)
    shards: dict[str, list[SampleSpec]] = field(default_factory=dict)


def make_plan(config: GenerateConfig, body: BodyModel) -> Plan:
    """Frames, shapes, splits and shard placement of every sample."""
    motions = [load_motion(config, i) for i in range(config.sequences)]
    splits = assign_splits([m.sequence_id for m in motions], config.split_ratios, config.seed)
    subject_shapes: dict[str, np.ndarray] = {}
    by_split: dict[str, list[SampleSpec]] = {s: [] for s in SPLITS}
    for index, motion in enumerate(motions):
        if motion.subject_id not in subject_shapes:
            subject_shapes[motion.subject_id] = body.subject_shape(rng_for(config.seed, "subject", motion.subject_id))
        frames = select_frames(motion.num_frames, config.frames_per_sequence, rng_for(config.seed, "frames", motion.sequence_id))
        for frame in frames:
            shapes = body.shape_variants(subject_shapes[motion.subject_id],
                                         rng_for(config.seed, "variants", motion.sequence_id, int(frame)), config.variants)
            for variant, shape in enumerate(shapes):
                by_split[splits[motion.sequence_id]].append(SampleSpec(
                    sample_id=f"{motion.sequence_id}-f{int(frame):04d}-v{variant}",
                    split=splits[motion.sequence_id], sequence_index=index, sequence_id=motion.sequence_id,
                    subject=motion.subject_id, motion=motion.label, frame_index=int(frame),
                    shape_variant=variant, shape=tuple(float(x) for x in shape)))
    plan = Plan(config, motions)
    for split in SPLITS:
        for start in range(0, len(by_split[split]), config.shard_size):
            name = f"{split}-{start // config.shard_size:05d}"
            chunk = [SampleSpec(**{**asdict(s), "shard": name, "row": r})
                     for r, s in enumerate(by_split[split][start:start + config.shard_size])]
            plan.shards[name] = chunk
            plan.samples.extend(chunk)
    return plan
