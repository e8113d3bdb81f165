"""Build one shard: pose its bodies in one batch, sample points, compute exact ground truth,
then what every observation profile's cameras and estimator make of each body."""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from core.seeds import rng_for
from core.types import IDEAL
from generators.bodies import BodyModel, load_body_model
from generators.ground_truth import MeshSDF
from generators.plan import GenerateConfig, SampleSpec, load_motion
from generators.sampling import SurfaceSampler, sample_queries
from generators.sensors.observe import SampleKey, observation_arrays, observe


@dataclass(frozen=True)
class ShardTiming:
    """Seconds spent per stage on one shard."""

    body: float
    sampling: float
    ground_truth: float
    sensors: float


def place_on_floor(vertices: np.ndarray, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift each body vertically so its lowest vertex touches the floor z = 0."""
    dz = vertices[..., 2].min(axis=-1)[:, None]
    offset = np.zeros(vertices.shape[:1] + (1, 3), dtype=vertices.dtype)
    offset[:, :, 2] = dz
    return vertices - offset, keypoints - offset


def pose_samples(body: BodyModel, config: GenerateConfig, specs: list[SampleSpec]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Posed vertices ``(n, V, 3)`` and keypoints ``(n, 32, 3)`` of the specs, standing on the
    floor, and the frame rate ``(n,)`` of each one's motion."""
    motions = {i: load_motion(config, i) for i in sorted({s.sequence_index for s in specs})}
    poses = np.stack([motions[s.sequence_index].poses[s.frame_index] for s in specs])
    trans = np.stack([motions[s.sequence_index].trans[s.frame_index] for s in specs])
    shapes = np.array([s.shape for s in specs])
    heights = np.array([motions[s.sequence_index].pelvis_height or np.nan for s in specs], dtype=float)
    batch = body.pose(poses, trans, shapes, heights)
    fps = np.array([motions[s.sequence_index].fps for s in specs], dtype=float)
    return (*place_on_floor(batch.vertices, batch.keypoints), fps)


def build_shard(body: BodyModel, config: GenerateConfig, specs: list[SampleSpec]) -> tuple[dict[str, np.ndarray], ShardTiming]:
    """The arrays of one shard (docs/ARCHITECTURE.md, a dataset on disk) and the time spent per stage."""
    t0 = time.perf_counter()
    vertices, keypoints, fps = pose_samples(body, config, specs)
    t1 = time.perf_counter()
    faces = body.faces
    n, q = len(specs), config.queries
    out = {
        "keypoints": keypoints.astype(np.float32),
        "surface_points": np.empty((n, config.surface_points, 3), np.float32),
        "surface_normals": np.empty((n, config.surface_points, 3), np.float32),
        "query_points": np.empty((n, q, 3), np.float32),
        "sdf": np.empty((n, q), np.float32),
        "query_stratum": np.empty((n, q), np.uint8),
    }
    cameras = [name for name in config.observations if name != IDEAL]
    for name in cameras:
        out.update(observation_arrays(name, n, config.surface_points))
    sampling = gt = sensing = 0.0
    for i, spec in enumerate(specs):
        ts = time.perf_counter()
        rng = rng_for(config.seed, "sample", spec.sample_id)
        sampler = SurfaceSampler(vertices[i], faces)
        surface = sampler.sample(config.surface_points, rng)
        points, stratum = sample_queries(sampler, q, rng)
        out["surface_points"][i] = surface.points
        out["surface_normals"][i] = surface.normals
        out["query_points"][i] = points
        out["query_stratum"][i] = stratum
        tg = time.perf_counter()
        # Ground truth of the stored (float32) points on the stored (float32) mesh.
        truth = MeshSDF(vertices[i], faces, check=False)
        out["sdf"][i] = truth(out["query_points"][i])
        te = time.perf_counter()
        key = SampleKey(config.seed, spec.sequence_id, spec.shape_variant, spec.frame_index, float(fps[i]), spec.sample_id)
        for name, arrays in observe(tuple(cameras), vertices[i], faces, keypoints[i], key, config.surface_points,
                                    bvh=truth.bvh).items():
            for array, value in arrays.items():
                out[f"{name}/{array}"][i] = value
        sampling += tg - ts
        gt += te - tg
        sensing += time.perf_counter() - te
    if specs[0].split != "train" or config.train_vertices:
        out["vertices"] = vertices.astype(np.float32)
    return out, ShardTiming(body=t1 - t0, sampling=sampling, ground_truth=gt, sensors=sensing)


@lru_cache(maxsize=2)
def worker_body(name: str, smplh_dir: str | None = None) -> BodyModel:
    """The body model of a worker process, loaded once per process; the process's torch and
    numba kernels run on one thread (the workers are the parallelism)."""
    import numba
    import torch

    torch.set_num_threads(1)
    numba.set_num_threads(1)
    return load_body_model(name, smplh_dir)
