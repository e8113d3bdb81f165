"""A dataset from Python: its card, its manifest as a pandas DataFrame, its samples as numpy
and as a PyTorch ``Dataset``.

    >>> ds = open_dataset("data/synthetic/1.4.0")          # validated first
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
import torch
import torch.utils.data

from baselines.base import INPUTS, Camera, Mesh, Observation
from generators.errors import UserError
from generators.plan import rng_for
from generators.sensors.profiles import IDEAL, CameraModel

OBSERVED = ("keypoints", "keypoint_confidence", "surface_points", "camera_poses")
TRUTH = ("query_points", "sdf", "query_stratum", "surface_normals", "vertices")
IDENTITY = ("sample_id", "split", "sequence_id", "subject", "motion", "frame_index", "shape_variant")


def require_dataset(root: Path) -> Path:
    """``root`` if it is a dataset directory, else a :class:`UserError` saying what to pass."""
    root = Path(root)
    if not (root / "manifest.parquet").exists():
        raise UserError(f"{root} is not a dataset directory (no manifest.parquet); pass DIR/<dataset>/<version>")
    return root


def require_valid(root: Path) -> Path:
    """``root`` if it is a dataset that passes :func:`generators.validate.validate_dataset`, else
    a :class:`UserError` naming the first problem."""
    from generators.validate import validate_dataset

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


class _Shard:
    """One shard's arrays, each decoded on first use (a sample of one profile needs a few of
    them; the meshes and the other profiles stay on disk)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        with np.load(path) as z:
            self.files = frozenset(z.files)
        self._arrays: dict[str, np.ndarray] = {}

    def __contains__(self, key: str) -> bool:
        return key in self.files

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._arrays:
            with np.load(self.path) as z:
                self._arrays[key] = z[key]
        return self._arrays[key]


class Dataset:
    """A generated dataset, read shard by shard (the last ``cache_shards`` shards kept, each array
    decoded when first asked for)."""

    def __init__(self, root: Path, cache_shards: int = 2) -> None:
        self.root = Path(root)
        self.card: dict = json.loads((self.root / "dataset.json").read_text())
        self._cache: OrderedDict[str, _Shard] = OrderedDict()
        self._cache_shards = max(1, cache_shards)

    def __repr__(self) -> str:
        return (f"Dataset({self.card['name']} {self.card['version']}, {len(self)} samples, "
                f"observations {', '.join(self.observations)}, at {self.root})")

    def __len__(self) -> int:
        return len(self._rows["sample_id"])

    @property
    def observations(self) -> tuple[str, ...]:
        """The observation profiles every sample holds (docs/SENSORS.md)."""
        return tuple(self.card["config"].get("observations", [IDEAL]))

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(s for s in ("train", "val", "test") if s in set(self._rows["split"]))

    @cached_property
    def faces(self) -> np.ndarray:
        """``(F, 3)`` int triangle indices shared by every stored mesh."""
        return np.load(self.root / "faces.npy")

    @cached_property
    def _rows(self) -> dict[str, list]:
        import pyarrow.parquet as pq

        return pq.read_table(self.root / "manifest.parquet", columns=list(IDENTITY) + ["shard", "row"]).to_pydict()

    def manifest(self):
        """Every sample's row (identity, shard, row, shape, pose, trans) as a pandas DataFrame."""
        import pandas as pd

        return pd.read_parquet(self.root / "manifest.parquet")

    def _check(self, observation: str, split: str | None) -> None:
        if observation not in self.observations:
            raise UserError(f"{self.root} holds no observation {observation!r}; it holds: {', '.join(self.observations)}")
        if split is not None and split not in self.splits:
            raise UserError(f"split {split!r} of {self.root} has no samples; splits: {', '.join(self.splits)}")

    def _shard(self, name: str) -> "_Shard":
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        shard = self._cache[name] = _Shard(self.root / "shards" / f"{name}.npz")
        while len(self._cache) > self._cache_shards:
            self._cache.popitem(last=False)
        return shard

    def _sample(self, i: int, observation: str, truth: tuple[str, ...] = TRUTH) -> dict:
        rows = self._rows
        arrays = self._shard(rows["shard"][i])
        r = rows["row"][i]
        prefix = "" if observation == IDEAL else f"{observation}/"
        sample = {k: rows[k][i] for k in IDENTITY}
        sample["observation"] = observation
        for k in OBSERVED:
            if prefix + k in arrays:
                sample[k] = arrays[prefix + k][r]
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
        self._check(observation, None)
        try:
            i = self._rows["sample_id"].index(sample_id)
        except ValueError:
            raise UserError(f"no sample {sample_id!r} in {self.root}; sample ids are in manifest.parquet") from None
        return self._sample(i, observation)

    def samples(self, split: str | None = None, observation: str = IDEAL) -> Iterator[dict]:
        """Every sample of ``split`` (all if ``None``) in stored order, as ``observation`` saw it."""
        self._check(observation, split)
        return (self._sample(i, observation) for i in self.indices(split))

    def observation(self, sample: dict, inputs: frozenset[str] = INPUTS) -> Observation:
        """What an :class:`baselines.base.SDFMethod` that declares ``inputs`` may see of ``sample``:
        pass ``method.inputs``. The mesh is there only where the split stores it."""
        models = [CameraModel.from_dict(c) for c in self.card["observations"][sample["observation"]]["cameras"]] \
            if "camera_poses" in sample else []
        cameras = tuple(Camera(pose.astype(np.float64), m) for pose, m in zip(sample.get("camera_poses", ()), models))
        mesh = Mesh(sample["vertices"], self.faces) if "vertices" in sample else None
        if "mesh" in inputs and mesh is None:
            raise UserError(f"split {sample['split']!r} stores no meshes, which oracle methods need")
        return Observation.for_inputs(inputs, sample["keypoints"], sample["surface_points"], mesh,
                                      sample["keypoint_confidence"], cameras)

    def torch(self, split: str, observation: str = IDEAL, queries: int | None = None, seed: int = 0) -> "SDFSamples":
        """``split`` as a PyTorch ``Dataset`` (:class:`SDFSamples`)."""
        return SDFSamples(self, split, observation, queries, seed)


class SDFSamples(torch.utils.data.Dataset):
    """A split as a PyTorch ``Dataset``: item ``i`` is a dict of tensors, ``keypoints (32, 3)``,
    ``keypoint_confidence (32,)``, ``surface_points (S, 3)``, ``query_points (P, 3)``, ``sdf (P,)``
    (float32) and ``query_stratum (P,)`` (int64), with ``sample_id`` (str). Every item of a split
    has the same shapes, so ``torch.utils.data.DataLoader``'s default collate batches them.

    ``queries``: P of the stored queries, drawn anew per epoch (:meth:`set_epoch`) without
    replacement, from (seed, epoch, i) alone, so any worker count sees the same draws; ``None``
    keeps all. Missing keypoints stay NaN (confidence 0): fill them as your method does.
    """

    def __init__(self, dataset: Dataset, split: str, observation: str = IDEAL, queries: int | None = None,
                 seed: int = 0) -> None:
        dataset._check(observation, split)
        stored = dataset.card["config"]["queries"]
        if queries is not None and not 1 <= queries <= stored:
            raise UserError(f"queries must be between 1 and the dataset's {stored} per sample, got {queries}")
        self.dataset, self.split, self.observation = dataset, split, observation
        self.queries, self.seed, self.epoch = queries, seed, 0
        self._index = dataset.indices(split)

    def __len__(self) -> int:
        return len(self._index)

    def set_epoch(self, epoch: int) -> None:
        """Queries drawn from now on are those of ``epoch``."""
        self.epoch = epoch

    def __getitem__(self, i: int) -> dict:
        s = self.dataset._sample(self._index[i], self.observation, truth=("query_points", "sdf", "query_stratum"))
        keep = slice(None) if self.queries is None else \
            np.sort(rng_for(self.seed, "dataset-queries", self.epoch, i).permutation(len(s["sdf"]))[:self.queries])
        item = {k: torch.from_numpy(np.ascontiguousarray(s[k])) for k in ("keypoints", "keypoint_confidence",
                                                                          "surface_points")}
        item.update(query_points=torch.from_numpy(s["query_points"][keep]), sdf=torch.from_numpy(s["sdf"][keep]),
                    query_stratum=torch.from_numpy(s["query_stratum"][keep].astype(np.int64)))
        item["sample_id"] = s["sample_id"]
        return item
