"""Surface and query-point samplers (metres, world frame). Pure functions of (mesh, rng)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.types import MID, NEAR, UNIFORM

NEAR_OFFSET_M = 0.03      # near: surface points moved along the face normal by U(-0.03, 0.03)
MID_OFFSET_M = 0.25       # mid: surface points moved by U(-0.25, 0.25) on each axis
BOX_MARGIN_M = 0.5        # uniform: in the mesh's bounding box grown by 0.5 on every side
STRATUM_FRACTIONS = (0.5, 0.2, 0.3)


@dataclass(frozen=True)
class SurfaceSample:
    """Points on a mesh: ``points`` (N, 3), unit outward ``normals`` (N, 3), ``faces`` (N,) the face of each."""

    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray


def face_areas_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-face area (F,) in m^2 and unit normal (F, 3) (right-hand rule on the face order)."""
    tri = vertices[faces].astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    return 0.5 * norm, cross / np.maximum(norm, 1e-20)[:, None]


class SurfaceSampler:
    """Area-weighted sampling on one mesh (face areas and normals computed once)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.triangles = vertices[faces].astype(np.float64)
        area, self.normals = face_areas_normals(vertices, faces)
        self.cdf = np.cumsum(area)

    def sample(self, count: int, rng: np.random.Generator) -> SurfaceSample:
        """``count`` points uniformly distributed by area (faces drawn with probability
        proportional to their area, uniform barycentric coordinates inside)."""
        chosen = np.minimum(np.searchsorted(self.cdf, rng.random(count) * self.cdf[-1], side="right"),
                            len(self.cdf) - 1)
        r1, r2 = rng.random(count), rng.random(count)
        s = np.sqrt(r1)
        w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
        points = np.einsum("nk,nkd->nd", w, self.triangles[chosen])
        return SurfaceSample(points=points, normals=self.normals[chosen], faces=chosen)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator) -> SurfaceSample:
    """``count`` area-weighted points on the mesh (see :class:`SurfaceSampler`)."""
    return SurfaceSampler(vertices, faces).sample(count, rng)


def stratum_counts(total: int, fractions: tuple[float, float, float] = STRATUM_FRACTIONS) -> tuple[int, int, int]:
    """Split ``total`` queries into (near, mid, uniform) counts that add up exactly."""
    near = int(round(total * fractions[0]))
    mid = int(round(total * fractions[1]))
    return near, mid, total - near - mid


def sample_queries(sampler: SurfaceSampler, count: int, rng: np.random.Generator,
                   fractions: tuple[float, float, float] = STRATUM_FRACTIONS) -> tuple[np.ndarray, np.ndarray]:
    """The paper's stratified query points.

    Returns:
        points ``(count, 3)`` float64 and stratum ``(count,)`` uint8 (0 near, 1 mid, 2 uniform),
        in that order of strata.
    """
    n_near, n_mid, n_uniform = stratum_counts(count, fractions)
    near = sampler.sample(n_near, rng)
    near_pts = near.points + near.normals * rng.uniform(-NEAR_OFFSET_M, NEAR_OFFSET_M, (n_near, 1))
    mid = sampler.sample(n_mid, rng)
    mid_pts = mid.points + rng.uniform(-MID_OFFSET_M, MID_OFFSET_M, (n_mid, 3))
    lo = sampler.triangles.min(axis=(0, 1)) - BOX_MARGIN_M
    hi = sampler.triangles.max(axis=(0, 1)) + BOX_MARGIN_M
    uniform = rng.uniform(lo, hi, (n_uniform, 3))
    points = np.concatenate([near_pts, mid_pts, uniform])
    stratum = np.repeat(np.array([NEAR, MID, UNIFORM], dtype=np.uint8), [n_near, n_mid, n_uniform])
    return points, stratum
