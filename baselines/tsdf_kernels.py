"""The projective TSDF update of :mod:`baselines.tsdf` as numba kernels (float32 grids, seconds
in float64): what voxblox's and nvblox's projective integrators do, with a weight that decays
in time.

Compiled kernels are cached beside this file (``__pycache__``); the harness copies them into a
sandboxed worker that declares them (``SDFMethod.kernels``, :mod:`benchmark.harness.kernel_cache`).
"""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np

from baselines.camera_kernels import in_camera, pixel_cell

_F = np.float32


@nb.njit(inline="always")
def _decayed(weight, stamp, t, half_life):
    """A voxel's weight at ``t`` seconds: its stored ``weight`` halved every ``half_life`` s since ``stamp``."""
    return weight * 2.0 ** (-(t - stamp) / half_life)


@nb.njit(inline="always")
def _beside_a_hit(depths, start, rows, cols, k):
    """Whether some cell of the 3 x 3 block around cell ``k`` (row-major, from ``start``) holds a depth."""
    r, c = k // cols, k % cols
    for dr in range(-1, 2):
        for dc in range(-1, 2):
            rr, cc = r + dr, c + dc
            if 0 <= rr < rows and 0 <= cc < cols and np.isfinite(depths[start + rr * cols + cc]):
                return True
    return False


@nb.njit(cache=True)
def integrate(tsdf, weight, stamp, origin, voxel, lo, hi, rotations, centres, intrinsics, depths, starts, shapes,
              cell, truncation, max_weight, t, half_life):
    """Fuse one frame into the voxels ``lo <= (i, j, k) < hi`` of the grids ``tsdf``, ``weight``
    (float32) and ``stamp`` (float64, the time of each voxel's last update), in place.

    A voxel's centre is ``origin + (index + 0.5) * voxel`` (metres, world). Each camera ``c``
    (world-from-camera ``rotations[c]``, ``centres[c]``; ``intrinsics[c]`` fx, fy, cx, cy, z_min,
    z_max; its coarse depth map in ``depths`` from ``starts[c]``, ``shapes[c]`` cells of ``cell``
    pixels) that has the centre in view and range gives it one observation of weight 1: the
    cell's depth minus the centre's, clipped to ``+-truncation``; where the cell and its
    neighbours hold no point, the ray met no person (``+truncation``, free space); a centre more
    than ``truncation`` behind the measured surface, or in an empty cell beside a hit (a gap
    of the sampled points, not free space), is not observed. The stored weight first decays
    (:func:`_decayed`) and the sum is capped at ``max_weight``, so the map forgets what it no
    longer sees and clears within a few frames what it sees empty."""
    for i in range(lo[0], hi[0]):
        x0 = origin[0] + (i + _F(0.5)) * voxel
        for j in range(lo[1], hi[1]):
            x1 = origin[1] + (j + _F(0.5)) * voxel
            for k in range(lo[2], hi[2]):
                x2 = origin[2] + (k + _F(0.5)) * voxel
                w = _decayed(weight[i, j, k], stamp[i, j, k], t, half_life)
                value = tsdf[i, j, k]
                seen = False
                for c in range(rotations.shape[0]):
                    l0, l1, z = in_camera(x0, x1, x2, rotations[c], centres[c])
                    q = pixel_cell(l0, l1, z, intrinsics[c], shapes[c, 0], shapes[c, 1], cell)
                    if q < 0:
                        continue
                    d = depths[starts[c] + q]
                    if np.isfinite(d):
                        sdf = d - z
                        if sdf < -truncation:
                            continue
                        sdf = min(sdf, truncation)
                    elif _beside_a_hit(depths, starts[c], shapes[c, 0], shapes[c, 1], q):
                        continue
                    else:
                        sdf = truncation
                    value = (value * w + sdf) / (w + 1.0)
                    w = min(w + 1.0, max_weight)
                    seen = True
                if seen:
                    tsdf[i, j, k] = value
                    weight[i, j, k] = w
                    stamp[i, j, k] = t


@nb.njit(cache=True)
def occupied(tsdf, weight, stamp, lo, hi, t, half_life, min_weight):
    """``(mask, first, last)``: within ``lo <= index < hi``, the voxels inside the body (negative
    TSDF, decayed weight at least ``min_weight``) as a bool grid of the whole shape, and the
    index box ``first <= index <= last`` that holds them (``first > last`` when none is)."""
    mask = np.zeros(tsdf.shape, np.bool_)
    first = np.array([tsdf.shape[0], tsdf.shape[1], tsdf.shape[2]], np.int64)
    last = np.array([-1, -1, -1], np.int64)
    for i in range(lo[0], hi[0]):
        for j in range(lo[1], hi[1]):
            for k in range(lo[2], hi[2]):
                if tsdf[i, j, k] < 0 and _decayed(weight[i, j, k], stamp[i, j, k], t, half_life) >= min_weight:
                    mask[i, j, k] = True
                    first[0], first[1], first[2] = min(first[0], i), min(first[1], j), min(first[2], k)
                    last[0], last[1], last[2] = max(last[0], i), max(last[1], j), max(last[2], k)
    return mask, first, last


@nb.njit(inline="always")
def _lower_envelope(f, n, d, v, z):
    """``d[:n]``: min over q of (p - q)^2 + f[q], the 1-D squared distance transform of the
    sampled function ``f[:n]`` (Felzenszwalb and Huttenlocher 2012), with the work arrays
    ``v`` (int) and ``z`` (float) of length n + 1."""
    k = 0
    v[0] = 0
    z[0] = -np.inf
    z[1] = np.inf
    for q in range(1, n):
        if not np.isfinite(f[q]):
            continue
        if not np.isfinite(f[v[0]]):                     # the envelope so far is empty: start it here
            v[0] = q
            continue
        s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        while s <= z[k]:
            k -= 1
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if not np.isfinite(f[v[0]]):
        for p in range(n):
            d[p] = np.inf
        return
    k = 0
    for p in range(n):
        while z[k + 1] < p:
            k += 1
        d[p] = (p - v[k]) * (p - v[k]) + f[v[k]]


@nb.njit(cache=True)
def squared_distances(sites):
    """``(X, Y, Z)`` float64: the squared Euclidean distance, in voxels, from each voxel centre to
    the nearest centre where ``sites`` (bool, same shape) is true (``inf`` where none is): the
    exact transform as three 1-D passes. Each pass is written out along its axis: one function
    over transposed views was 12 % slower (measured on a 90 x 106 x 96 grid), and this
    transform is most of the fusion's update."""
    nx, ny, nz = sites.shape
    out = np.empty(sites.shape)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                out[i, j, k] = 0.0 if sites[i, j, k] else np.inf
    longest = max(nx, ny, nz)
    f, d = np.empty(longest), np.empty(longest)
    v, z = np.empty(longest + 1, np.int64), np.empty(longest + 1)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                f[k] = out[i, j, k]
            _lower_envelope(f, nz, d, v, z)
            for k in range(nz):
                out[i, j, k] = d[k]
    for i in range(nx):
        for k in range(nz):
            for j in range(ny):
                f[j] = out[i, j, k]
            _lower_envelope(f, ny, d, v, z)
            for j in range(ny):
                out[i, j, k] = d[j]
    for j in range(ny):
        for k in range(nz):
            for i in range(nx):
                f[i] = out[i, j, k]
            _lower_envelope(f, nx, d, v, z)
            for i in range(nx):
                out[i, j, k] = d[i]
    return out


@lru_cache(maxsize=1)
def warm() -> None:
    """Compile the kernels (or load them from numba's cache beside this file) on a tiny grid."""
    grid, weights, stamps = np.zeros((2, 2, 2), _F), np.zeros((2, 2, 2), _F), np.zeros((2, 2, 2))
    lo, hi = np.zeros(3, np.int64), np.full(3, 2, np.int64)
    integrate(grid, weights, stamps, np.zeros(3, _F), _F(0.02), lo, hi, np.eye(3, dtype=_F)[None],
              np.array([[0.0, 0.0, -1.0]], _F), np.array([[500.0, 500.0, 1.0, 1.0, 0.1, 5.0]], _F),
              np.full(1, np.inf, _F), np.zeros(1, np.int64), np.ones((1, 2), np.int64), _F(10.0), _F(0.08),
              _F(4.0), 0.0, 0.25)
    occupied(grid, weights, stamps, lo, hi, 0.0, 0.25, 0.5)
    squared_distances(np.ones((2, 2, 2), np.bool_))
