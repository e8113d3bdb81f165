"""Exact signed distance to a closed triangle mesh (metres, positive outside).

* Magnitude: exact distance to the nearest triangle (libigl AABB tree).
* Sign: inside where the generalised winding number w > 0.5 (Jacobson et al. 2013). This stays
  right where a posed body intersects itself, where ray parity and pseudonormal signs fail.
  w comes from the fast winding number (Barill et al. 2018); the few points whose w lies
  within ``EXACT_BAND`` of 0.5 are recomputed with the exact winding number.

libigl's own ``signed_distance`` with a winding-number sign multiplies the distance by
(1 - 2w), which is not the distance where w is not exactly 0 or 1: we never use it.
"""

from __future__ import annotations

import igl
import numpy as np

from generators.errors import UserError

EXACT_BAND = 0.05


class MeshNotClosedError(UserError):
    """The mesh has a boundary, a non-manifold edge or inconsistently oriented faces."""


def check_closed(faces: np.ndarray) -> None:
    """Raise :class:`MeshNotClosedError` unless every directed edge appears exactly once and
    its reverse exactly once too (a closed, consistently oriented, edge-manifold surface)."""
    f = np.asarray(faces, dtype=np.int64)
    half = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    key = half[:, 0] * n + half[:, 1]
    uniq, counts = np.unique(key, return_counts=True)
    if (counts > 1).any():
        raise MeshNotClosedError(f"mesh is not closed: {int((counts > 1).sum())} directed edges are used twice "
                                 "(non-manifold or inconsistently oriented faces); repair the mesh first")
    reverse = half[:, 1] * n + half[:, 0]
    missing = int((~np.isin(reverse, uniq)).sum())
    if missing:
        raise MeshNotClosedError(f"mesh is not closed: {missing} boundary edges; close its holes first")


class WindingNumber:
    """Generalised winding number of one closed mesh (fast, exact within ``EXACT_BAND`` of 0.5).

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)`` vertex indices.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if not np.isfinite(self.vertices).all():
            raise ValueError("mesh vertices hold NaN or infinite values")
        self._fwn = igl.FastWindingNumberBVH()
        self._fwn.init(self.vertices, self.faces, 2)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` winding number of ``points`` (N, 3): 1 inside, 0 outside."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        w = self._fwn.winding_number(p, 2.0)
        unsure = np.abs(w - 0.5) < EXACT_BAND
        if unsure.any():
            w[unsure] = igl.winding_number(self.vertices, self.faces, np.ascontiguousarray(p[unsure]))
        return w


class MeshSDF:
    """Signed distance of one posed mesh; trees are built once and reused across calls.

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)`` vertex indices of a closed, outward-oriented surface.
        check: verify closedness first (:func:`check_closed`).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, check: bool = True, sort_queries: bool = True) -> None:
        if check:
            check_closed(faces)
        self.sort_queries = sort_queries
        self.winding_number = WindingNumber(vertices, faces)
        self.vertices, self.faces = self.winding_number.vertices, self.winding_number.faces
        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.faces)

    def unsigned(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` float64 exact distance to the nearest triangle."""
        sq, _, _ = self._tree.squared_distance(self.vertices, self.faces, np.ascontiguousarray(points, dtype=np.float64))
        return np.sqrt(sq)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` float64 signed distance, negative inside. Points are queried in Z order
        (``sort_queries``): the same values, from trees walked with fewer cache misses
        (15% less time for 8,192 queries on a body)."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        if not self.sort_queries or len(p) < 256:
            d = self.unsigned(p)
            return np.where(self.winding_number(p) > 0.5, -d, d)
        order = z_order(p)
        sorted_points = np.ascontiguousarray(p[order])
        d = self.unsigned(sorted_points)
        out = np.empty(len(p))
        out[order] = np.where(self.winding_number(sorted_points) > 0.5, -d, d)
        return out


def z_order(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """The permutation that sorts ``points (N, 3)`` along the Morton (Z-order) curve of a
    ``2^bits`` grid over their bounding box: near points end up near each other."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    cell = ((points - lo) / np.maximum(hi - lo, 1e-12) * (2 ** bits - 1)).astype(np.uint64)
    code = np.zeros(len(points), dtype=np.uint64)
    for b in range(bits):
        for axis in range(3):
            code |= ((cell[:, axis] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + axis)
    return np.argsort(code, kind="stable")


def signed_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, check: bool = True) -> np.ndarray:
    """One-shot :class:`MeshSDF`: ``(N,)`` float64 signed distance of ``points`` (N, 3)."""
    return MeshSDF(vertices, faces, check=check)(points)
