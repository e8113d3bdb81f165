"""A z-buffer rasteriser for the rays of a depth camera's pixels, compiled with numba: per
pixel, the face of a mesh whose projection covers the pixel's centre nearest along its ray
(:mod:`generators.sensors.depth`). Metres, float64."""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np


@nb.njit(cache=True)
def rasterize(u, v, faces, in_front, r0, r1, c0, c1, origin, directions, v0, normals):
    """Per pixel of the window ``[r0, r1) x [c0, c1)`` (row-major): the face whose projection
    (vertex pixel coordinates ``u, v``) covers the pixel's centre nearest along its ray
    (``directions``, one per window pixel, from ``origin``), and that distance t, from the face's
    plane (``v0``: a vertex, ``normals``: unit). -1 and inf where no face does."""
    width = c1 - c0
    face = np.full((r1 - r0) * width, -1, np.int64)
    dist = np.full((r1 - r0) * width, np.inf)
    for f in range(len(faces)):
        if not in_front[f]:
            continue
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        ua, va, ub, vb, uc, vc = u[i], v[i], u[j], v[j], u[k], v[k]
        area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
        if area == 0.0:
            continue
        col0 = max(int(np.ceil(min(ua, ub, uc) - 0.5)), c0)
        col1 = min(int(np.floor(max(ua, ub, uc) - 0.5)), c1 - 1)
        row0 = max(int(np.ceil(min(va, vb, vc) - 0.5)), r0)
        row1 = min(int(np.floor(max(va, vb, vc) - 0.5)), r1 - 1)
        nx, ny, nz = normals[f, 0], normals[f, 1], normals[f, 2]
        plane = nx * (v0[f, 0] - origin[0]) + ny * (v0[f, 1] - origin[1]) + nz * (v0[f, 2] - origin[2])
        for row in range(row0, row1 + 1):
            y = row + 0.5
            for col in range(col0, col1 + 1):
                x = col + 0.5
                w0 = (ub - x) * (vc - y) - (vb - y) * (uc - x)
                w1 = (uc - x) * (va - y) - (vc - y) * (ua - x)
                w2 = (ua - x) * (vb - y) - (va - y) * (ub - x)
                if area > 0.0:
                    if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                        continue
                elif w0 > 0.0 or w1 > 0.0 or w2 > 0.0:
                    continue
                pix = (row - r0) * width + (col - c0)
                d = directions[pix]
                along = nx * d[0] + ny * d[1] + nz * d[2]
                if along == 0.0:
                    continue
                t = plane / along
                if 0.0 < t < dist[pix]:
                    dist[pix], face[pix] = t, f
    return face, dist


@lru_cache(maxsize=1)
def warm() -> None:
    """Compile the kernel (or load it from numba's cache beside this file) on one triangle."""
    rasterize(np.array([0.0, 4.0, 0.0]), np.array([0.0, 0.0, 4.0]), np.array([[0, 1, 2]]), np.ones(1, np.bool_),
              0, 2, 0, 2, np.zeros(3), np.tile([0.0, 0.0, 1.0], (4, 1)), np.ones((1, 3)), np.array([[0.0, 0.0, -1.0]]))
