"""Where the cameras stand: the HRC rig of ``docs/SENSORS.md``, placed per sequence by seed.

World frame: metres, z up, floor at z = 0. Camera frame (OpenCV): x right, y down, z along the
optical axis. A camera pose is the ``(4, 4)`` world-from-camera transform.

The rig is drawn once per sequence (distance, bearing, side and jitter, from the seed and the
sequence id) and laid out around each frame's pelvis and facing direction, so that every
frame is seen as the spec places the person: 0.8-1.6 m from the robot base, facing it within
+-45 deg. Camera A stands 1 m behind the base at 2.0 m, aimed at the torso (about 20-25 deg
down); camera B at 90 deg to the side, 2.2 m high, 2 m from the person. Each camera's
position is jittered by up to +-0.2 m per axis and its orientation by up to +-5 deg per axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.seeds import rng_for

PELVIS, L_HIP, R_HIP, SPINE2 = 0, 1, 2, 6
BASE_DISTANCE_M = (0.8, 1.6)
BEARING_MAX = math.radians(45.0)
A_BEHIND_BASE_M, A_HEIGHT_M = 1.0, 2.0
B_DISTANCE_M, B_HEIGHT_M = 2.0, 2.2
JITTER_M, JITTER_RAD = 0.2, math.radians(5.0)


@dataclass(frozen=True)
class RigDraw:
    """The per-sequence random part of the rig."""

    base_distance: float          # m, person to robot base
    bearing: float                # rad, base direction relative to the person's facing
    side: float                   # +1 or -1: camera B on the person's left or right
    position_jitter: np.ndarray   # (2, 3) m, cameras A and B
    angle_jitter: np.ndarray      # (2, 3) rad, cameras A and B


def rig_draw(seed: int, sequence_id: str) -> RigDraw:
    """The rig of one sequence (the same for all its frames and shape variants)."""
    rng = rng_for(seed, "rig", sequence_id)
    return RigDraw(base_distance=float(rng.uniform(*BASE_DISTANCE_M)), bearing=float(rng.uniform(-BEARING_MAX, BEARING_MAX)),
                   side=float(rng.choice([-1.0, 1.0])), position_jitter=rng.uniform(-JITTER_M, JITTER_M, (2, 3)),
                   angle_jitter=rng.uniform(-JITTER_RAD, JITTER_RAD, (2, 3)))


def facing(keypoints: np.ndarray) -> np.ndarray:
    """``(3,)`` unit horizontal direction the person faces, from the hips of ``keypoints (32, 3)``
    (left hip minus right hip, crossed with up)."""
    lateral = np.asarray(keypoints[L_HIP] - keypoints[R_HIP], np.float64)
    f = np.cross(lateral, [0.0, 0.0, 1.0])
    f[2] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _small_rotation(angles: np.ndarray) -> np.ndarray:
    """Rotation about the camera's x, y, z axes by ``angles`` (rad), in that order."""
    cx, cy, cz = np.cos(angles)
    sx, sy, sz = np.sin(angles)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(4, 4)`` world-from-camera pose of a camera at ``position`` aimed at ``target`` (no roll)."""
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = position
    return pose


def robot_base(keypoints: np.ndarray, draw: RigDraw) -> np.ndarray:
    """``(3,)`` robot base position (on the floor) for a frame with ``keypoints (32, 3)``."""
    pelvis = np.asarray(keypoints[PELVIS], np.float64)
    toward = _rot_z(draw.bearing) @ facing(keypoints)
    return np.array([pelvis[0], pelvis[1], 0.0]) + draw.base_distance * toward


def camera_poses(keypoints: np.ndarray, draw: RigDraw) -> dict[str, np.ndarray]:
    """World-from-camera poses ``{"A": (4, 4), "B": (4, 4)}`` for a frame with ``keypoints (32, 3)``."""
    pelvis = np.asarray(keypoints[PELVIS], np.float64)
    torso = np.asarray(keypoints[SPINE2], np.float64)
    base = robot_base(keypoints, draw)
    away = base - np.array([pelvis[0], pelvis[1], 0.0])
    away /= np.linalg.norm(away)
    side = _rot_z(draw.side * math.pi / 2) @ away
    positions = {"A": base + A_BEHIND_BASE_M * away + [0.0, 0.0, A_HEIGHT_M],
                 "B": np.array([pelvis[0], pelvis[1], B_HEIGHT_M]) + B_DISTANCE_M * side}
    poses = {}
    for k, role in enumerate(("A", "B")):
        position = positions[role] + draw.position_jitter[k]
        pose = look_at(position, torso)
        pose[:3, :3] = pose[:3, :3] @ _small_rotation(draw.angle_jitter[k])
        poses[role] = pose
    return poses
