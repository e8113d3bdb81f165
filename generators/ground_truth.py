"""Exact signed distance to a closed triangle mesh (metres, positive outside).

The solid is what the surface encloses: the points whose generalised winding number w > 0.5
(Jacobson et al. 2013). A posed body whose parts overlap (an arm pressed into the torso) is
then the *union* of its parts, and its SDF is the distance to the union's boundary:

* Sign: inside where w > 0.5. This stays right where a posed body intersects itself, where ray
  parity (w = 2 counts as outside) and pseudonormal signs fail. w is an exact integer off the
  surface, counted along a ray (:func:`generators.winding.winding_number`).
* Magnitude outside: the exact distance to the nearest triangle (the mesh's BVH,
  :mod:`generators.mesh_bvh`); the nearest triangle of an outside point always lies on the
  union's boundary.
* Magnitude inside: the distance to the nearest *exposed* triangle. A triangle buried inside
  another part (w > 0.5 just off its outer side) is not on the union's boundary, and an inside
  point near it is deeper than the distance to it says. Where an inside point's nearest
  triangle is buried, it is measured again against the union's boundary only: the exposed
  triangles, and of the triangles around the curve where two parts meet (the buried ones and
  their neighbours), the exposed ones of their sub-triangles (cut 8 x 8), so the depth there
  is exact to within about 1/8 of a triangle. The search is local and nearest first: only the
  faces nearer to such a point than its nearest whole face are tested or cut, and of those only
  while one may beat the best found, so the pass costs in proportion to the points it concerns.

See ``docs/ARCHITECTURE.md`` (ground truth) for why these rules and not trimesh's or libigl's.

libigl's own ``signed_distance`` with a winding-number sign multiplies the distance by
(1 - 2w), which is not the distance where w is not exactly 0 or 1: we never use it.
"""

from __future__ import annotations

import igl
import numpy as np

from core.errors import UserError
from generators import mesh_bvh, winding
from generators.mesh_bvh import TriangleBVH, morton_order

BURIED_OFFSET_M = 1e-5   # how far off its outer side a triangle's centroid is tested for being buried
CROSSING_SUBDIVISION = 8  # a triangle crossed by the curve where two parts meet is cut into 8^2 to find its exposed part
NEAREST_FIRST_WINDOW = 16  # the faces a point weighs at once in the burial pass, nearest first (then 32, 64...)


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
_NOTHING = np.empty((0, 3, 3))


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
    return float(mesh_bvh.signed_volume(np.ascontiguousarray(np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)])))


def check_outward(vertices: np.ndarray, faces: np.ndarray, volume: float | None = None) -> None:
    """Raise :class:`MeshInsideOutError` unless the closed mesh encloses a positive volume, i.e.
    its faces are counter-clockwise seen from outside (normals out). An inside-out mesh would
    give a winding number of -1 inside, and so a positive SDF everywhere. ``volume``: the
    mesh's :func:`signed_volume`, when the caller has it."""
    volume = signed_volume(vertices, faces) if volume is None else volume
    if not volume > 0:
        raise MeshInsideOutError(f"mesh is inside out (signed volume {volume:.4g} m^3 <= 0): its normals point inwards; "
                                 "flip every face (faces[:, [0, 2, 1]]) and run again")


class WindingNumber:
    """Generalised winding number of one closed mesh: 1 inside, 0 outside, 2 inside two
    overlapping parts; an integer off the surface, counted along a ray
    (:func:`generators.winding.winding_number`), and libigl's exact winding number
    for a point on the surface.

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)`` vertex indices.
        bvh: the mesh's tree, when the caller has built it already.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, bvh: TriangleBVH | None = None) -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if not np.isfinite(self.vertices).all():
            raise ValueError("mesh vertices hold NaN or infinite values")
        self.bvh = bvh or TriangleBVH(self.vertices[self.faces])

    def exact(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` libigl's exact winding number (a sum of solid angles over every face)."""
        return igl.winding_number(self.vertices, self.faces, np.ascontiguousarray(points, np.float64))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` winding number of ``points`` (N, 3)."""
        return winding.winding_number(self.bvh, points, self.exact)


class MeshSDF:
    """Signed distance of one posed mesh; its tree is built once and reused across calls.

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)`` vertex indices of a closed, outward-oriented surface.
        check: verify closedness first (:func:`check_closed`). Orientation is always checked
            (:func:`check_outward`, a sum over the faces).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, check: bool = True) -> None:
        if check:
            check_closed(faces)
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        if not np.isfinite(vertices).all():
            raise ValueError("mesh vertices hold NaN or infinite values")
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        triangles = vertices.take(faces.reshape(-1), axis=0).reshape(-1, 3, 3)   # 4x vertices[faces]
        check_outward(vertices, faces, float(mesh_bvh.signed_volume(triangles)))
        self.bvh = TriangleBVH(triangles)
        self.winding_number = WindingNumber(vertices, faces, self.bvh)
        self.vertices, self.faces = self.winding_number.vertices, self.winding_number.faces
        self._state = np.zeros(len(self.faces), dtype=np.uint8)   # per face: 0 unknown, 1 exposed, 2 buried
        self._anchor_w = np.full(len(self.faces), np.nan)          # per face: w just off its centroid, once tested
        self._exposed_parts: dict[int, np.ndarray] = {}            # face -> its exposed sub-triangles (k, 3, 3)
        self._near_curve = np.zeros(len(self.faces), dtype=bool)   # per face: it shares a vertex with a face found buried

    def unsigned(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` float64 exact distance to the nearest triangle (buried ones included)."""
        return np.sqrt(self.bvh.nearest(points)[0])

    def _off_outer_side(self, tri: np.ndarray, points: np.ndarray) -> np.ndarray:
        """``points (..., 3)`` on triangles ``tri (..., 3, 3)`` moved ``BURIED_OFFSET_M`` along their normal."""
        normal = np.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-30)
        return points + BURIED_OFFSET_M * normal

    def _anchors(self, face_ids: np.ndarray) -> np.ndarray:
        """``(n, 3)`` the centroids of ``face_ids`` moved ``BURIED_OFFSET_M`` off their outer side."""
        tri = self.vertices[self.faces[face_ids]]
        return self._off_outer_side(tri, tri.mean(axis=1))

    def buried(self, face_ids: np.ndarray) -> np.ndarray:
        """``(len(face_ids),)`` bool: the triangle's centroid lies inside another part of the solid
        (moved ``BURIED_OFFSET_M`` off its outer side, it has w > 0.5)."""
        w = self.winding_number(self._anchors(face_ids))
        self._anchor_w[face_ids] = w
        return w > 0.5

    def _neighbours(self, faces: np.ndarray) -> np.ndarray:
        """The faces that share a vertex with any of ``faces`` (``faces`` among them), sorted."""
        touched = np.zeros(len(self.vertices), dtype=bool)
        touched[self.faces[faces]] = True
        f = self.faces
        return np.flatnonzero(touched[f[:, 0]] | touched[f[:, 1]] | touched[f[:, 2]])

    def _classify(self, faces: np.ndarray) -> None:
        """Test those of ``faces`` not yet tested for being buried (:meth:`buried`), once per mesh."""
        fresh = faces[self._state[faces] == 0]
        if len(fresh):
            buried = self.buried(fresh)
            self._state[fresh] = np.where(buried, 2, 1)
            if buried.any():
                self._near_curve[self._neighbours(fresh[buried])] = True

    def _cut(self, faces: np.ndarray) -> None:
        """Store the exposed part of each of ``faces`` (classified, near the curve) as triangles
        ``(k, 3, 3)``: a face whose ``CROSSING_SUBDIVISION``^2 sub-triangles are all exposed is kept
        whole, one that the curve crosses gives its exposed sub-triangles, a buried one nothing.
        Each face is cut and tested once per mesh."""
        fresh = np.array([f for f in faces.tolist() if f not in self._exposed_parts], np.int64)
        if not len(fresh):
            return
        tri = self.vertices[self.faces[fresh]]
        keep = ~(winding.subtriangle_winding(self.bvh, tri, self._anchor_w[fresh], _SUBTRIANGLES, BURIED_OFFSET_M,
                                             self.winding_number.exact) > 0.5)
        whole, none = keep.all(axis=1), ~keep.any(axis=1)
        for k, f in enumerate(fresh.tolist()):
            if whole[k]:
                self._exposed_parts[f] = tri[k][None]
            elif none[k]:
                self._exposed_parts[f] = _NOTHING
            else:
                self._exposed_parts[f] = _SUBTRIANGLES[keep[k]] @ tri[k]

    def _depth_to_union(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance ``(N,)`` from ``points (N, 3)`` (inside, their nearest triangle buried) to the
        union's boundary, and the nearest point ``(N, 3)`` on it. The boundary is every face that
        shares no vertex with a buried one, whole, and of the faces that do (where the curve on
        which two parts meet may run), the exposed sub-triangles.

        The search is local, so the pass costs in proportion to the points it concerns: the
        nearest whole face bounds each point's depth (:meth:`_whole_nearest`); of the faces within
        that bound, each point weighs its own nearest first (:meth:`_nearest_first`), and only the
        faces it weighs are tested for burial or cut."""
        sq, closest = self._whole_nearest(points)
        pairs = self.bvh.within(points, np.sqrt(sq) * (1.0 + 1e-12))   # every face nearer than that bound
        point, face = pairs[:, 0], pairs[:, 1]
        lower, near = mesh_bvh.pairs_nearest(points, point, self.vertices.take(self.faces[face], axis=0))
        self._nearest_first(points, sq, closest, point, face, lower, near)
        return np.sqrt(sq), closest

    def _whole_nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Squared distance ``(N,)`` and nearest point ``(N, 3)`` of the nearest face of each of
        ``points (N, 3)`` that shares no vertex with a buried face: a part of the union's boundary,
        so a bound on the point's depth. Each pass tests the faces around the faces found for
        burial, and a face found near the curve is left out of the next pass."""
        sq, closest = np.empty(len(points)), np.empty((len(points), 3))
        todo = np.arange(len(points))
        while len(todo):
            found_sq, face, found = self.bvh.nearest(points[todo], mask=~self._near_curve)
            if (face < 0).any():
                raise RuntimeError("no exposed triangle found for a point inside the mesh")
            self._classify(self._neighbours(np.unique(face)))
            whole = ~self._near_curve[face]
            sq[todo[whole]], closest[todo[whole]] = found_sq[whole], found[whole]
            todo = todo[~whole]
        return sq, closest

    def _nearest_first(self, points: np.ndarray, sq: np.ndarray, closest: np.ndarray, point: np.ndarray,
                       face: np.ndarray, lower: np.ndarray, near: np.ndarray) -> None:
        """Lower ``sq`` / ``closest`` (per point of ``points``, in place) to the union's boundary
        over the pairs (``point``, ``face``), the whole face ``lower`` (squared m) away at ``near``.
        Each point's faces are taken nearest first, in windows that double (``NEAREST_FIRST_WINDOW``
        faces, then twice as many...), while one is nearer than the point's best: only those are
        tested for burial (with the faces around them) and, where the curve may cross them, cut."""
        order, rank = mesh_bvh.rank_in_groups(point, lower)            # the pairs come grouped by point
        point, face, lower, near = point[order], face[order], lower[order], near[order]
        first, width = 0, NEAREST_FIRST_WINDOW
        while True:
            take = np.flatnonzero((rank >= first) & (rank < first + width) & (lower < sq[point]))
            if not len(take):
                return
            self._classify(self._neighbours(np.unique(face[take])))
            curve = self._near_curve[face[take]]
            whole, cut = take[~curve], take[curve]
            mesh_bvh.keep_nearest(sq, closest, point[whole], lower[whole], near[whole])
            if len(cut):
                faces, which = np.unique(face[cut], return_inverse=True)
                self._cut(faces)
                parts = [self._exposed_parts[f] for f in faces.tolist()]
                sizes = np.array([len(p) for p in parts])
                count = sizes[which]
                if count.sum():
                    offset = (np.cumsum(sizes) - sizes)[which]
                    part = np.repeat(offset - np.cumsum(count) + count, count) + np.arange(count.sum())
                    owner = np.repeat(point[cut], count)
                    part_sq, part_near = mesh_bvh.pairs_nearest(points, owner, np.concatenate(parts)[part])
                    mesh_bvh.keep_nearest(sq, closest, owner, part_sq, part_near)
            first, width = first + width, 2 * width

    def _signed(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ``(N,)`` and the nearest point ``(N, 3)`` of the solid's boundary."""
        sq, face, closest = self.bvh.nearest(p)
        d = np.sqrt(sq)
        inside = self.winding_number(p) > 0.5
        if inside.any():
            self._classify(np.unique(face[inside]))
            redo = np.flatnonzero(inside & (self._state[face] == 2))
            if len(redo):
                d[redo], closest[redo] = self._depth_to_union(p[redo])
        return np.where(inside, -d, d), closest

    def signed_with_closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N,)`` float64 signed distance (negative inside) and ``(N, 3)`` the nearest point of
        the solid's boundary. Points are queried in Morton order (near points one after the
        other, so the tree is walked with fewer cache misses); each point's answer is its own."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        if len(p) < 256:
            return self._signed(p)
        order = morton_order(p)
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


def signed_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, check: bool = True) -> np.ndarray:
    """One-shot :class:`MeshSDF`: ``(N,)`` float64 signed distance of ``points`` (N, 3)."""
    return MeshSDF(vertices, faces, check=check)(points)
