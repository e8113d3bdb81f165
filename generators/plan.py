"""What a dataset holds, decided up front: every sample's sequence, frame, shape, split, shard and row.

The plan depends only on the config (never on the worker count or on what is already on
disk), so every shard can be built, rebuilt or resumed independently and identically.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from core.errors import UserError
from core.seeds import rng_for
from generators.bodies import BODY_MODELS
from generators.bodies.base import BodyModel
from generators.motion import MotionSequence, procedural_sequence
from generators.motion.amass import SUBSETS as AMASS_DATASETS
from generators.motion.amass import amass_files, read_amass, subset_dir
from generators.motion.mocap_clip import MocapFileError
from generators.motion.mocap_source import FORMATS as MOCAP_DATASETS
from generators.motion.mocap_source import clip_files, read_clip
from generators.sensors.profiles import PROFILES, parse_profiles
from generators.splits import SPLIT_UNITS, SPLITS, assign_splits

DATASETS = ("synthetic", *AMASS_DATASETS, *MOCAP_DATASETS)
TEST_ONLY = ("grab", "humaneva", "hdm05", "hdm05-mocap")   # the paper's generalization sets


def default_split(dataset: str) -> tuple[float, float, float]:
    """Split ratios when none are given: the generalization sets are test-only, others 90/5/5."""
    return (0.0, 0.0, 1.0) if dataset in TEST_ONLY else (0.9, 0.05, 0.05)


def default_split_by(dataset: str) -> str:
    """What a split keeps whole when none is chosen: subjects for the procedural set (its
    subjects are ours to allot), sequences for recorded motion (the paper's CMU protocol,
    in which a performer's other takes may be in train)."""
    return "subject" if dataset == "synthetic" else "sequence"


def default_frames(dataset: str) -> dict:
    """Frame selection when none is given, after the paper: ~2,000 frames per generalization set,
    10 per CMU sequence, 4 per procedural clip."""
    if dataset in TEST_ONLY:
        return {"total_frames": 2000}
    return {"frames_per_sequence": 10 if dataset in ("cmu", "cmu-mocap") else 4}



@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a dataset's bytes (the worker count does not).

    ``queries`` is Q, the query points per sample (default 8,192: 4,096 near, 1,638 mid,
    2,458 uniform; the paper evaluates on 1,000 per frame and trains on subsets).
    ``amass_dir`` is the user's AMASS download (``cmu``, ``grab``, ``humaneva``, ``hdm05``),
    ``mocap_dir`` where the raw motion capture of ``cmu-mocap`` / ``hdm05-mocap`` lies;
    ``sequences`` then caps the number of takes used (the first ones by path).
    ``smplh_dir`` holds the user's SMPL-H model files (``--body smplh``).
    ``total_frames``, when set, replaces ``frames_per_sequence`` by ceil(total / sequences used).
    ``split_by`` is what a split keeps whole (``sequence`` or ``subject``; default
    :func:`default_split_by`); with ``subject`` the ratios count subjects.
    ``observations`` are the observation profiles written into every split's shards
    (:data:`generators.sensors.profiles.PROFILES`; ``ideal`` is always there).
    ``stream_frames``, when set, makes the set contiguous (the streaming track): per sequence,
    that many consecutive frames at :data:`STREAM_FPS` (the whole clip if it is shorter) from a
    seeded start, each of the ``variants`` shape variants fixed for the whole take, queries
    drawn per frame; it replaces ``frames_per_sequence`` and ``total_frames``.
    ``split_seed``, when set, assigns the splits in place of ``seed`` (a withheld draw of
    recorded takes keeps the public dataset's split of its takes and draws everything else
    anew), and ``only_splits``, when set, makes those splits' samples alone (the others are empty).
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
    mocap_dir: str | None = None
    amass_dir: str | None = None
    smplh_dir: str | None = None
    total_frames: int | None = None
    split_by: str | None = None
    observations: tuple[str, ...] = tuple(PROFILES)
    stream_frames: int | None = None
    split_seed: int | None = None
    only_splits: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "observations", parse_profiles(self.observations))
        if self.split_by is None:
            object.__setattr__(self, "split_by", default_split_by(self.dataset) if self.dataset in DATASETS else "sequence")
        if self.split_by not in SPLIT_UNITS:
            raise UserError(f"--split-by must be one of: {', '.join(SPLIT_UNITS)}; got {self.split_by!r}")
        if self.dataset not in DATASETS:
            raise UserError(f"unknown dataset {self.dataset!r}; choose one of: {', '.join(DATASETS)}")
        if self.body not in BODY_MODELS:
            raise UserError(f"unknown body model {self.body!r}; choose one of: {', '.join(BODY_MODELS)}")
        if self.dataset in MOCAP_DATASETS and not self.mocap_dir:
            raise UserError(f"--dataset {self.dataset} reads your motion-capture files: pass --mocap-dir DIR "
                            "(or set HSDF_MOCAP_DIR)")
        if self.dataset not in MOCAP_DATASETS and self.mocap_dir:
            raise UserError(f"--mocap-dir is for {' and '.join(MOCAP_DATASETS)}, not {self.dataset}")
        if self.dataset in AMASS_DATASETS and not self.amass_dir:
            raise UserError(f"--dataset {self.dataset} reads your AMASS download: pass --amass-dir DIR "
                            "(or set HSDF_AMASS_DIR); nothing is ever downloaded")
        if self.body == "smplh" and not self.smplh_dir:
            raise UserError("--body smplh needs your SMPL-H model files: pass --smplh-dir DIR (or set HSDF_SMPLH_DIR)")
        if self.body != "smplh" and self.smplh_dir:
            raise UserError("--smplh-dir is for --body smplh")
        if self.dataset not in AMASS_DATASETS and self.amass_dir:
            raise UserError(f"--amass-dir is for {', '.join(AMASS_DATASETS)}, not {self.dataset}")
        for name in ("sequences", "frames_per_sequence", "queries", "surface_points", "variants", "shard_size"):
            if getattr(self, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.stream_frames is not None and self.stream_frames < 2:
            raise UserError(f"--stream-frames must be at least 2 (a stream of one frame has no motion), got {self.stream_frames}")
        if self.stream_frames is not None and self.total_frames is not None:
            raise UserError("--stream-frames takes consecutive frames per sequence: drop --total-frames")
        if self.total_frames is not None and self.total_frames < 1:
            raise UserError(f"--total-frames must be at least 1, got {self.total_frames}")
        if self.seed < 0:
            raise UserError(f"--seed must be a non-negative integer, got {self.seed}")
        if self.only_splits is not None:
            object.__setattr__(self, "only_splits", tuple(self.only_splits))
            if not self.only_splits or set(self.only_splits) - set(SPLITS):
                raise UserError(f"only_splits must name some of {', '.join(SPLITS)}, got {self.only_splits!r}")
        ratios = self.split_ratios
        if len(ratios) != 3 or not all(math.isfinite(r) and r >= 0 for r in ratios) or abs(sum(ratios) - 1) > 1e-9:
            raise UserError(f"split ratios must be 3 non-negative numbers adding up to 1, got {self.split_ratios}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["split_ratios"] = list(self.split_ratios)
        d["observations"] = list(self.observations)
        if self.only_splits is not None:
            d["only_splits"] = list(self.only_splits)
        for key in ("mocap_dir", "amass_dir", "smplh_dir", "total_frames", "stream_frames", "split_seed",
                    "only_splits"):   # unset: the same config (and card) as before these options
            if d[key] is None:
                del d[key]
        return d


def _files(config: GenerateConfig) -> tuple:
    """The motion files of an AMASS or mocap dataset, sorted by path (listed once per process)."""
    return _listing(config.dataset, config.amass_dir if config.dataset in AMASS_DATASETS else config.mocap_dir)


@lru_cache(maxsize=8)
def _listing(dataset: str, directory: str) -> tuple:
    """One walk of ``directory``: loading sequence i must not walk a 2,000-file tree again."""
    if dataset in AMASS_DATASETS:
        return tuple(amass_files(dataset, directory))
    return tuple(clip_files(dataset, directory))


def sequence_count(config: GenerateConfig) -> int:
    """How many sequences the motion source offers (files: those found, at most ``sequences``)."""
    if config.dataset == "synthetic":
        return config.sequences
    return min(config.sequences, len(_files(config)))


def load_motion(config: GenerateConfig, index: int) -> MotionSequence:
    """Sequence ``index`` of the dataset's motion source (:class:`MocapFileError` for a bad file)."""
    if config.dataset == "synthetic":
        return procedural_sequence(index, config.sequences, config.seed)
    path = _files(config)[index]
    if config.dataset in AMASS_DATASETS:
        return read_amass(path, config.dataset, subset_dir(config.dataset, config.amass_dir))
    return read_clip(path, config.dataset)


def select_frames(num_frames: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` sorted distinct frames, one drawn uniformly in each of ``count`` equal stretches
    of the clip (all frames if the clip is shorter)."""
    if num_frames <= count:
        return np.arange(num_frames)
    bounds = np.round(np.linspace(0, num_frames, count + 1)).astype(int)   # integer stretches, none empty
    return bounds[:-1] + np.floor(rng.random(count) * np.diff(bounds)).astype(int)


STREAM_FPS = 30.0        # the frame rate of a contiguous (streaming) set, Hz: a depth camera's


def contiguous_frames(num_frames: int, fps: float, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` consecutive frames of a clip of ``num_frames`` at ``fps``, resampled to
    :data:`STREAM_FPS` (each the clip's frame nearest to its instant), from a start drawn
    uniformly among those that fit (all of the clip's instants if it is shorter)."""
    instants = np.unique(np.round(np.arange(0.0, num_frames / fps, 1.0 / STREAM_FPS) * fps).astype(int))
    instants = instants[instants < num_frames]
    if len(instants) <= count:
        return instants
    start = int(rng.integers(0, len(instants) - count + 1))
    return instants[start:start + count]


@dataclass(frozen=True)
class SampleSpec:
    sample_id: str
    split: str
    sequence_index: int
    sequence_id: str
    subject: str
    motion: str
    frame_index: int
    time_s: float
    shape_variant: int
    shape: tuple[float, ...]
    shard: str = ""
    row: int = -1


@dataclass
class Plan:
    """``motions[i]`` is sequence i, None where its file was bad (``skipped`` says why)."""

    config: GenerateConfig
    motions: list[MotionSequence | None]
    samples: list[SampleSpec] = field(default_factory=list)
    shards: dict[str, list[SampleSpec]] = field(default_factory=dict)
    skipped: list[dict] = field(default_factory=list)


def empty_splits(plan: Plan) -> str | None:
    """A line saying which splits the config gives a share but ``plan`` leaves empty (whole
    subjects or sequences go to one split, so a few of them cannot fill three), and which flags
    fix it; ``None`` when every such split has samples."""
    config = plan.config
    counts = {s: sum(1 for x in plan.samples if x.split == s) for s in SPLITS}
    empty = [s for s, ratio in zip(SPLITS, config.split_ratios) if ratio > 0 and counts[s] == 0]
    if not empty:
        return None
    used = [m for m in plan.motions if m is not None]
    units = len({m.subject_id for m in used}) if config.split_by == "subject" else len(used)
    kind = "subject" if config.split_by == "subject" else "sequence"
    return (f"warning: split {' and '.join(empty)} will be empty: {units} {kind}{'s' * (units != 1)} split whole "
            f"by --split-ratios {'/'.join(f'{r:g}' for r in config.split_ratios)} "
            f"({', '.join(f'{s} {counts[s]}' for s in SPLITS)} samples); give more --sequences"
            + (", or --split-by sequence" if kind == "subject" else "") + ", or other --split-ratios")


def make_plan(config: GenerateConfig, body: BodyModel) -> Plan:
    """Frames, shapes, splits and shard placement of every sample. A take whose file is bad
    is skipped and listed; the run stops only when no take is usable."""
    motions: list[MotionSequence | None] = []
    skipped = []
    for i in range(sequence_count(config)):
        try:
            motions.append(load_motion(config, i))
        except MocapFileError as exc:
            motions.append(None)
            skipped.append({"sequence": i, "reason": str(exc)})
    if not any(m is not None for m in motions):
        raise UserError(f"no usable motion: all {len(motions)} takes are bad (first: {skipped[0]['reason']})")
    usable = sum(m is not None for m in motions)
    per_sequence = config.frames_per_sequence if config.total_frames is None else -(-config.total_frames // usable)
    used = [m for m in motions if m is not None]
    splits = assign_splits([m.sequence_id for m in used], config.split_ratios,
                           config.seed if config.split_seed is None else config.split_seed,
                           {m.sequence_id: m.subject_id for m in used} if config.split_by == "subject" else None)
    subject_shapes: dict[str, np.ndarray] = {}
    by_split: dict[str, list[SampleSpec]] = {s: [] for s in SPLITS}
    for index, motion in enumerate(motions):
        if motion is None or (config.only_splits is not None and splits[motion.sequence_id] not in config.only_splits):
            continue
        key = motion.sequence_id if body.uses_motion_shape else motion.subject_id
        if key not in subject_shapes:
            subject_shapes[key] = body.subject_shape(rng_for(config.seed, "subject", motion.subject_id), motion)
        frame_rng = rng_for(config.seed, "frames", motion.sequence_id)
        if config.stream_frames is None:
            frames = select_frames(motion.num_frames, per_sequence, frame_rng)
        else:
            frames = contiguous_frames(motion.num_frames, motion.fps, config.stream_frames, frame_rng)
            take_shapes = body.shape_variants(subject_shapes[key], rng_for(config.seed, "variants", motion.sequence_id,
                                                                           "stream"), config.variants)
        for frame in frames:
            shapes = take_shapes if config.stream_frames is not None else body.shape_variants(
                subject_shapes[key], rng_for(config.seed, "variants", motion.sequence_id, int(frame)), config.variants)
            for variant, shape in enumerate(shapes):
                by_split[splits[motion.sequence_id]].append(SampleSpec(
                    sample_id=f"{motion.sequence_id}-f{int(frame):04d}-v{variant}",
                    split=splits[motion.sequence_id], sequence_index=index, sequence_id=motion.sequence_id,
                    subject=motion.subject_id, motion=motion.label, frame_index=int(frame),
                    time_s=float(frame) / float(motion.fps),
                    shape_variant=variant, shape=tuple(float(x) for x in shape)))
    plan = Plan(config, motions, skipped=skipped)
    for split in SPLITS:
        for start in range(0, len(by_split[split]), config.shard_size):
            name = f"{split}-{start // config.shard_size:05d}"
            chunk = [SampleSpec(**{**asdict(s), "shard": name, "row": r})
                     for r, s in enumerate(by_split[split][start:start + config.shard_size])]
            plan.shards[name] = chunk
            plan.samples.extend(chunk)
    return plan
