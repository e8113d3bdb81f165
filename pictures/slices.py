"""SDF slices: a plane through the body sampled on a grid, and its zero level set.

The planes are those of anatomy, through the pelvis (keypoint 0) of a body standing on z = 0:

* ``frontal``: the person's left (image right, as seen from the front) and up;
* ``sagittal``: the person's forward (image right, as seen from their right) and up.

The body frame comes from the keypoints: ``left`` is the right hip -> left hip direction
(keypoints 2 -> 1) made horizontal, ``forward = left x up``. Everything is world frame,
metres, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PLANES = ("frontal", "sagittal")
UP = np.array([0.0, 0.0, 1.0])


def body_axes(keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(left, forward)`` unit horizontal directions of the body, from its ``(32, 3)`` keypoints."""
    left = keypoints[1].astype(np.float64) - keypoints[2]
    left[2] = 0.0
    left /= np.linalg.norm(left)
    return left, np.cross(left, UP)


@dataclass(frozen=True)
class SlicePlane:
    """A grid on a plane: point ``(i, j)`` is ``origin + u[j] * u_axis + v[i] * v_axis``.

    ``name`` (one of :data:`PLANES`), ``origin (3,)``, ``u_axis``, ``v_axis``, ``normal`` (unit,
    ``(3,)``; ``normal = u_axis x v_axis``, towards the viewer), ``u (W,)``, ``v (H,)`` metres.
    """

    name: str
    origin: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    u: np.ndarray
    v: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.u_axis, self.v_axis)

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.v), len(self.u)

    def points(self) -> np.ndarray:
        """``(H * W, 3)`` float64 grid points, row by row (v, then u)."""
        uu, vv = np.meshgrid(self.u, self.v)
        return self.origin + uu.reshape(-1, 1) * self.u_axis + vv.reshape(-1, 1) * self.v_axis

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u, v, off)`` of world ``points (N, 3)``: in-plane coordinates and signed distance
        off the plane (metres)."""
        d = np.asarray(points, np.float64) - self.origin
        return d @ self.u_axis, d @ self.v_axis, d @ self.normal

    def lift(self, uv: np.ndarray) -> np.ndarray:
        """World points ``(N, 3)`` of in-plane coordinates ``uv (N, 2)``."""
        return self.origin + uv[:, :1] * self.u_axis + uv[:, 1:2] * self.v_axis


def slice_plane(name: str, keypoints: np.ndarray, vertices: np.ndarray, spacing: float = 0.005,
                margin: float = 0.15) -> SlicePlane:
    """The ``name`` plane through the pelvis, its grid ``spacing`` apart, covering the body's
    extent in the plane (``vertices (V, 3)``) grown by ``margin`` metres."""
    if name not in PLANES:
        raise ValueError(f"plane {name!r}: one of {', '.join(PLANES)}")
    left, forward = body_axes(keypoints)
    u_axis = left if name == "frontal" else forward
    origin = keypoints[0].astype(np.float64)
    d = vertices.astype(np.float64) - origin
    along, up = d @ u_axis, d @ UP
    u = np.arange(along.min() - margin, along.max() + margin + spacing / 2, spacing)
    v = np.arange(up.min() - margin, up.max() + margin + spacing / 2, spacing)
    return SlicePlane(name, origin, u_axis, UP.copy(), u, v)


def zero_contours(plane: SlicePlane, sdf: np.ndarray) -> list[np.ndarray]:
    """The zero level set of ``sdf (H, W)`` sampled on ``plane``: world polylines ``(N, 3)``,
    linear between grid points (marching squares, contourpy)."""
    import contourpy

    lines = contourpy.contour_generator(plane.u, plane.v, sdf, line_type="Separate").lines(0.0)
    return [plane.lift(np.asarray(line, np.float64)) for line in lines if len(line) > 1]
