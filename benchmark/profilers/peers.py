"""The mesh-distance engines our exact ground truth is compared with (``bench gt --peers``).

Each peer is a function ``(vertices (V, 3), faces (F, 3), points (N, 3)) -> (N,)`` float64
signed distance (metres, negative inside), timed from the mesh to the answer: every call
builds its acceleration structure anew, as ground truth on a new posed body must. A peer whose
package is missing is skipped with a line (``pip install -e '.[peers]'`` installs them all).

What each peer's sign means: *ray parity* (Open3D, FCPW ``contains``) counts crossings, so a
point inside two overlapping parts (winding number 2) reads as outside; a *pseudonormal*
(libigl, Warp) trusts the nearest triangle's side, which is wrong when that triangle is buried
inside another part; the *fast winding number* (libigl's, over FCPW's closest point) is the
sign we use. Every peer's magnitude is the distance to the nearest triangle, buried or not.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from typing import Callable

import numpy as np

from benchmark.profilers import warp_kernels


@dataclass(frozen=True)
class Peer:
    """A peer engine: ``name``, the PyPI package it needs, how it signs,
    ``run(vertices, faces, points) -> signed distance (N,)``, and whether its magnitude is
    the distance to the nearest triangle (libigl's fast-winding ``signed_distance`` multiplies it
    by 1 - 2w, which is not the distance where w is not exactly 0 or 1)."""

    name: str
    package: str
    sign: str
    run: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    nearest_magnitude: bool = True


def _trimesh(vertices, faces, points):
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return -np.asarray(trimesh.proximity.signed_distance(mesh, points), np.float64)   # trimesh: positive inside


def _igl(sign_type):
    def run(vertices, faces, points):
        import igl

        s, _, _, _ = igl.signed_distance(np.ascontiguousarray(points, np.float64), np.ascontiguousarray(vertices, np.float64),
                                         np.ascontiguousarray(faces, np.int64), sign_type=getattr(igl, sign_type))
        return s
    return run


def _open3d(vertices, faces, points):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32)))
    return scene.compute_signed_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy().astype(np.float64)


def _fcpw_scene(vertices, faces):
    import fcpw

    scene = fcpw.scene_3D()
    scene.set_object_count(1)
    scene.set_object_vertices(np.asfortranarray(vertices, np.float32), 0)
    scene.set_object_triangles(np.asfortranarray(faces, np.int32), 0)
    scene.build(fcpw.aggregate_type.bvh_surface_area, True)
    return scene


def _fcpw_unsigned(scene, points):
    import fcpw

    interactions = fcpw.interaction_3D_list()
    scene.find_closest_points(np.asfortranarray(points, np.float32), np.full(len(points), np.inf, np.float32), interactions)
    return np.array([i.d for i in interactions], np.float64)


def _fcpw_winding(vertices, faces, points):
    import igl

    unsigned = _fcpw_unsigned(_fcpw_scene(vertices, faces), points)
    fwn = igl.FastWindingNumberBVH()
    fwn.init(np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int64), 2)
    w = fwn.winding_number(np.ascontiguousarray(points, np.float64), 2.0)
    return np.where(w > 0.5, -unsigned, unsigned)


def _fcpw_contains(vertices, faces, points):
    import fcpw

    scene = _fcpw_scene(vertices, faces)
    unsigned = _fcpw_unsigned(scene, points)
    # fcpw 1.2.0's numpy overload of contains never writes its result: the list form does.
    query = fcpw.float_3D_list()
    for p in np.asarray(points, np.float32):
        query.append(p)
    inside = fcpw.uint32_list()
    scene.contains(query, inside)
    return np.where(np.array(list(inside), bool), -unsigned, unsigned)


def _warp(vertices, faces, points):
    return warp_kernels.signed_distance_pseudonormal(vertices, faces, points)


PEERS: tuple[Peer, ...] = (
    Peer("trimesh", "trimesh", "ray tests (contains)", _trimesh),
    Peer("libigl pseudonormal", "libigl", "pseudonormal", _igl("SIGNED_DISTANCE_TYPE_PSEUDONORMAL")),
    Peer("libigl fast winding", "libigl", "fast winding number", _igl("SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER"),
         nearest_magnitude=False),
    Peer("open3d RaycastingScene", "open3d", "ray parity", _open3d),
    Peer("fcpw + libigl fwn", "fcpw", "fast winding number", _fcpw_winding),
    Peer("fcpw contains", "fcpw", "ray parity", _fcpw_contains),
    Peer("warp mesh_query_point", "warp", "pseudonormal", _warp),
)


def available(peer: Peer) -> bool:
    """Whether ``peer``'s package imports here."""
    return importlib.util.find_spec(peer.package if peer.package != "libigl" else "igl") is not None
