"""The coarsest sensor-track bound: one axis-aligned box around the surface points."""

from __future__ import annotations

import numpy as np

from baselines.base import SDFMethod
from baselines.geometry import box_sdf
from core.types import Observation


class AxisAlignedBox(SDFMethod):
    """Exact SDF of the axis-aligned bounding box of the surface points grown by ``margin`` m."""

    name = "aabb"
    inputs = frozenset({"surface_points"})

    def __init__(self, margin: float = 0.05, device: str = "cpu") -> None:
        super().__init__(device)
        self.margin = margin

    def prepare(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(obs.surface_points, np.float64)
        return p.min(axis=0) - self.margin, p.max(axis=0) + self.margin

    def query(self, state, points: np.ndarray) -> np.ndarray:
        lo, hi = state
        return box_sdf(np.asarray(points, np.float64), lo, hi).astype(np.float32)
