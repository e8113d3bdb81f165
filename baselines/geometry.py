"""Pure geometry shared by the baselines: segments, capsules, boxes, the keypoint skeleton.

All arrays are metres in the world frame; SDFs are positive outside.
"""

from __future__ import annotations

import numpy as np

from generators.motion.skeleton import KEYPOINT_JOINTS, SMPLH_PARENTS

# Keypoint indices (positions in the 32-keypoint array, docs/ARCHITECTURE.md, protocol): 0-21 are SMPL-H joints
# 0-21; 22 is the left middle1 (SMPL-H 25), 27 the right middle1 (SMPL-H 40).
PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
L_FOOT, R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER = range(10, 18)
L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = range(18, 22)
L_MIDDLE1, R_MIDDLE1 = 22, 27

# The 19 body segments of the capsule model: torso and head 5, legs 6, arms 8.
BODY_SEGMENTS = (
    (PELVIS, SPINE1), (SPINE1, SPINE2), (SPINE2, SPINE3), (SPINE3, NECK), (NECK, HEAD),
    (L_HIP, L_KNEE), (L_KNEE, L_ANKLE), (L_ANKLE, L_FOOT),
    (R_HIP, R_KNEE), (R_KNEE, R_ANKLE), (R_ANKLE, R_FOOT),
    (L_COLLAR, L_SHOULDER), (L_SHOULDER, L_ELBOW), (L_ELBOW, L_WRIST), (L_WRIST, L_MIDDLE1),
    (R_COLLAR, R_SHOULDER), (R_SHOULDER, R_ELBOW), (R_ELBOW, R_WRIST), (R_WRIST, R_MIDDLE1),
)
# The bones that join the limbs to the torso, for a skeleton without gaps.
LINK_SEGMENTS = ((PELVIS, L_HIP), (PELVIS, R_HIP), (SPINE3, L_COLLAR), (SPINE3, R_COLLAR))


def _keypoint_parents() -> list[int]:
    """The parent of each of the 32 keypoints among the keypoints (-1 for the pelvis): the
    nearest SMPL-H ancestor that is a keypoint."""
    index = {j: i for i, j in enumerate(KEYPOINT_JOINTS)}
    parents = []
    for joint in KEYPOINT_JOINTS:
        parent = SMPLH_PARENTS[joint]
        while parent >= 0 and parent not in index:
            parent = SMPLH_PARENTS[parent]
        parents.append(index.get(parent, -1))
    return parents


KEYPOINT_PARENTS = tuple(_keypoint_parents())


def fill_missing_keypoints(keypoints: np.ndarray) -> np.ndarray:
    """``(32, 3)`` float64 keypoints with every missing (NaN) joint put at its nearest present
    ancestor (a missing pelvis at the mean of the present joints): what a keypoint-based model
    can do with an estimator that dropped occluded joints. Raises ``ValueError`` when none is
    present."""
    out = np.array(keypoints, np.float64)
    present = np.isfinite(out).all(axis=1)
    if present.all():
        return out
    if not present.any():
        raise ValueError("every keypoint is missing")
    if not present[PELVIS]:
        out[PELVIS] = out[present].mean(axis=0)
    for i, parent in enumerate(KEYPOINT_PARENTS):       # parents come before their children
        if not present[i] and i != PELVIS:
            out[i] = out[parent]
    return out


def segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point to each segment ``a[k] b[k]``.

    Args:
        points: ``(N, 3)``; a, b: ``(K, 3)`` segment ends.
    Returns:
        ``(N, K)`` distances and ``(N, K, 3)`` closest points.
    """
    ab = b - a
    length2 = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip(np.einsum("nkd,kd->nk", points[:, None, :] - a, ab) / length2, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None, :] - closest, axis=-1), closest


def capsule_sdf(points: np.ndarray, a: np.ndarray, b: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """``(N,)`` SDF of the union of capsules (segment ``a[k] b[k]`` swept by a ball of ``radii[k]``):
    exact outside and on the surface, a lower bound of the depth inside overlaps."""
    d, _ = segment_distances(points, a, b)
    return (d - radii).min(axis=1)


def capsule_gradient(points: np.ndarray, a: np.ndarray, b: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """``(N, 3)`` gradient of :func:`capsule_sdf`: the unit vector from the nearest capsule's axis
    point to the point (zero on an axis)."""
    d, closest = segment_distances(points, a, b)
    k = (d - radii).argmin(axis=1)
    rows = np.arange(len(points))
    offset = points - closest[rows, k]
    norm = d[rows, k][:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 0, offset / norm, 0.0)


def box_sdf(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(N,)`` exact SDF of the axis-aligned box ``[lo, hi]``."""
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(points - centre) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    return outside + np.minimum(q.max(axis=1), 0.0)


def skeleton(keypoints: np.ndarray, segments=BODY_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """Segment ends ``(K, 3), (K, 3)`` of ``segments`` on ``keypoints (32, 3)``."""
    idx = np.asarray(segments)
    return keypoints[idx[:, 0]], keypoints[idx[:, 1]]


def stature(keypoints: np.ndarray) -> float:
    """Body height (m) estimated from keypoints: 1.07 x the ankle-knee-hip-pelvis-spine-neck-head
    chain, averaged over both legs. The factor is Anny's (heel below the ankle, skull above the
    head joint; 1.068-1.073 over five adult shapes in T-pose), independent of the pose."""
    def chain(*idx):
        return sum(np.linalg.norm(keypoints[i] - keypoints[j]) for i, j in zip(idx, idx[1:]))

    legs = (chain(L_ANKLE, L_KNEE, L_HIP, PELVIS) + chain(R_ANKLE, R_KNEE, R_HIP, PELVIS)) / 2
    return 1.07 * float(legs + chain(PELVIS, SPINE1, SPINE2, SPINE3, NECK, HEAD))
