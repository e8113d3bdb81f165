"""A dataset from Python: its card, its manifest as a pandas DataFrame, its samples as numpy
and as a PyTorch ``Dataset``.

    >>> ds = open_dataset("data/synthetic/1.7.0")          # validated first
    >>> ds.manifest().groupby("split").size()
    >>> sample = next(ds.samples("test", observation="tof-1"))
    >>> train = ds.torch("train", observation="tof-1", queries=1024)

A sample is a dict (world frame, metres, z up; docs/ARCHITECTURE.md):

* identity: ``sample_id``, ``split``, ``sequence_id``, ``subject``, ``motion``, ``frame_index``,
  ``shape_variant``, ``observation`` (the profile its observed arrays are from);
* what the profile observed: ``keypoints (32, 3)`` float32 (NaN where the estimator gives
  none), ``keypoint_confidence (32,)`` float32 (1 seen, 0.3 occluded, 0 missing; ones under
  ``ideal``), ``surface_points (2048, 3)`` float32 and, under a camera profile,
  ``camera_poses (C, 4, 4)`` float32 (camera to world; the intrinsics are on the card);
* ground truth: ``query_points (Q, 3)`` float32, ``sdf (Q,)`` float32 (positive outside),
  ``query_stratum (Q,)`` uint8 (0 near, 1 mid, 2 uniform), ``surface_normals (2048, 3)``
  float32 of the ideal points, and ``vertices (V, 3)`` float32 where the split stores meshes
  (val and test; train with ``--train-vertices``); the faces are :attr:`Dataset.faces`.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from core.errors import UserError
from core.shards import OBSERVED, Shard, observed_key, shard_path
from core.types import IDEAL, INPUTS, CameraModel, Mesh, Observation, cameras_at
from dataset.leakage import identity_of
from dataset.torch_samples import SDFSamples
from dataset.validate import validate_dataset

TRUTH = ("query_points", "sdf", "query_stratum", "surface_normals", "vertices")
IDENTITY = ("sample_id", "split", "sequence_id", "subject", "motion", "frame_index", "shape_variant")


def require_dataset(root: Path) -> Path:
    """``root`` if it is a dataset directory, else a :class:`UserError` saying what to pass."""
    root = Path(root)
    if not (root / "manifest.parquet").exists():
        raise UserError(f"{root} is not a dataset directory (no manifest.parquet); pass DIR/<dataset>/<version>")
    return root


def require_valid(root: Path) -> Path:
    """``root`` if it is a dataset that passes :func:`dataset.validate.validate_dataset`, else
    a :class:`UserError` naming the first problem."""
    root = require_dataset(root)
    problems = validate_dataset(root)
    if problems:
        more = f" (and {len(problems) - 1} more; run: python cli.py validate --data {root})" if len(problems) > 1 else ""
        raise UserError(f"{root} fails validation: {problems[0]}{more}")
    return root


def open_dataset(root: str | Path, validate: bool = True, cache_shards: int = 2) -> "Dataset":
    """The dataset in ``root`` (``DIR/<dataset>/<version>``), checked by ``validate`` first
    (schema, hashes, leakage, shapes, NaNs: a few seconds per thousand samples)."""
    return Dataset(require_valid(Path(root)) if validate else require_dataset(Path(root)), cache_shards)


def read_card(root: Path) -> dict:
    """The dataset card ``dataset.json`` of ``root``."""
    return json.loads((Path(root) / "dataset.json").read_text())


def read_manifest(root: Path, columns: list[str]) -> dict[str, list]:
    """Columns of ``manifest.parquet``, one list each, in stored (sample) order."""
    return pq.read_table(Path(root) / "manifest.parquet", columns=columns).to_pydict()


def split_identity(root: Path, split: str) -> dict:
    """:func:`dataset.leakage.identity_of` the split ``split`` of the dataset at ``root``."""
    return identity_of(read_card(root), read_manifest(root, ["split", "sequence_id", "subject"]), split)


def observations_of(card: dict) -> tuple[str, ...]:
    """The observation profiles every sample of the dataset holds (docs/SENSORS.md)."""
    return tuple(card["config"].get("observations", [IDEAL]))


def check_observation(root: Path, card: dict, observation: str) -> None:
    """A :class:`UserError` unless the dataset at ``root`` holds profile ``observation``."""
    held = observations_of(card)
    if observation not in held:
        raise UserError(f"{root} holds no observation {observation!r}; it holds: {', '.join(held)} "
                        "(regenerate with --observations to add profiles)")


def check_split(root: Path, splits: list[str], split: str) -> None:
    """A :class:`UserError` unless ``split`` is among the manifest's ``splits`` column."""
    if split not in splits:
        present = [s for s in ("train", "val", "test") if s in splits]
        raise UserError(f"split {split!r} of {root} has no samples; splits: {', '.join(present)}")


def camera_models(card: dict, observation: str) -> list[CameraModel]:
    """The models of profile ``observation``'s cameras, in stored order (none under ``ideal``)."""
    return [CameraModel.from_dict(c) for c in card["observations"][observation]["cameras"]] \
        if observation != IDEAL else []


class Dataset:
    """A generated dataset, read shard by shard (the last ``cache_shards`` shards kept, each array
    decoded when first asked for)."""

    def __init__(self, root: Path, cache_shards: int = 2) -> None:
        self.root = Path(root)
        self.card: dict = read_card(self.root)
        self._cache: OrderedDict[str, Shard] = OrderedDict()
        self._cache_shards = max(1, cache_shards)

    def __repr__(self) -> str:
        return (f"Dataset({self.card['name']} {self.card['version']}, {len(self)} samples, "
                f"observations {', '.join(self.observations)}, at {self.root})")

    def __len__(self) -> int:
        return len(self._rows["sample_id"])

    @property
    def observations(self) -> tuple[str, ...]:
        """The observation profiles every sample holds (docs/SENSORS.md)."""
        return observations_of(self.card)

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(s for s in ("train", "val", "test") if s in set(self._rows["split"]))

    @cached_property
    def faces(self) -> np.ndarray:
        """``(F, 3)`` int triangle indices shared by every stored mesh."""
        return np.load(self.root / "faces.npy")

    @cached_property
    def _rows(self) -> dict[str, list]:
        return read_manifest(self.root, list(IDENTITY) + ["shard", "row"])

    def manifest(self):
        """Every sample's row (identity, shard, row, shape, pose, trans) as a pandas DataFrame."""
        return pd.read_parquet(self.root / "manifest.parquet")

    def check(self, observation: str, split: str | None = None) -> None:
        """A :class:`UserError` where the dataset has no profile ``observation`` or no split ``split``."""
        check_observation(self.root, self.card, observation)
        if split is not None:
            check_split(self.root, list(self.splits), split)

    def _shard(self, name: str) -> Shard:
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        shard = self._cache[name] = Shard(shard_path(self.root, name))
        while len(self._cache) > self._cache_shards:
            self._cache.popitem(last=False)
        return shard

    def sample_at(self, i: int, observation: str, truth: tuple[str, ...] = TRUTH) -> dict:
        """The sample of manifest row ``i`` as ``observation`` saw it, with the ground truth ``truth``."""
        rows = self._rows
        arrays = self._shard(rows["shard"][i])
        r = rows["row"][i]
        sample = {k: rows[k][i] for k in IDENTITY}
        sample["observation"] = observation
        for k in OBSERVED:
            if observed_key(k, observation) in arrays:
                sample[k] = arrays[observed_key(k, observation)][r]
        sample.setdefault("keypoint_confidence", np.ones(len(sample["keypoints"]), np.float32))
        for k in truth:
            if k in arrays:
                sample[k] = arrays[k][r]
        return sample

    def indices(self, split: str | None = None) -> list[int]:
        """Manifest rows of ``split`` (all splits if ``None``), in stored order."""
        return [i for i, s in enumerate(self._rows["split"]) if split is None or s == split]

    def sample(self, sample_id: str, observation: str = IDEAL) -> dict:
        """One sample by id, as ``observation`` saw it."""
        self.check(observation, None)
        try:
            i = self._rows["sample_id"].index(sample_id)
        except ValueError:
            raise UserError(f"no sample {sample_id!r} in {self.root}; sample ids are in manifest.parquet") from None
        return self.sample_at(i, observation)

    def samples(self, split: str | None = None, observation: str = IDEAL) -> Iterator[dict]:
        """Every sample of ``split`` (all if ``None``) in stored order, as ``observation`` saw it."""
        self.check(observation, split)
        return (self.sample_at(i, observation) for i in self.indices(split))

    def observation(self, sample: dict, inputs: frozenset[str] = INPUTS) -> Observation:
        """What an :class:`baselines.base.SDFMethod` that declares ``inputs`` may see of ``sample``:
        pass ``method.inputs``. The mesh is there only where the split stores it."""
        cameras = cameras_at(sample["camera_poses"], camera_models(self.card, sample["observation"])) \
            if "camera_poses" in sample else ()
        mesh = Mesh(sample["vertices"], self.faces) if "vertices" in sample else None
        if "mesh" in inputs and mesh is None:
            raise UserError(f"split {sample['split']!r} stores no meshes, which oracle methods need")
        return Observation.for_inputs(inputs, sample["keypoints"], sample["surface_points"], mesh,
                                      sample["keypoint_confidence"], cameras)

    def torch(self, split: str, observation: str = IDEAL, queries: int | None = None, seed: int = 0) -> SDFSamples:
        """``split`` as a PyTorch map-style dataset (:class:`dataset.torch_samples.SDFSamples`;
        torch is imported at its first item, so that reading a dataset with numpy never loads it)."""
        return SDFSamples(self, split, observation, queries, seed)
