"""Estimated keypoints: the true 32 keypoints degraded as a 3-D pose estimator degrades them.

Per joint j an error with per-axis sigma ``k * JOINT_SIGMA_MULTIPLIER[j]`` metres (doubled for
an occluded joint), plus, for monocular estimators, one offset of the whole skeleton per frame;
both follow an AR(1) process in time (rho = 0.9 per 1/30 s) along the sequence, so that a
sequence's frames are estimated with correlated errors as a tracker's are. 2 % of joints are
outliers (an error of uniform length up to 0.3 m, uniform direction; Wang et al. 2015 fit joint
errors as a Gaussian plus uniform outliers). A joint whose nearest visible surface is more than 5 cm farther than its nearest
surface is occluded: confidence LOW, and missing (NaN, confidence 0) 30 % of the time.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from generators.sensors.profiles import (HIGH_CONFIDENCE, JOINT_SIGMA_MULTIPLIER, LOW_CONFIDENCE, MISSING_CONFIDENCE,
                                         KeypointModel)

REFERENCE_HZ = 30.0


def ar1_state(rng: np.random.Generator, frame: int, fps: float, rho: float, shape: tuple[int, ...]) -> np.ndarray:
    """The value at ``frame`` of a stationary AR(1) process with unit variance, correlation
    ``rho`` per 1/30 s, sampled at ``fps``, started at frame 0 (``shape`` per frame). The same
    ``rng`` state gives the same path, so frames of one sequence share it."""
    step = rho ** (REFERENCE_HZ / fps)
    innovations = rng.standard_normal((frame + 1,) + shape)
    state = innovations[0]
    scale = np.sqrt(1.0 - step * step)
    for e in innovations[1:]:
        state = step * state + scale * e
    return state


def occluded_joints(depth_under_skin: np.ndarray, seen_distance: np.ndarray, radius: float) -> np.ndarray:
    """``(32,)`` bool: joints whose surroundings no camera sees: the nearest surface point some
    camera has in view lies ``seen_distance (32,)`` m away (``inf``: none in view), more than
    ``radius`` m farther than the joint's ``depth_under_skin (32,)`` (its distance to the nearest
    point of the whole surface: a joint lies inside the body, and that depth does not count as
    occlusion)."""
    return seen_distance > depth_under_skin + radius


def nearest_distance(queries: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """``(Q,)`` distance (m) from each of ``queries (Q, 3)`` to the nearest point of ``cloud (H, 3)``,
    in float64 (a brute-force pass: for the 32 keypoints it is 9x faster than building a k-d tree
    over a body's 12K vertices, and gives the same bits)."""
    return _nearest_distance(np.ascontiguousarray(queries, np.float64), np.ascontiguousarray(cloud, np.float64))


@nb.njit(cache=True)
def _nearest_distance(queries, cloud):
    """``(Q,)`` distance (m) from each of ``queries (Q, 3)`` to the nearest point of ``cloud (H, 3)``
    (the cloud in the outer loop and the queries' coordinates in rows of their own, so that the
    inner loop over the queries vectorises)."""
    qx, qy, qz = queries[:, 0].copy(), queries[:, 1].copy(), queries[:, 2].copy()
    best = np.full(len(queries), np.inf)
    for i in range(len(cloud)):
        x, y, z = cloud[i, 0], cloud[i, 1], cloud[i, 2]
        for q in range(len(queries)):
            d = (x - qx[q]) ** 2 + (y - qy[q]) ** 2 + (z - qz[q]) ** 2
            best[q] = d if d < best[q] else best[q]
    return np.sqrt(best)


def estimate_keypoints(keypoints: np.ndarray, model: KeypointModel, temporal: np.ndarray, occluded: np.ndarray,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Estimated ``(32, 3)`` keypoints (NaN where missing) and ``(32,)`` confidence.

    Args:
        keypoints: true ``(32, 3)`` metres.
        model: the estimator.
        temporal: ``(33, 3)`` unit-variance AR(1) state of this frame (32 joints, then the
            skeleton offset), from :func:`ar1_state`.
        occluded: ``(32,)`` bool, from :func:`occluded_joints`.
        rng: this frame's draws (outliers, missing joints).
    """
    true = np.asarray(keypoints, np.float64)
    confidence = np.full(len(true), HIGH_CONFIDENCE)
    if model.k == 0.0 and model.offset_sigma == 0.0:
        return true.copy(), confidence
    sigma = model.k * JOINT_SIGMA_MULTIPLIER * np.where(occluded, model.occluded_sigma_scale, 1.0)
    estimate = true + sigma[:, None] * temporal[:-1] + model.offset_sigma * temporal[-1]
    outlier = rng.random(len(true)) < model.outlier_rate
    direction = rng.standard_normal((len(true), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = rng.uniform(0.0, model.outlier_max, len(true))
    estimate = np.where(outlier[:, None], true + length[:, None] * direction, estimate)
    missing = occluded & (rng.random(len(true)) < model.occluded_missing)
    confidence[occluded] = LOW_CONFIDENCE
    confidence[missing] = MISSING_CONFIDENCE
    estimate[missing] = np.nan
    return estimate, confidence
