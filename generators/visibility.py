"""Which part of the body a profile's cameras see in a frame: a query counts as *observed* when
the nearest point of the body's surface (the union's boundary, :mod:`generators.ground_truth`)
is in some camera's view and range and on a clear line of sight from it (from both origins of
a stereo camera), and as *occluded* otherwise, as the person's back is to a single camera.
Metres, world frame."""

from __future__ import annotations

import numpy as np

from core.types import Camera
from generators.ground_truth import MeshSDF

LINE_OF_SIGHT_CLEARANCE_M = 2e-3   # the body may touch the sight line this near its end: the target's own surface


def in_view(points: np.ndarray, camera: Camera) -> np.ndarray:
    """``(N,)`` bool: ``points (N, 3)`` project into ``camera``'s image within its depth range."""
    local = (np.asarray(points, np.float64) - camera.pose[:3, 3]) @ camera.pose[:3, :3]
    z = local[:, 2]
    m = camera.model
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = m.fx * local[:, 0] / z + m.cx, m.fy * local[:, 1] / z + m.cy
    return (z > m.z_min) & (z < m.z_max) & (u >= 0) & (u < m.width) & (v >= 0) & (v < m.height)


def origins(camera: Camera) -> list[np.ndarray]:
    """The ray origins a point must be seen from: the centre, and for a stereo camera the second
    origin ``baseline`` metres along its x axis."""
    centre = np.asarray(camera.pose[:3, 3], np.float64)
    if camera.model.kind == "stereo":
        return [centre, centre + camera.model.baseline * np.asarray(camera.pose[:3, 0], np.float64)]
    return [centre]


def surface_seen(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, cameras: tuple[Camera, ...]) -> np.ndarray:
    """``(N,)`` bool: the body surface nearest to each of ``points (N, 3)`` is seen by some camera
    of ``cameras`` (in its view and range, the body clear of every sight line to it up to
    :data:`LINE_OF_SIGHT_CLEARANCE_M` before it)."""
    sdf = MeshSDF(vertices, faces, check=False)
    _, nearest = sdf.signed_with_closest(points)
    seen = np.zeros(len(nearest), bool)
    for camera in cameras:
        look = np.flatnonzero(in_view(nearest, camera) & ~seen)
        clear = np.ones(len(look), bool)
        for origin in origins(camera):
            clear &= ~sdf.bvh.blocked(origin, nearest[look], LINE_OF_SIGHT_CLEARANCE_M)
        seen[look[clear]] = True
    return seen
