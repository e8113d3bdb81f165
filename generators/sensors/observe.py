"""A sample's observation under every requested profile (``docs/SENSORS.md``).

The draws are keyed so that profiles that share hardware share measurements: ``tof-1``,
``tof-2`` and ``tof-1-mono`` see the same camera-A depth frame, and the ``rgbd`` profiles the
same estimator errors (they differ only in which joints their cameras see). Every draw comes
from the dataset seed and the sample's identity, never from the worker or the shard.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.seeds import rng_for
from core.types import IDEAL
from generators.mesh_bvh import TriangleBVH
from generators.sensors.depth import DepthView, RayCaster, depth_view
from generators.sensors.keypoints import ar1_state, estimate_keypoints, nearest_distance, occluded_joints
from generators.sensors.profiles import POINTS_PER_OBSERVATION, PROFILES, KeypointModel
from generators.sensors.rig import RigDraw, camera_poses, rig_draw
from schemas import load_schema


def observation_arrays(profile: str, samples: int, points: int = POINTS_PER_OBSERVATION) -> dict[str, np.ndarray]:
    """Empty shard arrays of one camera profile for ``samples`` samples, named ``<profile>/<array>``,
    with the shapes and dtypes of ``schemas/shard.schema.json`` (``observation_arrays``)."""
    sizes = {"n": samples, "S": points, "C": len(PROFILES[profile].cameras)}
    return {f"{profile}/{name}": np.empty(tuple(sizes.get(d, d) for d in spec["shape"]), spec["dtype"])
            for name, spec in load_schema("shard")["observation_arrays"].items()}


@dataclass(frozen=True)
class SampleKey:
    """Who a sample is, for its draws: the dataset seed, its sequence, shape variant, frame
    (and the motion's frame rate, for the temporal correlation) and its id."""

    seed: int
    sequence_id: str
    variant: int
    frame_index: int
    fps: float
    sample_id: str


def tof_offset_draw(seed: int, role: str, camera: str, sequence_id: str) -> float:
    """The draw in [-1, 1] that scales a ToF camera's systematic offset (11 mm + 0.1 % of z):
    one per camera and sequence, the same for every frame and shape variant of the sequence."""
    return float(rng_for(seed, "depth-offset", role, camera, sequence_id).uniform(-1.0, 1.0))


def keypoint_error_state(key: SampleKey, estimator: KeypointModel) -> np.ndarray:
    """``(33, 3)`` unit-variance AR(1) state of ``estimator``'s error at ``key``'s frame (32
    joints, then the skeleton offset): one path per sequence and shape variant, so consecutive
    frames of a sequence are estimated with correlated errors."""
    return ar1_state(rng_for(key.seed, "keypoint-error", estimator.name, key.sequence_id, key.variant),
                     key.frame_index, key.fps, estimator.rho, (33, 3))


def observe(profiles: tuple[str, ...], vertices: np.ndarray, faces: np.ndarray, keypoints: np.ndarray,
            key: SampleKey, points: int = POINTS_PER_OBSERVATION,
            draw: RigDraw | None = None, bvh: TriangleBVH | None = None) -> dict[str, dict[str, np.ndarray]]:
    """``{profile: arrays}`` for every camera profile in ``profiles`` (``ideal`` is the sample's
    own area-weighted points and is not built here). Arrays: ``surface_points (points, 3)``,
    ``keypoints (32, 3)`` (NaN where missing), ``keypoint_confidence (32,)``, ``camera_poses
    (C, 4, 4)`` world-from-camera, ``valid_pixels (C,)``. The rig is the sequence's
    (:func:`generators.sensors.rig.rig_draw`) unless ``draw`` gives another (a scene whose robot
    stands where it stands). ``bvh``: the mesh's tree, when the caller has built it (for the
    stereo pair's line of sight). Raises ``ValueError`` when no camera of a profile measured a
    point (the person left the view)."""
    poses = camera_poses(keypoints, draw or rig_draw(key.seed, key.sequence_id))
    caster = None
    views: dict[tuple[str, str], DepthView] = {}
    reach: dict[tuple[str, str], np.ndarray] = {}     # per view: each joint's distance to the surface it saw
    temporal: dict[str, np.ndarray] = {}
    occlusion: dict[tuple, np.ndarray] = {}
    depth_under_skin = nearest_distance(keypoints, vertices)
    out = {}
    for name in profiles:
        if name == IDEAL:
            continue
        profile = PROFILES[name]
        for role, model in profile.cameras:
            if (role, model.name) not in views:
                caster = caster or RayCaster(vertices, faces, bvh)
                offset = tof_offset_draw(key.seed, role, model.name, key.sequence_id)
                views[role, model.name] = depth_view(caster, model, poses[role],
                                                     rng_for(key.seed, "depth", role, model.name, key.sample_id), offset)
        seen = [views[role, model.name] for role, model in profile.cameras]
        cloud = np.concatenate([v.points for v in seen])
        if len(cloud) == 0:
            raise ValueError(f"sample {key.sample_id}: no camera of profile {name} measured a point of the body")
        pick = rng_for(key.seed, "observed-points", name, key.sample_id).choice(
            len(cloud), points, replace=len(cloud) < points)
        est = profile.keypoints
        if est.name not in temporal:
            temporal[est.name] = keypoint_error_state(key, est)
        rig = tuple(profile.cameras) + (est.occluded_radius,)
        if rig not in occlusion:
            for role, model in profile.cameras:
                if (role, model.name) not in reach:
                    reach[role, model.name] = nearest_distance(keypoints, views[role, model.name].surface)
            seen_distance = np.min([reach[role, model.name] for role, model in profile.cameras], axis=0)
            occlusion[rig] = occluded_joints(depth_under_skin, seen_distance, est.occluded_radius)
        occluded = occlusion[rig]
        kp, confidence = estimate_keypoints(keypoints, est, temporal[est.name], occluded,
                                            rng_for(key.seed, "keypoint-draws", est.name, key.sample_id))
        out[name] = {"surface_points": cloud[pick].astype(np.float32), "keypoints": kp.astype(np.float32),
                     "keypoint_confidence": confidence.astype(np.float32),
                     "camera_poses": np.stack([poses[role] for role, _ in profile.cameras]).astype(np.float32),
                     "valid_pixels": np.array([v.valid_pixels for v in seen], np.int32)}
    return out
