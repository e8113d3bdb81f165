"""Training samples from a dataset's NPZ shards: a torch ``Dataset`` with an LRU cache of shards.

Each item is one sample (one posed body) with ``queries`` of its stored query points drawn
at random per epoch, so every epoch sees other queries of the same bodies. Draws depend only
on (seed, epoch, sample index): a resumed run sees the same queries as an uninterrupted one.
For the ``local`` variant an item also carries its queries' local features. On a sample's
first use its oriented point cloud is built and the cloud's winding number computed at all
its stored queries (about 0.2 s); both are kept with its shard in the cache, the
winding-number octree (23 MB) is not.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

from baselines.geometry import fill_missing_keypoints
from baselines.nearest_point import winding_number
from baselines.posefilm.local_features import frame_cloud, local_features
from core.errors import UserError
from core.seeds import rng_for
from core.shards import Shard, observed_key, shard_path
from core.types import IDEAL, UNIFORM
from dataset.reader import check_observation, read_card, read_manifest, require_dataset


class ShardSamples(torch.utils.data.Dataset):
    """The samples of one split.

    Args:
        root: dataset directory ``DIR/<dataset>/<version>``.
        split: ``train``, ``val`` or ``test``.
        queries: P, query points drawn per sample per epoch.
        seed: seeds the draws.
        uniform_only: draw only from the uniform stratum (the "w/o stratified sampling" ablation).
        cache_shards: how many decoded shards stay in memory.
        neighbours: k of the local features (the ``local`` variant); 0 for none.
        observation: the observation profile whose keypoints and surface points the model sees
            (docs/SENSORS.md; default ``ideal``); missing keypoints are put at their nearest present
            ancestor (:func:`baselines.geometry.fill_missing_keypoints`), as the method does.
    """

    def __init__(self, root: Path, split: str, queries: int, seed: int = 0, uniform_only: bool = False,
                 cache_shards: int = 8, neighbours: int = 0, observation: str = IDEAL) -> None:
        self.root = require_dataset(Path(root))
        self.card = read_card(self.root)
        m = read_manifest(self.root, ["split", "shard", "row"])
        self.index = [(s, r) for sp, s, r in zip(m["split"], m["shard"], m["row"]) if sp == split]
        self.split, self.queries, self.seed, self.uniform_only = split, queries, seed, uniform_only
        self.cache_shards, self.neighbours = cache_shards, neighbours
        self._cache: OrderedDict[str, dict[str, np.ndarray]] = OrderedDict()
        self.epoch = 0
        check_observation(self.root, self.card, observation)
        self.observed = {k: observed_key(k, observation) for k in ("keypoints", "surface_points")}
        stored = self.card["config"]["queries"]
        if queries > stored:
            raise UserError(f"{queries} queries per sample asked, the dataset stores {stored}")

    def __len__(self) -> int:
        return len(self.index)

    def set_epoch(self, epoch: int) -> None:
        """Queries drawn from now on are those of ``epoch``."""
        self.epoch = epoch

    def shard(self, name: str) -> dict[str, np.ndarray]:
        """The arrays of one shard, from the LRU cache when it holds them."""
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        stored = Shard(shard_path(self.root, name)).arrays(("query_points", "sdf", "query_stratum",
                                                            *self.observed.values()))
        arrays = {k: stored[k] for k in ("query_points", "sdf", "query_stratum")}
        arrays.update({k: stored[key] for k, key in self.observed.items()})
        if np.isnan(arrays["keypoints"]).any():
            arrays["keypoints"] = np.stack([fill_missing_keypoints(k) for k in arrays["keypoints"]]).astype(np.float32)
        if self.neighbours:                         # per row: (point cloud, winding numbers), built on first use
            arrays["clouds"] = [None] * len(arrays["sdf"])
        self._cache[name] = arrays
        if len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return arrays

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        name, row = self.index[i]
        a = self.shard(name)
        rng = rng_for(self.seed, "train-queries", self.epoch, i)
        pool = np.flatnonzero(a["query_stratum"][row] == UNIFORM) if self.uniform_only else None
        pick = rng.choice(pool, self.queries, replace=len(pool) < self.queries) if pool is not None \
            else rng.choice(a["sdf"].shape[1], self.queries, replace=False)
        item = {
            "keypoints": torch.from_numpy(a["keypoints"][row]),
            "surface": torch.from_numpy(a["surface_points"][row]),
            "queries": torch.from_numpy(a["query_points"][row][pick]),
            "sdf": torch.from_numpy(a["sdf"][row][pick]),
        }
        if self.neighbours:
            if a["clouds"][row] is None:
                cloud = frame_cloud(a["surface_points"][row], a["keypoints"][row])
                a["clouds"][row] = (dataclasses.replace(cloud, octree=None), winding_number(cloud, a["query_points"][row]))
            cloud, winding = a["clouds"][row]
            item["local"] = torch.from_numpy(local_features(cloud, a["query_points"][row][pick], self.neighbours,
                                                            winding[pick]))
        return item
