"""Pinhole-camera arithmetic shared by the methods that read depth cameras (SkelShell's depth
maps, the TSDF fusion's projective update), as numba kernels in float32: a world point in a
camera's coordinates, its cell of a coarse depth map, and the map of a point cloud.

Compiled kernels are cached beside this file (``__pycache__``); the harness copies them into a
sandboxed worker that declares them (``SDFMethod.kernels``, :mod:`benchmark.harness.kernel_cache`).
"""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np

_F = np.float32


@nb.njit(inline="always")
def in_camera(x0, x1, x2, rotation, centre):
    """Camera coordinates of the world point ``(x0, x1, x2)`` (``rotation (3, 3)``, ``centre (3,)``:
    world from camera)."""
    d0, d1, d2 = x0 - centre[0], x1 - centre[1], x2 - centre[2]
    return (d0 * rotation[0, 0] + d1 * rotation[1, 0] + d2 * rotation[2, 0],
            d0 * rotation[0, 1] + d1 * rotation[1, 1] + d2 * rotation[2, 1],
            d0 * rotation[0, 2] + d1 * rotation[1, 2] + d2 * rotation[2, 2])


@nb.njit(inline="always")
def pixel_cell(l0, l1, z, intrinsics, rows, cols, cell):
    """The depth-map cell (row-major index) of a point at camera coordinates ``l0, l1, z``, or -1
    outside the view or the range (``intrinsics``: fx, fy, cx, cy, z_min, z_max; ``cell``: the
    cell's side in pixels, a float32 so that the arithmetic stays float32)."""
    if not (z > intrinsics[4] and z < intrinsics[5]):
        return -1
    col = np.floor((intrinsics[0] * l0 / z + intrinsics[2]) / cell)
    row = np.floor((intrinsics[1] * l1 / z + intrinsics[3]) / cell)
    if col >= 0 and col < cols and row >= 0 and row < rows:
        return int(row) * cols + int(col)
    return -1


@nb.njit(cache=True)
def depth_cells(points, rotation, centre, intrinsics, rows, cols, cell):
    """``(rows * cols,)`` the nearest depth (metres along the optical axis) of ``points (N, 3)``
    per ``cell`` x ``cell`` pixel cell of a camera at ``rotation (3, 3)``, ``centre (3,)`` (world
    from camera), ``inf`` where none falls; any point in front of the camera counts, whatever
    its range."""
    depth = np.full(rows * cols, np.inf, _F)
    wide = intrinsics.copy()
    wide[4], wide[5] = _F(1e-6), _F(np.inf)
    for i in range(points.shape[0]):
        l0, l1, z = in_camera(points[i, 0], points[i, 1], points[i, 2], rotation, centre)
        k = pixel_cell(l0, l1, z, wide, rows, cols, cell)
        if k >= 0 and z < depth[k]:
            depth[k] = z
    return depth


@lru_cache(maxsize=1)
def warm() -> None:
    """Compile the kernels (or load them from numba's cache beside this file) on a tiny cloud."""
    depth_cells(np.zeros((2, 3), _F), np.eye(3, dtype=_F), np.array([0.0, 0.0, -1.0], _F),
                np.array([500.0, 500.0, 1.0, 1.0, 0.1, 5.0], _F), 1, 1, _F(10.0))
