"""The SMPL-H kinematic tree (public: joint names and parents, no model data) and its FK.

Global rotations need no body model: G_0 = exp(r_0), G_j = G_parent(j) . exp(r_j).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_BODY = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
]
_FINGERS = ["index", "middle", "pinky", "ring", "thumb"]
SMPLH_JOINTS: list[str] = (
    _BODY
    + [f"left_{f}{k}" for f in _FINGERS for k in (1, 2, 3)]
    + [f"right_{f}{k}" for f in _FINGERS for k in (1, 2, 3)]
)
NUM_JOINTS = len(SMPLH_JOINTS)  # 52
JOINT_INDEX = {name: i for i, name in enumerate(SMPLH_JOINTS)}

_BODY_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]


def _hand_parents(wrist: int, first: int) -> list[int]:
    parents = []
    for finger in range(5):
        base = first + 3 * finger
        parents += [wrist, base, base + 1]
    return parents


SMPLH_PARENTS: list[int] = _BODY_PARENTS + _hand_parents(20, 22) + _hand_parents(21, 37)

# The paper's 32 keypoints: body joints 0-21, then per hand middle1, pinky1, ring1, thumb1, thumb3.
KEYPOINT_JOINTS: list[int] = list(range(22)) + [25, 28, 31, 34, 36] + [40, 43, 46, 49, 51]
NUM_KEYPOINTS = len(KEYPOINT_JOINTS)  # 32


def global_rotations(poses: np.ndarray) -> np.ndarray:
    """World rotation matrices of every joint.

    Args:
        poses: ``(T, 52, 3)`` axis-angle relative to the parent (radians).
    Returns:
        ``(T, 52, 3, 3)`` float64: G_j, mapping the canonical rest frame to the world.
    """
    frames = poses.shape[0]
    local = Rotation.from_rotvec(poses.reshape(-1, 3)).as_matrix().reshape(frames, NUM_JOINTS, 3, 3)
    out = np.empty_like(local)
    for j, parent in enumerate(SMPLH_PARENTS):
        out[:, j] = local[:, j] if parent < 0 else out[:, parent] @ local[:, j]
    return out


def align_directions(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(B, 3, 3)`` smallest rotations taking directions ``u`` ``(B, 3)`` onto ``v`` ``(B, 3)``
    (any length; not for opposite directions)."""
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    w = np.cross(u, v)
    c = np.einsum("bi,bi->b", u, v)
    k = np.zeros(u.shape[:1] + (3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k = k - k.transpose(0, 2, 1)
    return np.eye(3) + k + (k @ k) / (1.0 + c)[:, None, None]
