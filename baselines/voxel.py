"""Voxel-grid SDF (oracle track): the mesh voxelised on an N^3 grid, signed Euclidean distance
transforms, trilinear interpolation. Its preprocessing (voxelisation + EDT) is paid per frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from baselines.base import SDFMethod
from core.types import Observation
from generators.ground_truth import WindingNumber


@dataclass(frozen=True)
class Grid:
    """A signed grid: ``values (N, N, N)`` at cell centres ``origin + (i, j, k) * spacing``."""

    values: np.ndarray
    origin: np.ndarray    # (3,) centre of cell (0, 0, 0), metres
    spacing: np.ndarray   # (3,) cell size per axis, metres


def voxel_sdf(vertices: np.ndarray, faces: np.ndarray, resolution: int, margin: float) -> Grid:
    """Signed grid of a closed mesh on ``resolution`` cells per axis over its bounding box grown
    by ``margin`` m. A cell is inside when the winding number at its centre is > 0.5. Outside
    cells hold the distance to the nearest inside centre minus half a cell, inside cells minus
    the distance to the nearest outside centre plus half a cell (the surface lies between
    centres); distances are anisotropic-exact (``scipy.ndimage.distance_transform_edt``)."""
    lo = vertices.min(axis=0) - margin
    hi = vertices.max(axis=0) + margin
    spacing = (hi - lo) / resolution
    axes = [lo[i] + (np.arange(resolution) + 0.5) * spacing[i] for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = (WindingNumber(vertices, faces)(centres) > 0.5).reshape((resolution,) * 3)
    half = spacing.mean() / 2
    outside_d = ndimage.distance_transform_edt(~inside, sampling=spacing)
    inside_d = ndimage.distance_transform_edt(inside, sampling=spacing)
    values = np.where(inside, half - inside_d, outside_d - half)
    return Grid(values=values, origin=lo + spacing / 2, spacing=spacing)


def interpolate(grid: Grid, points: np.ndarray) -> np.ndarray:
    """``(N,)`` trilinear interpolation of the grid; outside the grid's box the value at the
    nearest point of the box plus the distance to it (an upper bound of the true distance)."""
    box_lo = grid.origin
    box_hi = grid.origin + (np.array(grid.values.shape) - 1) * grid.spacing
    clamped = np.clip(points, box_lo, box_hi)
    coords = ((clamped - grid.origin) / grid.spacing).T
    inner = ndimage.map_coordinates(grid.values, coords, order=1, mode="nearest")
    return inner + np.linalg.norm(points - clamped, axis=1)


class VoxelGrid(SDFMethod):
    """``voxel32`` / ``voxel64``: see :func:`voxel_sdf` and :func:`interpolate`."""

    name = "voxel"
    kernels = ("generators.mesh_bvh", "generators.winding")
    inputs = frozenset({"mesh"})

    def __init__(self, resolution: int = 32, margin: float = 0.1, device: str = "cpu") -> None:
        super().__init__(device)
        self.resolution = resolution
        self.margin = margin

    def prepare(self, obs: Observation) -> Grid:
        return voxel_sdf(np.asarray(obs.mesh.vertices, np.float64), obs.mesh.faces, self.resolution, self.margin)

    def query(self, state: Grid, points: np.ndarray) -> np.ndarray:
        return interpolate(state, np.asarray(points, np.float64)).astype(np.float32)
