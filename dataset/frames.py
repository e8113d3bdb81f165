"""The frames and queries an evaluation runs on, chosen by seed from a dataset's split and
the same for every method of a run.

Every array is read-only: a method gets views of the shared arrays, and one that writes into
its inputs (``points -= origin``) raises instead of corrupting the inputs of the methods after
it and the predictions saved beside its record.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from core.errors import UserError
from core.seeds import rng_for
from core.shards import OBSERVED, Shard, observed_key, shard_path
from core.types import IDEAL, Camera, Mesh, Observation, cameras_at, read_only
from dataset.leakage import identity_of
from dataset.reader import (camera_models, check_observation, check_split, read_card, read_manifest, require_dataset,
                            require_valid)
from generators.sampling import SurfaceSampler, sample_queries, stratum_counts
from generators.visibility import surface_seen


@dataclass(frozen=True)
class EvalSet:
    """``F`` frames (samples) of one split with ``q`` queries each (metres, world frame, z up).

    The observation is that of one profile (``dataset["observation"]``, docs/SENSORS.md):
    keypoints ``(F, 32, 3)`` (NaN where missing), keypoint_confidence ``(F, 32)``,
    surface_points ``(F, S, 3)``, cameras ``cameras[i]`` the cameras of frame i (none under
    ``ideal``); the ground truth: vertices ``(F, V, 3)`` or ``None``
    when the split stores no meshes, faces ``(Fc, 3)``, query_points ``(F, q, 3)``, sdf
    ``(F, q)`` ground truth, stratum ``(F, q)`` (0 near, 1 mid, 2 uniform); all float32/uint8.
    ``sequence_ids[i]`` is frame i's sequence (the unit the intervals resample) and
    ``subject_ids[i]`` its performer; ``identity``
    describes the whole split (:func:`dataset.leakage.identity_of`), for the leakage check
    of learned methods.
    """

    dataset: dict          # name, version, content_hash, split, observation
    sample_ids: list[str]
    sequence_ids: list[str]
    subject_ids: list[str]
    identity: dict
    keypoints: np.ndarray
    keypoint_confidence: np.ndarray
    surface_points: np.ndarray
    cameras: tuple[tuple[Camera, ...], ...]
    vertices: np.ndarray | None
    faces: np.ndarray
    query_points: np.ndarray
    sdf: np.ndarray
    stratum: np.ndarray

    def observation(self, i: int, inputs: frozenset[str]) -> Observation:
        """Frame ``i`` as a method that declares ``inputs`` may see it."""
        mesh = None
        if "mesh" in inputs:
            if self.vertices is None:
                raise UserError(f"split {self.dataset['split']!r} stores no meshes, which oracle methods need "
                                "(evaluate on val/test, or generate with --train-vertices)")
            mesh = Mesh(self.vertices[i], self.faces)
        return Observation.for_inputs(inputs, self.keypoints[i], self.surface_points[i], mesh,
                                      self.keypoint_confidence[i], self.cameras[i])

    def subset(self, frames: list[int]) -> "EvalSet":
        """The same eval set on ``frames`` (indices into it) only, in that order."""
        pick = list(frames)
        return dataclasses.replace(
            self, sample_ids=[self.sample_ids[i] for i in pick], sequence_ids=[self.sequence_ids[i] for i in pick],
            subject_ids=[self.subject_ids[i] for i in pick], keypoints=self.keypoints[pick], keypoint_confidence=self.keypoint_confidence[pick],
            surface_points=self.surface_points[pick], cameras=tuple(self.cameras[i] for i in pick),
            vertices=None if self.vertices is None else self.vertices[pick], query_points=self.query_points[pick],
            sdf=self.sdf[pick], stratum=self.stratum[pick])

    @cached_property
    def seen(self) -> np.ndarray | None:
        """``(F, q)`` bool: the body surface nearest to each query was in some camera's sight in
        its frame (:func:`generators.visibility.surface_seen`); ``None`` without cameras (``ideal``)
        or without stored meshes."""
        if self.vertices is None or not any(self.cameras):
            return None
        return read_only(np.stack([surface_seen(self.vertices[f], self.faces, self.query_points[f], self.cameras[f])
                                   for f in range(len(self.sample_ids))]))

    def groups(self) -> np.ndarray:
        """``(F, q)`` int64: the index of each query's sequence among the frames' distinct sequences."""
        index = {seq: i for i, seq in enumerate(sorted(set(self.sequence_ids)))}
        per_frame = np.array([index[s] for s in self.sequence_ids], dtype=np.int64)
        return np.repeat(per_frame[:, None], self.sdf.shape[1], axis=1)

    def timing_points(self, frame: int, count: int, seed: int, run: int) -> np.ndarray:
        """``(count, 3)`` float32 distinct points for timed run ``run`` on ``frame``, drawn anew by
        the dataset's strata law (near / mid / uniform, :func:`generators.sampling.sample_queries`)
        from the frame's mesh; timing needs no ground truth. Without stored meshes (a train split
        generated without ``--train-vertices``), ``count`` of the frame's stored queries at most."""
        rng = rng_for(seed, "timing-points", frame, count, run)
        if self.vertices is not None:
            points, _ = sample_queries(SurfaceSampler(self.vertices[frame], self.faces), count, rng)
            return read_only(points.astype(np.float32))
        if count > self.query_points.shape[1]:
            raise UserError(f"split {self.dataset['split']!r} stores no meshes to draw {count} timing points from "
                            f"(it keeps {self.query_points.shape[1]} queries per frame); time on val/test, or "
                            "lower --sizes")
        return self.query_points[frame][np.sort(rng.permutation(self.query_points.shape[1])[:count])]


def subsample_queries(stratum: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of ``count`` queries drawn without replacement, keeping each stratum's
    share of the stored queries ``stratum (Q,)``."""
    stored = np.bincount(stratum, minlength=3)
    wanted = stratum_counts(count, tuple(stored / stored.sum()))
    picks = []
    for s, n in enumerate(wanted):
        pool = np.flatnonzero(stratum == s)
        picks.append(rng.choice(pool, size=n, replace=False))
    return np.sort(np.concatenate(picks))


def load_eval_set(root: Path, split: str = "test", frames: int = 100, queries: int = 1000, seed: int = 0,
                  check: bool = True, observation: str = IDEAL) -> EvalSet:
    """``frames`` samples of ``split`` chosen by ``seed`` (all of them if the split has fewer),
    each with ``queries`` of its stored queries subsampled per stratum, observed as profile
    ``observation`` sees them (the frames and queries do not depend on the profile). With
    ``check`` the dataset must pass :func:`dataset.validate.validate_dataset` first."""
    root = require_valid(Path(root)) if check else require_dataset(Path(root))
    card = read_card(root)
    stored_q = card["config"]["queries"]
    if not 1 <= queries <= stored_q:
        raise UserError(f"--queries must be between 1 and the dataset's {stored_q} queries per sample, got {queries}")
    if frames < 1:
        raise UserError(f"--frames must be at least 1, got {frames}")
    check_observation(root, card, observation)
    m = read_manifest(root, ["sample_id", "split", "shard", "row", "sequence_id", "subject"])
    check_split(root, m["split"], split)
    in_split = [i for i, s in enumerate(m["split"]) if s == split]
    chosen = sorted(rng_for(seed, "eval-frames", split).permutation(in_split)[:frames].tolist())

    faces = np.load(root / "faces.npy")
    parts: dict[str, list] = {k: [] for k in ("keypoints", "keypoint_confidence", "surface_points", "camera_poses",
                                              "vertices", "query_points", "sdf", "query_stratum")}
    by_shard: dict[str, list[int]] = {}
    for i in chosen:
        by_shard.setdefault(m["shard"][i], []).append(i)
    order = []
    for shard, rows in by_shard.items():
        stored = Shard(shard_path(root, shard))
        arrays = stored.arrays(("vertices", "query_points", "sdf", "query_stratum"))
        arrays.update({k: stored[observed_key(k, observation)] for k in OBSERVED
                       if observed_key(k, observation) in stored})
        for i in rows:
            r = m["row"][i]
            keep = subsample_queries(arrays["query_stratum"][r], queries, rng_for(seed, "eval-queries", m["sample_id"][i]))
            for k in OBSERVED:
                if k in arrays:
                    parts[k].append(arrays[k][r])
            if "vertices" in arrays:
                parts["vertices"].append(arrays["vertices"][r])
            parts["query_points"].append(arrays["query_points"][r][keep])
            parts["sdf"].append(arrays["sdf"][r][keep])
            parts["query_stratum"].append(arrays["query_stratum"][r][keep])
            order.append(i)
    has_mesh = len(parts["vertices"]) == len(order)
    arrays = {k: read_only(np.stack(v)) for k, v in parts.items() if v and (k != "vertices" or has_mesh)}
    confidence = arrays.get("keypoint_confidence", read_only(np.ones(arrays["keypoints"].shape[:2], np.float32)))
    models = camera_models(card, observation) if "camera_poses" in arrays else []
    cameras = tuple(cameras_at(arrays["camera_poses"][f], models) if models else () for f in range(len(order)))
    return EvalSet(
        dataset={"name": card["name"], "version": card["version"], "content_hash": card["content_hash"],
                 "split": split, "observation": observation},
        sample_ids=[m["sample_id"][i] for i in order], sequence_ids=[m["sequence_id"][i] for i in order],
        subject_ids=[m["subject"][i] for i in order], identity=identity_of(card, m, split),
        keypoints=arrays["keypoints"], keypoint_confidence=confidence, surface_points=arrays["surface_points"],
        cameras=cameras, vertices=arrays.get("vertices"),
        faces=read_only(faces), query_points=arrays["query_points"], sdf=arrays["sdf"],
        stratum=arrays["query_stratum"])
