"""A bounding-volume hierarchy over one triangle mesh, with the queries exact ground truth and
the depth cameras need, compiled with numba: nearest triangle, triangles within a radius, first
hit of a ray, lines of sight; and the ray-triangle crossings the winding number counts
(:mod:`generators.winding`). The z-buffer rasteriser for a camera's pixels is
:mod:`generators.raster`.

* Build: each node's triangles are split at the middle of the longest axis of their centroids'
  box, down to leaves of :data:`LEAF` triangles, the nodes of one level in parallel; boxes are
  the exact float64 bounds.
* :meth:`TriangleBVH.nearest`: exact point-triangle distance (Ericson, *Real-Time Collision
  Detection*, 5.1.5) to the nearest triangle, its index and the nearest point.
* :func:`crossings`: the signed count of the triangles a ray crosses (+1 leaving through a
  face's outer side, -1 entering), unsure where it passes within :data:`RAY_EPS`
  (barycentric) of an edge or starts within it of a face: what :mod:`generators.winding` counts.
* :meth:`TriangleBVH.within`: every triangle nearer than a radius to each point;
  :func:`pairs_nearest` the distance of given (point, triangle) pairs.

All coordinates are metres, float64; points ``(N, 3)``. Queries run in parallel over the
points (numba threads) and each point's answer depends on that point alone, so results are
the same bytes whatever the thread count.
"""

from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np

LEAF = 4
STACK = 128
RAY_EPS = 1e-9
SURFACE_M = 1e-12   # a path that meets a face within this of its ends: the end is on the surface
# Ray directions for the winding number, tried in turn (unit, not along any axis or diagonal).
RAY_DIRECTIONS = np.array([[0.8123456, 0.5676543, 0.1337711], [-0.3141593, 0.2718282, 0.9096334],
                           [0.1414214, -0.9732051, 0.1812345]])
RAY_DIRECTIONS /= np.linalg.norm(RAY_DIRECTIONS, axis=1, keepdims=True)


@nb.njit(inline="always")
def _spread(x):
    """The 10 low bits of ``x`` spread to every third bit."""
    x &= 0x3FF
    x = (x | (x << 16)) & 0x30000FF
    x = (x | (x << 8)) & 0x300F00F
    x = (x | (x << 4)) & 0x30C30C3
    x = (x | (x << 2)) & 0x9249249
    return x


@nb.njit(cache=True)
def _morton_codes(points):
    """Morton codes ``(N,)`` of ``points (N, 3)`` on a 1024^3 grid over their bounding box."""
    n = len(points)
    lo = np.empty(3)
    span = np.empty(3)
    for k in range(3):
        lo[k] = points[:, k].min()
        span[k] = max(points[:, k].max() - lo[k], 1e-12)
    codes = np.empty(n, np.int64)
    for i in range(n):
        code = 0
        for k in range(3):
            cell = int((points[i, k] - lo[k]) / span[k] * 1023.0)
            code |= _spread(cell) << k
        codes[i] = code
    return codes


@nb.njit(cache=True)
def signed_volume(tri):
    """The volume (m^3) the closed triangles ``tri (F, 3, 3)`` enclose, negative when they face inwards."""
    total = 0.0
    for t in range(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        total += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
    return total / 6.0


@nb.njit(cache=True)
def unit_normals(tri):
    """``(F, 3)`` unit normals of the triangles ``tri (F, 3, 3)`` (zero for a degenerate one)."""
    out = np.zeros((len(tri), 3))
    for t in range(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        nx = (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1])
        ny = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2])
        nz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        norm = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-20)
        out[t, 0], out[t, 1], out[t, 2] = nx / norm, ny / norm, nz / norm
    return out


def morton_order(points: np.ndarray) -> np.ndarray:
    """The permutation that sorts ``points (N, 3)`` along the Morton (Z-order) curve of a
    1024^3 grid over their bounding box: near points end up near each other."""
    return np.argsort(_morton_codes(np.ascontiguousarray(points, np.float64)), kind="stable")


@nb.njit(parallel=True, cache=True)
def _triangle_boxes(tri):
    """Per triangle of ``tri (F, 3, 3)``: its box ``lo, hi (F, 3)`` and centroid ``(F, 3)``."""
    n = len(tri)
    lo = np.empty((n, 3))
    hi = np.empty((n, 3))
    centre = np.empty((n, 3))
    for t in nb.prange(n):
        for k in range(3):
            a, b, c = tri[t, 0, k], tri[t, 1, k], tri[t, 2, k]
            lo[t, k] = min(a, b, c)
            hi[t, k] = max(a, b, c)
            centre[t, k] = (a + b + c) / 3.0
    return lo, hi, centre


@nb.njit(inline="always")
def _split(idx, cen, s, c, leaf):
    """Partition the centroids ``cen[s:s + c]`` (and ``idx`` with them) at the middle of the
    longest axis of their box (by count where that leaves one side empty): the size of the
    first half, or 0 for a leaf (``c <= leaf``)."""
    if c <= leaf:
        return 0
    x0 = x1 = cen[s, 0]
    y0 = y1 = cen[s, 1]
    z0 = z1 = cen[s, 2]
    for t in range(s + 1, s + c):
        x0, x1 = min(x0, cen[t, 0]), max(x1, cen[t, 0])
        y0, y1 = min(y0, cen[t, 1]), max(y1, cen[t, 1])
        z0, z1 = min(z0, cen[t, 2]), max(z1, cen[t, 2])
    axis, mid = 0, 0.5 * (x0 + x1)
    if y1 - y0 > x1 - x0 and y1 - y0 >= z1 - z0:
        axis, mid = 1, 0.5 * (y0 + y1)
    elif z1 - z0 > x1 - x0 and z1 - z0 > y1 - y0:
        axis, mid = 2, 0.5 * (z0 + z1)
    j = s
    for t in range(s, s + c):
        if cen[t, axis] < mid:
            idx[t], idx[j] = idx[j], idx[t]
            for k in range(3):
                cen[t, k], cen[j, k] = cen[j, k], cen[t, k]
            j += 1
    half = j - s
    if half == 0 or half == c:
        half = c // 2
    return half


@nb.njit(parallel=True, cache=True)
def _build(centre, tri_lo, tri_hi, leaf):
    """The tree: each node's triangles split in two at the middle of the longest axis of their
    centroids' box (at the median where that leaves one side empty), down to leaves of at most
    ``leaf``. Returns the triangle order and the nodes ``(lo (M, 3), hi (M, 3), left (M,),
    start (M,), count (M,))``: an inner node's children are ``left`` and ``left + 1``; a leaf
    holds ``order[start:start + count]``. Nodes are numbered breadth first; the nodes of one
    level own disjoint ranges of the triangles, so they are split in parallel and their
    children numbered in order afterwards (the same tree whatever the thread count)."""
    n = len(centre)
    idx = np.arange(n)
    cen = centre.copy()                   # the centroids in the order of idx, swapped with it
    cap = 2 * n + 1
    start = np.empty(cap, np.int64)
    count = np.empty(cap, np.int64)
    left = np.full(cap, -1, np.int64)
    halves = np.zeros(cap, np.int64)
    start[0], count[0] = 0, n
    first, made = 0, 1
    while first < made:                   # one level of the tree: nodes first .. made - 1
        for i in nb.prange(first, made):
            halves[i] = _split(idx, cen, start[i], count[i], leaf)
        end = made
        for i in range(first, end):
            half = halves[i]
            if half > 0:
                left[i] = made
                start[made], count[made] = start[i], half
                start[made + 1], count[made + 1] = start[i] + half, count[i] - half
                made += 2
        first = end
    lo = np.empty((made, 3))
    hi = np.empty((made, 3))
    for i in range(made - 1, -1, -1):
        if left[i] < 0:
            for k in range(3):
                lo[i, k] = tri_lo[idx[start[i]], k]
                hi[i, k] = tri_hi[idx[start[i]], k]
            for t in range(start[i] + 1, start[i] + count[i]):
                for k in range(3):
                    lo[i, k] = min(lo[i, k], tri_lo[idx[t], k])
                    hi[i, k] = max(hi[i, k], tri_hi[idx[t], k])
        else:
            a, b = left[i], left[i] + 1
            for k in range(3):
                lo[i, k] = min(lo[a, k], lo[b, k])
                hi[i, k] = max(hi[a, k], hi[b, k])
    return idx, lo[:made].copy(), hi[:made].copy(), left[:made].copy(), start[:made].copy(), count[:made].copy()


@nb.njit(parallel=True, cache=True)
def _build_tree(tri, leaf):
    """:func:`_build` over ``tri (F, 3, 3)``: the order, the triangles in that order and the nodes."""
    lo, hi, centre = _triangle_boxes(tri)
    order, nlo, nhi, left, start, count = _build(centre, lo, hi, leaf)
    ordered = np.empty_like(tri)
    for t in nb.prange(len(order)):
        ordered[t] = tri[order[t]]
    return order, ordered, nlo, nhi, left, start, count


@nb.njit(inline="always")
def _box_sq(px, py, pz, lo, hi, i):
    dx = max(lo[i, 0] - px, 0.0, px - hi[i, 0])
    dy = max(lo[i, 1] - py, 0.0, py - hi[i, 1])
    dz = max(lo[i, 2] - pz, 0.0, pz - hi[i, 2])
    return dx * dx + dy * dy + dz * dz


@nb.njit(inline="always")
def _closest_on_triangle(px, py, pz, a, b, c):
    """The point of triangle ``(a, b, c)`` (each ``(3,)``) nearest to ``p``."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w


BLOCK = 32     # queries handled one after the other, each starting from its predecessor's triangle


@nb.njit(parallel=True, cache=True)
def _nearest(points, tri, mask, lo, hi, left, start, count):
    """Squared distance, triangle (sorted index, -1: none allowed) and nearest point of each
    point, over the triangles whose ``mask`` is set. Points go in blocks of :data:`BLOCK`; in a
    block each search starts from the distance to the previous point's triangle (the caller
    orders the points along the Morton curve, so that bound is tight). Ties go to the triangle
    found first, so a result depends on the point and its block, never on the thread count."""
    n = len(points)
    sq = np.full(n, np.inf)
    face = np.full(n, -1, np.int64)
    closest = np.zeros((n, 3))
    for blk in nb.prange((n + BLOCK - 1) // BLOCK):
        stack = np.empty(STACK, np.int64)
        hint = -1
        for i in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            px, py, pz = points[i, 0], points[i, 1], points[i, 2]
            best = np.inf
            bf = -1
            bx = by = bz = 0.0
            if hint >= 0:
                bx, by, bz = _closest_on_triangle(px, py, pz, tri[hint, 0], tri[hint, 1], tri[hint, 2])
                best, bf = (px - bx) ** 2 + (py - by) ** 2 + (pz - bz) ** 2, hint
            stack[0] = 0
            top = 1
            while top:
                top -= 1
                node = stack[top]
                if _box_sq(px, py, pz, lo, hi, node) >= best:
                    continue
                if left[node] < 0:
                    for t in range(start[node], start[node] + count[node]):
                        if not mask[t] or t == bf:
                            continue
                        qx, qy, qz = _closest_on_triangle(px, py, pz, tri[t, 0], tri[t, 1], tri[t, 2])
                        d = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
                        if d < best:
                            best, bf, bx, by, bz = d, t, qx, qy, qz
                else:
                    a, b = left[node], left[node] + 1
                    da, db = _box_sq(px, py, pz, lo, hi, a), _box_sq(px, py, pz, lo, hi, b)
                    if da <= db:            # the nearer child is popped first
                        if db < best:
                            stack[top] = b
                            top += 1
                        if da < best:
                            stack[top] = a
                            top += 1
                    else:
                        if da < best:
                            stack[top] = a
                            top += 1
                        if db < best:
                            stack[top] = b
                            top += 1
            sq[i], face[i] = best, bf
            closest[i, 0], closest[i, 1], closest[i, 2] = bx, by, bz
            hint = bf
    return sq, face, closest


@nb.njit(inline="always")
def _slab(px, py, pz, ix, iy, iz, lo, hi, node):
    """The interval of t over which the ray ``p + t d`` (``i = 1 / d`` per axis) is in box ``node``."""
    t1, t2 = (lo[node, 0] - px) * ix, (hi[node, 0] - px) * ix
    tmin, tmax = min(t1, t2), max(t1, t2)
    t1, t2 = (lo[node, 1] - py) * iy, (hi[node, 1] - py) * iy
    tmin, tmax = max(tmin, min(t1, t2)), min(tmax, max(t1, t2))
    t1, t2 = (lo[node, 2] - pz) * iz, (hi[node, 2] - pz) * iz
    return max(tmin, min(t1, t2)), min(tmax, max(t1, t2))


@nb.njit(inline="always")
def _ray_triangle(px, py, pz, dx, dy, dz, a, b, c):
    """The t at which the ray ``p + t d`` meets triangle ``(a, b, c)`` (Moller-Trumbore, edges
    included), or inf where it does not."""
    e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    if det == 0.0:
        return np.inf
    inv = 1.0 / det
    sx, sy, sz = px - a[0], py - a[1], pz - a[2]
    u = (sx * hx + sy * hy + sz * hz) * inv
    if u < 0.0 or u > 1.0:
        return np.inf
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < 0.0 or u + v > 1.0:
        return np.inf
    return (e2x * qx + e2y * qy + e2z * qz) * inv


@nb.njit(inline="always")
def crosses(px, py, pz, dx, dy, dz, t_end, tol, a, b, c):
    """Whether ``p + t d``, 0 < t < ``t_end``, crosses triangle ``(a, b, c)``: ``(0, 0)`` no,
    ``(1, sign)`` yes (+1 leaving through its outer side, -1 entering), ``(2, 0)`` too close to
    one of its edges (within :data:`RAY_EPS` barycentric) or to an end (within ``tol``) to say."""
    e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    if det == 0.0:
        return 0, 0                  # parallel: a path in a face's plane is caught at its neighbours' edges
    inv = 1.0 / det
    sx, sy, sz = px - a[0], py - a[1], pz - a[2]
    u = (sx * hx + sy * hy + sz * hz) * inv
    if u < -RAY_EPS or u > 1.0 + RAY_EPS:
        return 0, 0
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < -RAY_EPS or u + v > 1.0 + RAY_EPS:
        return 0, 0
    at = (e2x * qx + e2y * qy + e2z * qz) * inv
    if at < -tol or at > t_end + tol:
        return 0, 0
    if u < RAY_EPS or v < RAY_EPS or u + v > 1.0 - RAY_EPS or at < tol or at > t_end - tol:
        return 2, 0
    return 1, (1 if det < 0.0 else -1)      # det < 0: the path leaves through the face's outer side


@nb.njit(inline="always")
def crossings(px, py, pz, dx, dy, dz, t_end, tol, tri, lo, hi, left, start, count, stack):
    """Signed count of the triangles that ``p + t d``, 0 < t < ``t_end``, crosses (+1 leaving
    through a face's outer side, -1 entering), and whether a crossing lies within
    :data:`RAY_EPS` (barycentric) of an edge or within ``tol`` (in t) of either end, where the
    count cannot be trusted (then ``(0, True)``)."""
    ix = 1.0 / dx if dx != 0.0 else np.inf
    iy = 1.0 / dy if dy != 0.0 else np.inf
    iz = 1.0 / dz if dz != 0.0 else np.inf
    stack[0] = 0
    top = 1
    total = 0
    while top:
        top -= 1
        node = stack[top]
        tmin, tmax = _slab(px, py, pz, ix, iy, iz, lo, hi, node)
        if min(tmax, t_end + tol) < max(tmin, 0.0) - tol:
            continue
        if left[node] >= 0:
            stack[top], stack[top + 1] = left[node], left[node] + 1
            top += 2
            continue
        for t in range(start[node], start[node] + count[node]):
            hit, sign = crosses(px, py, pz, dx, dy, dz, t_end, tol, tri[t, 0], tri[t, 1], tri[t, 2])
            if hit == 2:
                return 0, True
            if hit == 1:
                total += sign
    return total, False


@nb.njit(parallel=True, cache=True)
def _first_hit(origins, directions, tri, lo, hi, left, start, count):
    """The nearest triangle (sorted index, -1: none) each ray ``origins + t directions``, t > 0,
    meets, and its t: the Moller-Trumbore test on the nodes the ray passes, nearest first."""
    n = len(origins)
    face = np.full(n, -1, np.int64)
    dist = np.full(n, np.inf)
    for i in nb.prange(n):
        px, py, pz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        ix = 1.0 / dx if dx != 0.0 else np.inf
        iy = 1.0 / dy if dy != 0.0 else np.inf
        iz = 1.0 / dz if dz != 0.0 else np.inf
        stack = np.empty(STACK, np.int64)
        stack[0] = 0
        top = 1
        best = np.inf
        bf = -1
        while top:
            top -= 1
            node = stack[top]
            tmin, tmax = _slab(px, py, pz, ix, iy, iz, lo, hi, node)
            if tmax < max(tmin, 0.0) or tmin > best:
                continue
            if left[node] >= 0:
                stack[top], stack[top + 1] = left[node], left[node] + 1
                top += 2
                continue
            for t in range(start[node], start[node] + count[node]):
                at = _ray_triangle(px, py, pz, dx, dy, dz, tri[t, 0], tri[t, 1], tri[t, 2])
                if 0.0 < at < best:
                    best, bf = at, t
        face[i], dist[i] = bf, best
    return face, dist


TARGETS_PER_CELL = 2.0   # targets per grid cell of _sight_lines (1 to 4 ran within 10 % of each other)
SIGHT_MARGIN = 1e-7   # tangent-plane slack of a triangle's projected box (rounding of the exact test)


@nb.njit(cache=True)
def _sight_lines(origin, targets, clearance, tri):
    """Whether some triangle of ``tri (F, 3, 3)`` meets the segment from ``origin (3,)`` to each of
    ``targets (N, 3)`` short of ``clearance`` m before the target, by the exact test of every
    (target, triangle) pair whose central projection from ``origin`` can overlap.

    The targets are projected onto a plane facing their mean direction and binned in a grid;
    each triangle in front of the origin visits the cells under its projected box (the ray to a
    target meets a triangle only where the target's projection lies in the triangle's), and a
    triangle reaching behind the origin, or a target behind it, is tested against every
    target. The answer is the pair test's, which does not depend on the order of the pairs."""
    n = len(targets)
    out = np.zeros(n, np.bool_)
    if n == 0:
        return out
    px, py, pz = origin[0], origin[1], origin[2]
    dirs = np.empty((n, 3))
    limit = np.empty(n)
    mean = np.zeros(3)
    for i in range(n):
        dx, dy, dz = targets[i, 0] - px, targets[i, 1] - py, targets[i, 2] - pz
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        dirs[i, 0], dirs[i, 1], dirs[i, 2] = dx / length, dy / length, dz / length
        limit[i] = length - clearance
        for k in range(3):
            mean[k] += dirs[i, k]
    e3 = mean / max(np.sqrt((mean * mean).sum()), 1e-300)
    axis = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(e3, axis)
    e1 /= np.sqrt((e1 * e1).sum())
    e2 = np.cross(e3, e1)
    pa, pb, depth = np.empty(n), np.empty(n), np.empty(n)
    front = np.zeros(n, np.bool_)
    a_lo, a_hi, b_lo, b_hi = np.inf, -np.inf, np.inf, -np.inf
    for i in range(n):
        rx, ry, rz = targets[i, 0] - px, targets[i, 1] - py, targets[i, 2] - pz
        z = rx * e3[0] + ry * e3[1] + rz * e3[2]
        depth[i] = limit[i] * (dirs[i, 0] * e3[0] + dirs[i, 1] * e3[1] + dirs[i, 2] * e3[2])
        if z > 0.0:
            front[i] = True
            pa[i] = (rx * e1[0] + ry * e1[1] + rz * e1[2]) / z
            pb[i] = (rx * e2[0] + ry * e2[1] + rz * e2[2]) / z
            a_lo, a_hi, b_lo, b_hi = min(a_lo, pa[i]), max(a_hi, pa[i]), min(b_lo, pb[i]), max(b_hi, pb[i])
    span_a, span_b = max(a_hi - a_lo, 1e-12), max(b_hi - b_lo, 1e-12)
    size = np.sqrt(span_a * span_b / max(n / TARGETS_PER_CELL, 1.0))     # square cells
    cols = max(1, min(1024, int(span_a / size) + 1))
    rows = max(1, min(1024, int(span_b / size) + 1))
    sa, sb = span_a / cols, span_b / rows
    first = np.zeros(rows * cols + 1, np.int64)
    cell = np.empty(n, np.int64)
    for i in range(n):
        if front[i]:
            ca = min(int((pa[i] - a_lo) / sa), cols - 1)
            cb = min(int((pb[i] - b_lo) / sb), rows - 1)
            cell[i] = cb * cols + ca
            first[cell[i] + 1] += 1
    for c in range(rows * cols):
        first[c + 1] += first[c]
    fill = first[:-1].copy()
    members = np.empty(first[-1], np.int64)
    for i in range(n):
        if front[i]:
            members[fill[cell[i]]] = i
            fill[cell[i]] += 1
    for t in range(len(tri)):
        behind, ahead = 0, 0
        ta_lo, ta_hi, tb_lo, tb_hi, near = np.inf, -np.inf, np.inf, -np.inf, np.inf
        for v in range(3):
            rx, ry, rz = tri[t, v, 0] - px, tri[t, v, 1] - py, tri[t, v, 2] - pz
            z = rx * e3[0] + ry * e3[1] + rz * e3[2]
            near = min(near, z)
            if z <= 1e-9:
                behind += 1
                continue
            ahead += 1
            a = (rx * e1[0] + ry * e1[1] + rz * e1[2]) / z
            b = (rx * e2[0] + ry * e2[1] + rz * e2[2]) / z
            ta_lo, ta_hi, tb_lo, tb_hi = min(ta_lo, a), max(ta_hi, a), min(tb_lo, b), max(tb_hi, b)
        if ahead == 0:
            continue                       # wholly behind the origin's plane: no segment reaches it
        if behind:                         # reaches behind the origin: its projection is unbounded
            for i in range(n):
                if not out[i]:
                    at = _ray_triangle(px, py, pz, dirs[i, 0], dirs[i, 1], dirs[i, 2], tri[t, 0], tri[t, 1], tri[t, 2])
                    out[i] = 0.0 < at < limit[i]
            continue
        ta_lo, ta_hi = ta_lo - SIGHT_MARGIN * (1.0 + abs(ta_lo)), ta_hi + SIGHT_MARGIN * (1.0 + abs(ta_hi))
        tb_lo, tb_hi = tb_lo - SIGHT_MARGIN * (1.0 + abs(tb_lo)), tb_hi + SIGHT_MARGIN * (1.0 + abs(tb_hi))
        if ta_hi < a_lo or ta_lo > a_hi or tb_hi < b_lo or tb_lo > b_hi:
            continue
        c0 = int((ta_lo - a_lo) / sa) if ta_lo > a_lo else 0
        c1 = min(int((ta_hi - a_lo) / sa), cols - 1)
        r0 = int((tb_lo - b_lo) / sb) if tb_lo > b_lo else 0
        r1 = min(int((tb_hi - b_lo) / sb), rows - 1)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                for m in range(first[r * cols + c], first[r * cols + c + 1]):
                    i = members[m]
                    if out[i] or near > depth[i] + 1e-9 or pa[i] < ta_lo or pa[i] > ta_hi or pb[i] < tb_lo \
                            or pb[i] > tb_hi:      # (a triangle wholly beyond the segment's end cannot block)
                        continue
                    at = _ray_triangle(px, py, pz, dirs[i, 0], dirs[i, 1], dirs[i, 2], tri[t, 0], tri[t, 1], tri[t, 2])
                    out[i] = 0.0 < at < limit[i]
    for i in range(n):                     # a target behind the origin's plane: against every triangle
        if not front[i]:
            for t in range(len(tri)):
                at = _ray_triangle(px, py, pz, dirs[i, 0], dirs[i, 1], dirs[i, 2], tri[t, 0], tri[t, 1], tri[t, 2])
                if 0.0 < at < limit[i]:
                    out[i] = True
                    break
    return out


@nb.njit(parallel=True, cache=True)
def _pairs_nearest(points, which, tri):
    n = len(which)
    sq = np.empty(n)
    closest = np.empty((n, 3))
    for k in nb.prange(n):
        px, py, pz = points[which[k], 0], points[which[k], 1], points[which[k], 2]
        qx, qy, qz = _closest_on_triangle(px, py, pz, tri[k, 0], tri[k, 1], tri[k, 2])
        sq[k] = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        closest[k, 0], closest[k, 1], closest[k, 2] = qx, qy, qz
    return sq, closest


def pairs_nearest(points: np.ndarray, which: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared distance ``(k,)`` and nearest point ``(k, 3)`` of each triangle ``triangles (k, 3, 3)``
    to its point ``points[which]`` (``points (N, 3)``, ``which (k,)``), the same bits as
    :meth:`TriangleBVH.nearest` gives for that triangle."""
    return _pairs_nearest(np.ascontiguousarray(points, np.float64), np.ascontiguousarray(which, np.int64),
                          np.ascontiguousarray(triangles, np.float64).reshape(-1, 3, 3))


@nb.njit(cache=True)
def _keep_nearest(sq, closest, point, pair_sq, pair_closest):
    for k in range(len(point)):
        if pair_sq[k] < sq[point[k]]:
            sq[point[k]] = pair_sq[k]
            closest[point[k], 0], closest[point[k], 1], closest[point[k], 2] = (pair_closest[k, 0], pair_closest[k, 1],
                                                                            pair_closest[k, 2])


def keep_nearest(sq: np.ndarray, closest: np.ndarray, point: np.ndarray, pair_sq: np.ndarray,
                 pair_closest: np.ndarray) -> None:
    """Lower ``sq (N,)`` and ``closest (N, 3)`` in place to each candidate (its point ``point
    (k,)``, squared distance ``pair_sq (k,)``, nearest point ``pair_closest (k, 3)``) that beats
    its point's; of equal candidates the first wins."""
    _keep_nearest(sq, closest, np.ascontiguousarray(point, np.int64), np.ascontiguousarray(pair_sq, np.float64),
                  np.ascontiguousarray(pair_closest, np.float64).reshape(-1, 3))


@nb.njit(cache=True)
def _rank_in_groups(point, key):
    order = np.empty(len(point), np.int64)
    rank = np.empty(len(point), np.int64)
    first = 0
    while first < len(point):
        last = first
        while last < len(point) and point[last] == point[first]:
            last += 1
        inner = np.argsort(key[first:last], kind="mergesort")
        for k in range(last - first):
            order[first + k] = first + inner[k]
            rank[first + k] = k
        first = last
    return order, rank


def rank_in_groups(point: np.ndarray, key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For pairs grouped by ``point (k,)`` (equal values adjacent): the order ``(k,)`` that sorts
    each group by ``key (k,)`` (stable: ``np.lexsort((key, point))`` where ``point`` is sorted),
    and each pair's rank in its group in that order."""
    return _rank_in_groups(np.ascontiguousarray(point, np.int64), np.ascontiguousarray(key, np.float64))


@nb.njit(cache=True)
def _within(points, radii, tri, mask, lo, hi, left, start, count):
    """``(pairs, 2)`` (point, sorted triangle) of every masked triangle nearer than the point's radius."""
    out = []
    stack = np.empty(STACK, np.int64)
    for i in range(len(points)):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        r2 = radii[i] * radii[i]
        stack[0] = 0
        top = 1
        while top:
            top -= 1
            node = stack[top]
            if _box_sq(px, py, pz, lo, hi, node) > r2:
                continue
            if left[node] >= 0:
                stack[top], stack[top + 1] = left[node], left[node] + 1
                top += 2
                continue
            for t in range(start[node], start[node] + count[node]):
                if mask[t]:
                    qx, qy, qz = _closest_on_triangle(px, py, pz, tri[t, 0], tri[t, 1], tri[t, 2])
                    if (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2 <= r2:
                        out.append((i, t))
    result = np.empty((len(out), 2), np.int64)
    for k in range(len(out)):
        result[k, 0], result[k, 1] = out[k]
    return result


class TriangleBVH:
    """The tree over ``triangles (F, 3, 3)`` metres (float64). ``faces`` of its queries are
    indices into ``triangles``."""

    def __init__(self, triangles: np.ndarray) -> None:
        tri = np.ascontiguousarray(triangles, np.float64)
        if len(tri) == 0:
            raise ValueError("a BVH needs at least one triangle")
        self.order, self.tri, *nodes = _build_tree(tri, LEAF)
        self.nodes = tuple(nodes)          # the tree's arrays, as the kernels take them
        self._all = np.ones(len(tri), np.bool_)

    def _sorted_mask(self, mask: np.ndarray | None) -> np.ndarray:
        return self._all if mask is None else np.ascontiguousarray(np.asarray(mask, bool)[self.order])

    def nearest(self, points: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Squared distance ``(N,)``, triangle ``(N,)`` (-1 where ``mask`` allows none) and
        nearest point ``(N, 3)`` among the triangles ``mask (F,)`` allows (default: all)."""
        p = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
        sq, face, closest = _nearest(p, self.tri, self._sorted_mask(mask), *self.nodes)
        return sq, np.where(face >= 0, self.order[np.maximum(face, 0)], -1), closest

    def first_hit(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The triangle ``(N,)`` (-1: none) each ray ``origins (N, 3)`` + t ``directions (N, 3)``,
        t > 0, meets first, and its t ``(N,)`` (inf: none)."""
        o = np.ascontiguousarray(np.broadcast_to(origins, np.shape(directions)), np.float64)
        face, t = _first_hit(o, np.ascontiguousarray(directions, np.float64), self.tri, *self.nodes)
        return np.where(face >= 0, self.order[np.maximum(face, 0)], -1), t

    def blocked(self, origin: np.ndarray, targets: np.ndarray, clearance: float) -> np.ndarray:
        """``(N,)`` bool: some triangle meets the segment from ``origin (3,)`` to each of ``targets
        (N, 3)`` more than ``clearance`` m before the target (no clear line of sight)."""
        return _sight_lines(np.ascontiguousarray(origin, np.float64), np.ascontiguousarray(targets, np.float64),
                            float(clearance), self.tri)

    def within(self, points: np.ndarray, radii: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """``(pairs, 2)`` int: (point, triangle) for every allowed triangle within ``radii (N,)`` m of each point."""
        p = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
        pairs = _within(p, np.ascontiguousarray(radii, np.float64), self.tri, self._sorted_mask(mask), *self.nodes)
        pairs[:, 1] = self.order[pairs[:, 1]]
        return pairs


def tetrahedron() -> np.ndarray:
    """``(4, 3, 3)`` the triangles of a small closed outward tetrahedron: what ``warm`` compiles on."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return v[np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])]


@lru_cache(maxsize=1)
def warm() -> None:
    """Compile every kernel (or load it from numba's cache beside this file) with a tetrahedron."""
    tri = tetrahedron()
    bvh = TriangleBVH(tri)
    points = np.array([[0.1, 0.1, 0.1], [2.0, 2.0, 2.0]])
    bvh.nearest(points)
    bvh.nearest(points, np.array([True, False, True, True]))
    bvh.within(points, np.ones(2))
    pairs_nearest(points, np.array([0, 1]), tri[:2])
    keep_nearest(np.full(2, np.inf), np.zeros((2, 3)), np.array([0, 1]), np.ones(2), np.zeros((2, 3)))
    rank_in_groups(np.array([0, 0, 1]), np.array([2.0, 1.0, 0.0]))
    bvh.first_hit(points, np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
    bvh.blocked(points[1], points[:1], 1e-3)
    signed_volume(tri)
    unit_normals(tri)
    morton_order(points)
