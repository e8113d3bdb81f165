"""A split of a :class:`dataset.reader.Dataset` as a PyTorch map-style dataset (``Dataset.torch``).

It stands on the reader's public methods alone (``check``, ``indices``, ``sample_at``) and
imports torch at its first item, so that the reader can offer it without loading torch."""

from __future__ import annotations

import numpy as np

from core.errors import UserError
from core.seeds import rng_for
from core.types import IDEAL


class SDFSamples:
    """A split of ``dataset`` (a :class:`dataset.reader.Dataset`) as a PyTorch map-style dataset
    (``len`` and ``[i]``, what ``torch.utils.data.DataLoader`` takes): item ``i`` is a dict of tensors, ``keypoints (32, 3)``,
    ``keypoint_confidence (32,)``, ``surface_points (S, 3)``, ``query_points (P, 3)``, ``sdf (P,)``
    (float32) and ``query_stratum (P,)`` (int64), with ``sample_id`` (str). Every item of a split
    has the same shapes, so ``torch.utils.data.DataLoader``'s default collate batches them.

    ``queries``: P of the stored queries, drawn anew per epoch (:meth:`set_epoch`) without
    replacement, from (seed, epoch, i) alone, so any worker count sees the same draws; ``None``
    keeps all. Missing keypoints stay NaN (confidence 0): fill them as your method does.
    """

    def __init__(self, dataset, split: str, observation: str = IDEAL, queries: int | None = None,
                 seed: int = 0) -> None:
        dataset.check(observation, split)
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
        import torch

        s = self.dataset.sample_at(self._index[i], self.observation, truth=("query_points", "sdf", "query_stratum"))
        keep = slice(None) if self.queries is None else \
            np.sort(rng_for(self.seed, "dataset-queries", self.epoch, i).permutation(len(s["sdf"]))[:self.queries])
        item = {k: torch.from_numpy(np.ascontiguousarray(s[k])) for k in ("keypoints", "keypoint_confidence",
                                                                          "surface_points")}
        item.update(query_points=torch.from_numpy(s["query_points"][keep]), sdf=torch.from_numpy(s["sdf"][keep]),
                    query_stratum=torch.from_numpy(s["query_stratum"][keep].astype(np.int64)))
        item["sample_id"] = s["sample_id"]
        return item
