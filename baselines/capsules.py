"""The paper's multi-capsule baseline: 19 capsules on keypoint pairs (sensor track).

``fit=False`` (``capsules19``): radii are fixed fractions of the body height estimated from the
keypoints, as in the paper, which does not list its fractions; ours come from adult
anthropometry (``RADIUS_FRACTIONS``, for a 1.75 m adult: torso 13-14 cm, thigh 7.9 cm, upper
arm 4.7 cm, ...). ``fit=True`` (``capsules19-fit``): the radii are fitted to the frame's 2,048
surface points instead, showing what fixed radii leave on the table.
"""

from __future__ import annotations

import numpy as np

from baselines.base import SDFMethod
from baselines.geometry import (capsule_gradient, capsule_sdf, fill_missing_keypoints, segment_distances, skeleton,
                                stature)
from core.types import Observation

# Radius / stature for each of BODY_SEGMENTS, in order.
RADIUS_FRACTIONS = np.array([
    0.075, 0.078, 0.078, 0.060, 0.055,       # pelvis-spine1 ... spine3-neck, neck-head
    0.045, 0.030, 0.022,                     # left thigh, shank, foot
    0.045, 0.030, 0.022,                     # right
    0.030, 0.027, 0.022, 0.025,              # left collar, upper arm, forearm, hand
    0.030, 0.027, 0.022, 0.025,              # right
])


def fit_radii(points: np.ndarray, a: np.ndarray, b: np.ndarray, rounds: int = 3) -> np.ndarray:
    """Radii that put the union's surface through ``points`` (N, 3). Each point is first assigned
    to the nearest axis, later to the capsule whose surface is nearest; each radius becomes the
    median distance of its points to the axis (the L1-optimal radius for that assignment).
    A capsule that gets no point has radius 0."""
    d, _ = segment_distances(points, a, b)
    radii = np.zeros(len(a))
    owner = d.argmin(axis=1)
    for _ in range(rounds):
        for k in range(len(radii)):
            mine = d[owner == k, k]
            radii[k] = np.median(mine) if len(mine) else 0.0
        owner = np.abs(d - radii).argmin(axis=1)
    return radii


class Capsules(SDFMethod):
    """Union of the 19 capsules of ``BODY_SEGMENTS``; ``fit`` fits radii to the surface points."""

    name = "capsules19"
    inputs = frozenset({"keypoints"})

    def __init__(self, fit: bool = False, device: str = "cpu") -> None:
        super().__init__(device)
        self.fit = fit
        if fit:
            self.inputs = frozenset({"keypoints", "surface_points"})

    def prepare(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        keypoints = fill_missing_keypoints(obs.keypoints)
        a, b = skeleton(keypoints)
        radii = RADIUS_FRACTIONS * stature(keypoints)
        if self.fit:
            return a, b, fit_radii(np.asarray(obs.surface_points, np.float64), a, b)
        return a, b, radii

    def query(self, state, points: np.ndarray) -> np.ndarray:
        return capsule_sdf(np.asarray(points, np.float64), *state).astype(np.float32)

    def gradient(self, state, points: np.ndarray) -> np.ndarray:
        """Analytic: the nearest capsule's outward axis direction (:func:`capsule_gradient`)."""
        return capsule_gradient(np.asarray(points, np.float64), *state).astype(np.float32)
