"""Exact signed distance to a closed triangle mesh (metres, positive outside).

The solid is what the surface encloses: the points whose generalised winding number w > 0.5
(Jacobson et al. 2013). A posed body whose parts overlap (an arm pressed into the torso) is
then the *union* of its parts, and its SDF is the distance to the union's boundary:

* Sign: inside where w > 0.5. This stays right where a posed body intersects itself, where ray
  parity (w = 2 counts as outside) and pseudonormal signs fail. w comes from the fast winding
  number (Barill et al. 2018); the few points whose w lies within ``EXACT_BAND`` of 0.5 are
  recomputed with the exact winding number.
* Magnitude outside: the exact distance to the nearest triangle (libigl AABB tree); the
  nearest triangle of an outside point always lies on the union's boundary.
* Magnitude inside: the distance to the nearest *exposed* triangle. A triangle buried inside
  another part (w > 0.5 just off its outer side) is not on the union's boundary, and an inside
  point near it is deeper than the distance to it says. Where an inside point's nearest
  triangle is buried, it is measured again against the union's boundary only: the exposed
  triangles, and of the triangles around the curve where two parts meet (the buried ones and
  their neighbours), the exposed ones of their sub-triangles (cut 8 x 8), so the depth there
  is exact to within about 1/8 of a triangle.

See ``docs/ARCHITECTURE.md`` (ground truth) for why these rules and not trimesh's or libigl's.

libigl's own ``signed_distance`` with a winding-number sign multiplies the distance by
(1 - 2w), which is not the distance where w is not exactly 0 or 1: we never use it.
"""

from __future__ import annotations

import igl
import numpy as np

from core.errors import UserError

EXACT_BAND = 0.05
BURIED_OFFSET_M = 1e-5   # how far off its outer side a triangle's centroid is tested for being buried
CROSSING_SUBDIVISION = 8  # a triangle crossed by the curve where two parts meet is cut into 8^2 to find its exposed part


def _subtriangle_weights(n: int) -> np.ndarray:
    """``(n^2, 3, 3)`` barycentric weights of the corners of a triangle's ``n^2`` sub-triangles."""
    out = []
    for i in range(n):
        for j in range(n - i):
            out.append([(i, j), (i + 1, j), (i, j + 1)])
            if i + j < n - 1:
                out.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    ij = np.array(out, dtype=np.float64) / n                               # (n^2, 3 corners, 2)
    return np.stack([1 - ij[..., 0] - ij[..., 1], ij[..., 0], ij[..., 1]], axis=-1)


_SUBTRIANGLES = _subtriangle_weights(CROSSING_SUBDIVISION)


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


class MeshInsideOutError(UserError):
    """The mesh's faces wind clockwise seen from outside: its normals point into the body."""


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """The volume (m^3) a closed mesh encloses, negative when its faces are oriented inwards."""
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def check_outward(vertices: np.ndarray, faces: np.ndarray) -> None:
    """Raise :class:`MeshInsideOutError` unless the closed mesh encloses a positive volume, i.e.
    its faces are counter-clockwise seen from outside (normals out). An inside-out mesh would
    give a winding number of -1 inside, and so a positive SDF everywhere."""
    volume = signed_volume(vertices, faces)
    if not volume > 0:
        raise MeshInsideOutError(f"mesh is inside out (signed volume {volume:.4g} m^3 <= 0): its normals point inwards; "
                                 "flip every face (faces[:, [0, 2, 1]]) and run again")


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
        check: verify closedness first (:func:`check_closed`). Orientation is always checked
            (:func:`check_outward`, a sum over the faces).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, check: bool = True, sort_queries: bool = True) -> None:
        if check:
            check_closed(faces)
        self.sort_queries = sort_queries
        self.winding_number = WindingNumber(vertices, faces)
        self.vertices, self.faces = self.winding_number.vertices, self.winding_number.faces
        check_outward(self.vertices, self.faces)
        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.faces)
        self._state = np.zeros(len(self.faces), dtype=np.uint8)   # per face: 0 unknown, 1 exposed, 2 buried
        self._vertex_faces = None                                  # (V, F) incidence, on first need

    def unsigned(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` float64 exact distance to the nearest triangle (buried ones included)."""
        return np.sqrt(self._nearest(points)[0])

    def _nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Squared distance, nearest face and nearest point ``(N, 3)`` on any triangle."""
        return self._tree.squared_distance(self.vertices, self.faces, np.ascontiguousarray(points, dtype=np.float64))

    def _off_outer_side(self, tri: np.ndarray, points: np.ndarray) -> np.ndarray:
        """``points (..., 3)`` on triangles ``tri (..., 3, 3)`` moved ``BURIED_OFFSET_M`` along their normal."""
        normal = np.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-30)
        return points + BURIED_OFFSET_M * normal

    def buried(self, face_ids: np.ndarray) -> np.ndarray:
        """``(len(face_ids),)`` bool: the triangle's centroid lies inside another part of the solid
        (moved ``BURIED_OFFSET_M`` off its outer side, it has w > 0.5)."""
        tri = self.vertices[self.faces[face_ids]]
        return self.winding_number(self._off_outer_side(tri, tri.mean(axis=1))) > 0.5

    def _neighbours(self, faces: np.ndarray) -> np.ndarray:
        """The faces that share a vertex with any of ``faces``."""
        if self._vertex_faces is None:
            import scipy.sparse as sp

            n = len(self.faces)
            self._vertex_faces = sp.csr_matrix((np.ones(3 * n, dtype=bool), (self.faces.ravel(), np.repeat(np.arange(n), 3))),
                                               shape=(len(self.vertices), n))
        rows = self._vertex_faces[np.unique(self.faces[faces])]
        return np.unique(rows.indices)

    def _grow_buried(self, seeds: np.ndarray) -> None:
        """Classify the faces of the buried regions that hold ``seeds`` (and the ring of exposed
        faces around them), walking from face to neighbouring face while they are buried."""
        frontier = seeds[self._state[seeds] == 0]
        while len(frontier):
            self._state[frontier] = np.where(self.buried(frontier), 2, 1)
            grown = frontier[self._state[frontier] == 2]
            ring = self._neighbours(grown) if len(grown) else np.empty(0, dtype=np.int64)
            frontier = ring[self._state[ring] == 0]

    def _union_surface(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vertices, faces and each face's parent (original face index) of the union's boundary
        as far as it is classified: every face but the buried ones whole, and of the buried faces
        and their neighbours (where the curve on which two parts meet runs), the exposed ones of
        their ``CROSSING_SUBDIVISION``^2 sub-triangles."""
        near_curve = np.zeros(len(self.faces), dtype=bool)
        near_curve[self._neighbours(np.flatnonzero(self._state == 2))] = True
        parents = np.flatnonzero(near_curve)
        tri = self.vertices[self.faces[parents]]
        sub = np.einsum("sck,fkd->fscd", _SUBTRIANGLES, tri).reshape(-1, 3, 3)
        keep = ~(self.winding_number(self._off_outer_side(sub, sub.mean(axis=1))) > 0.5)
        extra = sub[keep].reshape(-1, 3)
        whole = np.flatnonzero(~near_curve)
        vertices = np.concatenate([self.vertices, extra])
        faces = np.concatenate([self.faces[whole], len(self.vertices) + np.arange(len(extra)).reshape(-1, 3)])
        parent = np.concatenate([whole, np.repeat(parents, len(_SUBTRIANGLES))[keep]])
        return np.ascontiguousarray(vertices), np.ascontiguousarray(faces, dtype=np.int64), parent

    def _depth_to_union(self, points: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance from ``points`` (inside, nearest to the buried faces ``seeds``) to the union's
        boundary, and the nearest point ``(N, 3)`` on it. Only the buried regions that matter are classified: those of the seeds, then
        those of any unclassified face that a point finds nearest on the boundary built so far,
        until every point's nearest face there is known to be exposed."""
        self._grow_buried(seeds)
        while True:
            vertices, faces, parent = self._union_surface()
            tree = igl.AABB()
            tree.init(vertices, faces)
            sq, face, closest = tree.squared_distance(vertices, faces, np.ascontiguousarray(points))
            unknown = np.unique(parent[face][self._state[parent[face]] == 0])
            if not len(unknown):
                return np.sqrt(sq), closest
            self._grow_buried(unknown)

    def _signed(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ``(N,)`` and the nearest point ``(N, 3)`` of the solid's boundary."""
        sq, face, closest = self._nearest(p)
        d = np.sqrt(sq)
        inside = self.winding_number(p) > 0.5
        if inside.any():
            nearest = np.unique(face[inside])
            fresh = nearest[self._state[nearest] == 0]
            self._state[fresh] = np.where(self.buried(fresh), 2, 1)
            hit = nearest[self._state[nearest] == 2]
            redo = np.flatnonzero(inside & np.isin(face, hit))
            if len(redo):
                d[redo], closest[redo] = self._depth_to_union(p[redo], hit)
        return np.where(inside, -d, d), closest

    def signed_with_closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N,)`` float64 signed distance (negative inside) and ``(N, 3)`` the nearest point of
        the solid's boundary. Points are queried in Z order (``sort_queries``): the same values,
        from trees walked with fewer cache misses (15% less time for 8,192 queries on a body)."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        if not self.sort_queries or len(p) < 256:
            return self._signed(p)
        order = z_order(p)
        d, closest = np.empty(len(p)), np.empty((len(p), 3))
        d[order], closest[order] = self._signed(np.ascontiguousarray(p[order]))
        return d, closest

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` float64 signed distance to the solid's boundary, negative inside."""
        return self.signed_with_closest(points)[0]

    def gradient(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3)`` float64 exact gradient of the SDF: the unit vector from the nearest boundary
        point to the point outside, from the point to it inside (zero on the surface, where the
        gradient is the normal and no point lies off it to say which)."""
        d, closest = self.signed_with_closest(points)
        offset = np.asarray(points, np.float64) - closest
        norm = np.linalg.norm(offset, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(norm > 0, offset / norm, 0.0)
        return np.where(d[:, None] < 0, -unit, unit)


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
