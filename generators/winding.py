"""The generalised winding number of a closed triangle mesh over its BVH
(:class:`generators.mesh_bvh.TriangleBVH`), compiled with numba: an integer off the surface, the
signed count of the triangles a ray from the point to infinity crosses (+1 leaving through a
face's outer side, -1 entering). A ray that passes within :data:`generators.mesh_bvh.RAY_EPS`
(barycentric) of an edge or starts within it of a face is cast again in another direction; a
point no direction settles (it lies on the surface) gets the caller's ``fallback`` (libigl's
exact winding number, :mod:`generators.ground_truth`). And the winding number of the
sub-triangle centroids just off each face, counted along short segments from the face's
centroid. Metres, float64; queries in parallel over the points, each answer the point's alone.
"""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np

from generators.mesh_bvh import RAY_DIRECTIONS, STACK, SURFACE_M, TriangleBVH, crosses, crossings, tetrahedron


@nb.njit(parallel=True, cache=True)
def _winding(points, directions, tri, lo, hi, left, start, count):
    """Integer winding number of each point (as float) and whether any ray direction settled it:
    w(p) is the number of faces a ray to infinity leaves through less those it enters by."""
    n = len(points)
    w = np.zeros(n)
    settled = np.zeros(n, np.bool_)
    for i in nb.prange(n):
        stack = np.empty(STACK, np.int64)
        for k in range(len(directions)):
            total, unsure = crossings(points[i, 0], points[i, 1], points[i, 2], directions[k, 0], directions[k, 1],
                                       directions[k, 2], np.inf, SURFACE_M, tri, lo, hi, left, start, count, stack)
            if not unsure:
                w[i] = total
                settled[i] = True
                break
    return w, settled


@nb.njit(inline="always")
def _separated(p, q):
    """Whether triangles ``p`` and ``q`` (each ``(3, 3)``) are apart by more than 1e-12 m along
    one of the 11 axes that separate any two disjoint triangles (the two normals and the 9
    cross products of their edges): False where they may touch."""
    axes = np.empty((11, 3))
    for which, t in ((0, p), (1, q)):
        e1 = t[1] - t[0]
        e2 = t[2] - t[0]
        axes[which, 0] = e1[1] * e2[2] - e1[2] * e2[1]
        axes[which, 1] = e1[2] * e2[0] - e1[0] * e2[2]
        axes[which, 2] = e1[0] * e2[1] - e1[1] * e2[0]
    k = 2
    for i in range(3):
        ep = p[(i + 1) % 3] - p[i]
        for j in range(3):
            eq = q[(j + 1) % 3] - q[j]
            axes[k, 0] = ep[1] * eq[2] - ep[2] * eq[1]
            axes[k, 1] = ep[2] * eq[0] - ep[0] * eq[2]
            axes[k, 2] = ep[0] * eq[1] - ep[1] * eq[0]
            k += 1
    for k in range(11):
        length = np.sqrt(axes[k, 0] ** 2 + axes[k, 1] ** 2 + axes[k, 2] ** 2)
        if length < 1e-300:
            continue
        p_lo, p_hi, q_lo, q_hi = np.inf, -np.inf, np.inf, -np.inf
        for v in range(3):
            x = (p[v, 0] * axes[k, 0] + p[v, 1] * axes[k, 1] + p[v, 2] * axes[k, 2]) / length
            p_lo, p_hi = min(p_lo, x), max(p_hi, x)
            y = (q[v, 0] * axes[k, 0] + q[v, 1] * axes[k, 1] + q[v, 2] * axes[k, 2]) / length
            q_lo, q_hi = min(q_lo, y), max(q_hi, y)
        if p_hi < q_lo - 1e-12 or q_hi < p_lo - 1e-12:
            return True
    return False


@nb.njit(parallel=True, cache=True)
def _sub_winding(faces, anchor_w, weights, offset, tri, lo, hi, left, start, count):
    """Winding number ``(f, s)`` of the centroid of each of the ``s`` sub-triangles (barycentric
    corner ``weights (s, 3, 3)``) of each triangle ``faces (f, 3, 3)``, moved ``offset`` m off
    its outer side, from the triangle's own centroid so moved (``anchor_w (f,)``): less the signed
    count of faces each short segment between the two crosses. The faces that can cross one are
    gathered once per triangle (those whose box meets the triangle's). Every segment lies in the
    triangle shrunk about its centroid to hold just the sub-centroids and moved off like them;
    where no gathered face meets that (a separating axis), no segment is crossed and every
    sub-triangle has the centroid's winding number. ``settled (f, s)`` is False where a count
    cannot be trusted."""
    nf, ns = len(faces), len(weights)
    w = np.zeros((nf, ns))
    settled = np.zeros((nf, ns), np.bool_)
    smallest = 1.0                               # the least barycentric coordinate of a sub-centroid
    for s in range(ns):
        for k in range(3):
            smallest = min(smallest, (weights[s, 0, k] + weights[s, 1, k] + weights[s, 2, k]) / 3.0)
    shrink = 1.0 - 3.0 * smallest
    for f in nb.prange(nf):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        nx = (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1])
        ny = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2])
        nz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        norm = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-30)
        nx, ny, nz = nx / norm * offset, ny / norm * offset, nz / norm * offset
        ax, ay, az = (a[0] + b[0] + c[0]) / 3.0 + nx, (a[1] + b[1] + c[1]) / 3.0 + ny, (a[2] + b[2] + c[2]) / 3.0 + nz
        blo = np.empty(3)
        bhi = np.empty(3)
        for k in range(3):
            blo[k] = min(a[k], b[k], c[k]) - 2.0 * offset
            bhi[k] = max(a[k], b[k], c[k]) + 2.0 * offset
        near = []                                  # faces whose box meets this triangle's
        stack = np.empty(STACK, np.int64)
        stack[0] = 0
        top = 1
        while top:
            top -= 1
            node = stack[top]
            if (lo[node, 0] > bhi[0] or hi[node, 0] < blo[0] or lo[node, 1] > bhi[1] or hi[node, 1] < blo[1]
                    or lo[node, 2] > bhi[2] or hi[node, 2] < blo[2]):
                continue
            if left[node] >= 0:
                stack[top], stack[top + 1] = left[node], left[node] + 1
                top += 2
            else:
                for t in range(start[node], start[node] + count[node]):
                    near.append(t)
        hull = np.empty((3, 3))                  # the shrunk, moved-off triangle that holds every segment
        for v in range(3):
            for k in range(3):
                centre = (a[k] + b[k] + c[k]) / 3.0
                hull[v, k] = centre + shrink * (faces[f, v, k] - centre) + (nx, ny, nz)[k]
        clear = True
        for t in near:
            if not _separated(hull, tri[t]):
                clear = False
                break
        if clear:
            for s in range(ns):
                w[f, s], settled[f, s] = anchor_w[f], True
            continue
        for s in range(ns):
            px = py = pz = 0.0
            for k in range(3):
                cx = (weights[s, k, 0] * a[0] + weights[s, k, 1] * b[0] + weights[s, k, 2] * c[0]) / 3.0
                cy = (weights[s, k, 0] * a[1] + weights[s, k, 1] * b[1] + weights[s, k, 2] * c[1]) / 3.0
                cz = (weights[s, k, 0] * a[2] + weights[s, k, 1] * b[2] + weights[s, k, 2] * c[2]) / 3.0
                px, py, pz = px + cx, py + cy, pz + cz
            dx, dy, dz = px + nx - ax, py + ny - ay, pz + nz - az
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            if length == 0.0:
                w[f, s], settled[f, s] = anchor_w[f], True
                continue
            tol = SURFACE_M / length
            total = 0
            unsure = False
            for t in near:
                hit, sign = crosses(ax, ay, az, dx, dy, dz, 1.0, tol, tri[t, 0], tri[t, 1], tri[t, 2])
                if hit == 2:
                    unsure = True
                    break
                if hit == 1:
                    total += sign
            if not unsure:
                w[f, s] = anchor_w[f] - total
                settled[f, s] = True
    return w, settled


def winding_number(bvh: TriangleBVH, points: np.ndarray, fallback) -> np.ndarray:
    """``(N,)`` winding number of ``points (N, 3)`` (1 inside a closed outward mesh, 0
    outside, 2 inside two overlapping parts). ``fallback(points) -> (M,)`` gives it for the
    points on the surface, where no ray settles it."""
    p = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    w, settled = _winding(p, RAY_DIRECTIONS, bvh.tri, *bvh.nodes)
    if not settled.all():
        w[~settled] = fallback(np.ascontiguousarray(p[~settled]))
    return w

def subtriangle_winding(bvh: TriangleBVH, faces: np.ndarray, anchor_w: np.ndarray, weights: np.ndarray,
                    offset: float, fallback) -> np.ndarray:
    """``(f, s)`` winding number of the centroids of the sub-triangles (barycentric corner
    ``weights (s, 3, 3)``) of triangles ``faces (f, 3, 3)``, moved ``offset`` m off their outer
    side, from the winding number ``anchor_w (f,)`` of each triangle's centroid so moved (the
    faces a short segment between the two crosses); where that count cannot be trusted, along
    a ray (:func:`winding_number`)."""
    tri = np.ascontiguousarray(faces, np.float64).reshape(-1, 3, 3)
    w, settled = _sub_winding(tri, np.ascontiguousarray(anchor_w, np.float64), np.ascontiguousarray(weights, np.float64),
                              float(offset), bvh.tri, *bvh.nodes)
    if not settled.all():
        f, k = np.nonzero(~settled)
        corners = np.einsum("nck,nkd->ncd", weights[k], tri[f])
        normal = np.cross(tri[f, 1] - tri[f, 0], tri[f, 2] - tri[f, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        w[f, k] = winding_number(bvh, corners.mean(axis=1) + offset * normal, fallback)
    return w


@lru_cache(maxsize=1)
def warm() -> None:
    """Compile every kernel (or load it from numba's cache beside this file) with a tetrahedron."""
    tri = tetrahedron()
    bvh = TriangleBVH(tri)
    winding_number(bvh, np.array([[0.1, 0.1, 0.1], [2.0, 2.0, 2.0]]), lambda p: np.zeros(len(p)))
    subtriangle_winding(bvh, tri[:1], np.zeros(1), np.full((1, 3, 3), 1.0 / 3.0), 1e-5, lambda p: np.zeros(len(p)))
