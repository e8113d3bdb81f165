"""SkelShell's per-point arithmetic as numba kernels, float32 throughout: the coarse depth maps
and the per-query feature rows (the layout :mod:`baselines.skelshell.features` documents). One
pass over each point, no ``(N, k, 3)`` temporaries: the numpy expressions they replace spent
most of their time making those (``python cli.py bench skelshell`` times the stages).

Compiled kernels are cached beside this file (``__pycache__``); the harness copies them into a
sandboxed worker that declares them (``SDFMethod.kernels``, :mod:`benchmark.harness.kernel_cache`).
"""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np

from baselines.camera_kernels import depth_cells, in_camera, pixel_cell

_F = np.float32


@nb.njit(cache=True)
def query_rows(x, j, s1, s2, t, u, frame, points, idx, dist, rotations, centres, intrinsics, depths, starts, shapes,
               cell, free_clip, scale):
    """The per-query feature rows of ``x (N, 3)`` (float32 metres, world frame), given each
    query's nearest capsule ``j (N,)``, its SDF ``s1``, the second-nearest SDF ``s2``, the axial
    position ``t`` and the unit direction from the axis ``u (N, 3)``
    (:func:`baselines.skelshell.features.capsule_distances`), the body ``frame (3, 3)``, the
    observed ``points (S, 3)``, each query's ``k`` nearest of them ``idx, dist (N, k)``, and per
    camera its ``rotations (C, 3, 3)``, ``centres (C, 3)``, ``intrinsics (C, 6)`` and depth map
    (``depths`` flat, camera ``c``'s from ``starts[c]``, ``shapes (C, 2)`` rows and columns).

    Returns ``values (N, 2 + 1 + 3 + 5k + 2 + 2)``; lengths are x ``scale``."""
    n, k = idx.shape
    cams = rotations.shape[0]
    values = np.empty((n, 2 + 1 + 3 + 5 * k + 2 + 2), _F)
    off = np.empty((k, 3), _F)
    for i in range(n):
        x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
        u0, u1, u2 = u[i, 0], u[i, 1], u[i, 2]
        row = values[i]
        row[0], row[1], row[2] = scale * s1[i], scale * s2[i], t[i]
        for r in range(3):
            row[3 + r] = u0 * frame[r, 0] + u1 * frame[r, 1] + u2 * frame[r, 2]
        for m in range(k):
            p = idx[i, m]
            off[m, 0], off[m, 1], off[m, 2] = x0 - points[p, 0], x1 - points[p, 1], x2 - points[p, 2]
            row[6 + m] = scale * dist[i, m]
            for r in range(3):
                row[6 + k + 3 * m + r] = scale * (off[m, 0] * frame[r, 0] + off[m, 1] * frame[r, 1]
                                                  + off[m, 2] * frame[r, 2])
            row[6 + 4 * k + m] = scale * (off[m, 0] * u0 + off[m, 1] * u1 + off[m, 2] * u2)
        if k >= 3:
            p0, p1, p2 = idx[i, 0], idx[i, 1], idx[i, 2]
            a0, a1, a2 = points[p1, 0] - points[p0, 0], points[p1, 1] - points[p0, 1], points[p1, 2] - points[p0, 2]
            b0, b1, b2 = points[p2, 0] - points[p0, 0], points[p2, 1] - points[p0, 1], points[p2, 2] - points[p0, 2]
            n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
            norm = max(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), _F(1e-9))
            n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
            facing = n0 * u0 + n1 * u1 + n2 * u2
            plane = off[0, 0] * n0 + off[0, 1] * n1 + off[0, 2] * n2
            row[6 + 5 * k] = scale * (-plane if facing < 0 else plane)
            row[7 + 5 * k] = abs(facing)
        else:
            row[6 + 5 * k] = row[6 + 4 * k]
            row[7 + 5 * k] = 0.0
        free, empty = _F(np.inf), _F(0.0)
        for c in range(cams):
            l0, l1, z = in_camera(x0, x1, x2, rotations[c], centres[c])
            q = pixel_cell(l0, l1, z, intrinsics[c], shapes[c, 0], shapes[c, 1], cell)
            if q >= 0:
                observed = depths[starts[c] + q]
                free = min(free, z - observed)
                if not np.isfinite(observed):
                    empty = _F(1.0)
        if cams == 0:
            free = _F(0.0)
        row[8 + 5 * k] = scale * min(max(free, -free_clip), free_clip)
        row[9 + 5 * k] = empty
    return values


@lru_cache(maxsize=1)
def warm() -> None:
    """Compile every kernel (or load it from numba's cache beside this file) on a tiny frame."""
    x = np.zeros((2, 3), _F)
    intr = np.array([[500.0, 500.0, 1.0, 1.0, 0.1, 5.0]], _F)
    rot, centre = np.eye(3, dtype=_F)[None], np.array([[0.0, 0.0, -1.0]], _F)
    depth = depth_cells(x, rot[0], centre[0], intr[0], 1, 1, _F(10.0))
    one = np.zeros(2, _F)
    query_rows(x, np.zeros(2, np.int64), one, one, one, x, np.eye(3, dtype=_F), x, np.zeros((2, 3), np.int64),
               np.zeros((2, 3), _F), rot, centre, intr, depth, np.zeros(1, np.int64), np.ones((1, 2), np.int64),
               _F(10.0), _F(0.5), _F(10.0))
