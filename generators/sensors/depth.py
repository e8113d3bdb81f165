"""One depth camera's view of a mesh: the first hit of every pixel's ray, then the sensor's noise model.

Pure functions of (mesh, camera, pose, rng). The first hits come from rasterising the mesh
over the pixel centres of the window that can see the person (the image cells, 4 x 4 px,
covered by some triangle's projected bounding box, and a pixel around them): per pixel, the
face whose projection covers its centre nearest along its ray, which is the face a ray cast
through that centre meets first. A pixel's measurement follows ``docs/SENSORS.md``: incidence dropout,
invalid pixels at depth jumps (a share of them flying points between the two surfaces, ToF
only), axial and lateral noise, a systematic offset per camera and sequence (ToF), 1 mm
quantisation, and the camera's range; an active-stereo pixel also needs a clear line of sight
to the second ray origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from core.types import CameraModel
from generators.mesh_bvh import TriangleBVH, unit_normals
from generators.raster import rasterize
from generators.sensors.profiles import (DEPTH_STEP_M, EDGE_JUMP_M, FLYING_FRACTION, TOF_OFFSET_BASE_M,
                                         TOF_OFFSET_PER_M, dropout_probability, lateral_sigma_px, stereo_sigma_z,
                                         tof_sigma_z)

CELL_PX = 4
STEREO_VISIBILITY_TOLERANCE_M = 0.002


class RayCaster:
    """First hits on one triangle mesh: of a camera's pixel rays by rasterising the triangles (a
    z-buffer over the pixel centres: the face a pixel's ray meets first), of any other rays
    through the mesh's tree (:class:`generators.mesh_bvh.TriangleBVH`). Hit distances come from
    the hit triangle's plane, in float64.

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)``.
        bvh: the mesh's tree, when the caller has it (ground truth builds one per sample).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, bvh: TriangleBVH | None = None) -> None:
        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.ascontiguousarray(faces, np.int64)
        self.triangles = self.vertices.take(self.faces, axis=0)
        self.normals = unit_normals(self.triangles)
        self.first_vertices = np.ascontiguousarray(self.triangles[:, 0])
        self._bvh = bvh

    @property
    def bvh(self) -> TriangleBVH:
        if self._bvh is None:
            self._bvh = TriangleBVH(self.triangles)
        return self._bvh

    def _plane_t(self, face: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        n = self.normals[face]
        return np.einsum("nd,nd->n", n, self.triangles[face, 0] - origins) / np.einsum("nd,nd->n", n, directions)

    def first_hit(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face index ``(N,)`` (-1: miss) and distance ``(N,)`` m (inf: miss) of the first hit of
        each ray ``origins (N, 3)`` + t ``directions (N, 3)`` (unit vectors)."""
        origins = np.ascontiguousarray(np.broadcast_to(origins, directions.shape), np.float64)
        face, _ = self.bvh.first_hit(origins, directions)
        t = np.full(len(face), np.inf)
        hit = face >= 0
        t[hit] = self._plane_t(face[hit], origins[hit], directions[hit])
        return face, t

    def pixel_hits(self, u: np.ndarray, v: np.ndarray, in_front: np.ndarray, window: tuple[int, int, int, int],
                   origin: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face ``(P,)`` (-1: miss) and distance ``(P,)`` (inf: miss) of the first hit of the ray
        through the centre of each pixel of ``window`` (rows r0:r1, columns c0:c1, row-major;
        ``directions (P, 3)`` unit), from the vertices' pixel coordinates ``u, v (V,)`` and the
        faces ``in_front (F,)`` of the camera at ``origin``."""
        return rasterize(np.ascontiguousarray(u), np.ascontiguousarray(v), self.faces, np.ascontiguousarray(in_front),
                          *window, np.ascontiguousarray(origin, np.float64), np.ascontiguousarray(directions),
                          self.first_vertices, self.normals)


@dataclass(frozen=True)
class DepthView:
    """What one camera measured: ``points (M, 3)`` world metres (valid pixels, flying points
    included), ``pixels (M, 2)`` int the (row, column) of the pixel each point was measured in,
    ``surface (H, 3)`` the true surface points of every pixel whose ray hit the body (before any
    loss: what the camera has in view), and the pixel counts."""

    points: np.ndarray
    pixels: np.ndarray
    surface: np.ndarray
    hit_pixels: int
    valid_pixels: int


def project(points: np.ndarray, pose: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates ``u, v`` (continuous: pixel i covers [i, i + 1)) and depth ``z`` (m) of
    world ``points (N, 3)`` in the camera at ``pose`` (world-from-camera)."""
    local = (np.asarray(points, np.float64) - pose[:3, 3]) @ pose[:3, :3]
    z = local[:, 2]
    safe = np.where(z > 1e-6, z, 1e-6)
    return camera.fx * local[:, 0] / safe + camera.cx, camera.fy * local[:, 1] / safe + camera.cy, z


@nb.njit(cache=True)
def _view_window(u, v, z, faces, cell, rows, cols, height, width):
    """:func:`view_window` in one pass: the faces in front of the camera and the window."""
    in_front = np.zeros(len(faces), np.bool_)
    r_lo, r_hi, c_lo, c_hi = rows, -1, cols, -1
    for f in range(len(faces)):
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        if not (z[i] > 1e-3 and z[j] > 1e-3 and z[k] > 1e-3):
            continue
        in_front[f] = True
        lo_c = int(np.floor(min(u[i], u[j], u[k]) / cell))
        hi_c = int(np.floor(max(u[i], u[j], u[k]) / cell))
        lo_r = int(np.floor(min(v[i], v[j], v[k]) / cell))
        hi_r = int(np.floor(max(v[i], v[j], v[k]) / cell))
        if hi_c < 0 or lo_c >= cols or hi_r < 0 or lo_r >= rows:
            continue
        c_lo, c_hi = min(c_lo, max(lo_c, 0)), max(c_hi, min(hi_c, cols - 1))
        r_lo, r_hi = min(r_lo, max(lo_r, 0)), max(r_hi, min(hi_r, rows - 1))
    if r_hi < 0:
        return in_front, -1, -1, -1, -1
    return (in_front, max(r_lo * cell - 1, 0), min((r_hi + 1) * cell + 1, height),
            max(c_lo * cell - 1, 0), min((c_hi + 1) * cell + 1, width))


def view_window(u: np.ndarray, v: np.ndarray, z: np.ndarray, faces: np.ndarray,
                camera: CameraModel) -> tuple[np.ndarray, tuple[int, int, int, int] | None]:
    """The faces in front of the camera (every vertex more than 1 mm ahead, ``(F,)``), and the
    rows ``r0:r1`` and columns ``c0:c1`` of the pixels that can see them: the 4 x 4 px cells that
    some such face's projected bounding box touches (``u, v, z (V,)``: the vertices' pixel
    coordinates and depth), and one pixel around them; None when no face is in view."""
    rows, cols = -(-camera.height // CELL_PX), -(-camera.width // CELL_PX)
    in_front, *window = _view_window(np.ascontiguousarray(u), np.ascontiguousarray(v), np.ascontiguousarray(z),
                                     faces, CELL_PX, rows, cols, camera.height, camera.width)
    return in_front, (tuple(window) if window[0] >= 0 else None)


@nb.njit(cache=True, error_model="numpy")
def _window_rays(r0, r1, c0, c1, fx, fy, cx, cy, z_max, pose):
    """Per pixel of the window (row-major): the unit world direction ``(P, 3)`` of the ray
    through its centre, that ray's length per metre of depth ``(P,)``, and the depth ``(P,)`` of
    what lies behind the person along it: the floor z = 0, else the far end of the range. A row
    at a time, in straight loops that vectorise (``error_model="numpy"``: a division by zero is
    inf, and the ray that makes it takes ``z_max``)."""
    w = c1 - c0
    n = (r1 - r0) * w
    directions = np.empty((n, 3))
    per_depth = np.empty(n)
    background = np.empty(n)
    xs = np.empty(w)
    for i in range(w):
        xs[i] = (c0 + i + 0.5 - cx) / fx
    dx, dy, dz = np.empty(w), np.empty(w), np.empty(w)
    for r in range(r0, r1):
        y = (r + 0.5 - cy) / fy
        p = (r - r0) * w
        for i in range(w):
            x = xs[i]
            norm = np.sqrt(x * x + y * y + 1.0)
            lx, ly, lz = x / norm, y / norm, 1.0 / norm
            dx[i] = pose[0, 0] * lx + pose[0, 1] * ly + pose[0, 2] * lz
            dy[i] = pose[1, 0] * lx + pose[1, 1] * ly + pose[1, 2] * lz
            dz[i] = pose[2, 0] * lx + pose[2, 1] * ly + pose[2, 2] * lz
            per_depth[p + i] = norm
            floor = min(-pose[2, 3] / dz[i] / norm, z_max)
            background[p + i] = floor if dz[i] < -1e-9 else z_max
        for i in range(w):
            directions[p + i, 0], directions[p + i, 1], directions[p + i, 2] = dx[i], dy[i], dz[i]
    return directions, per_depth, background


@nb.njit(cache=True)
def _hits(idx, r0, c0, width, origin, directions, hit_t, face, normals):
    """Per hit pixel (``idx`` into the window, row-major, ``width`` columns from ``(r0, c0)``):
    its row and column, the surface point ``origin + t d`` its ray hit, and the incidence (rad)
    between the ray and the hit face's normal."""
    n = len(idx)
    rows = np.empty(n, np.int64)
    cols = np.empty(n, np.int64)
    surface = np.empty((n, 3))
    theta = np.empty(n)
    for i in range(n):
        p = idx[i]
        rows[i], cols[i] = r0 + p // width, c0 + p % width
        f = face[p]
        cos = 0.0
        for k in range(3):
            surface[i, k] = origin[k] + directions[p, k] * hit_t[p]
            cos += normals[f, k] * directions[p, k]
        theta[i] = np.arccos(min(max(abs(cos), 0.0), 1.0))
    return rows, cols, surface, theta


@nb.njit(cache=True)
def _unproject(mu, mv, z, valid, rows, cols, fx, fy, cx, cy, pose):
    """World points ``(M, 3)`` of the valid measurements (pixel coordinates ``mu, mv``, depth
    ``z``) and the ``(row, column)`` ``(M, 2)`` each was measured in."""
    m = int(valid.sum())
    points = np.empty((m, 3))
    pixels = np.empty((m, 2), np.int64)
    j = 0
    for i in range(len(z)):
        if not valid[i]:
            continue
        local = ((mu[i] - cx) / fx * z[i], (mv[i] - cy) / fy * z[i], z[i])
        for k in range(3):
            points[j, k] = local[0] * pose[k, 0] + local[1] * pose[k, 1] + local[2] * pose[k, 2] + pose[k, 3]
        pixels[j, 0], pixels[j, 1] = rows[i], cols[i]
        j += 1
    return points, pixels


@nb.njit(inline="always")
def _clamped_jump(depth, r, c):
    """:func:`_jumps` of one pixel, its neighbours clamped to the image (the border)."""
    h, w = depth.shape
    d = depth[r, c]
    best_jump, best_far = 0.0, -np.inf
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr != 0 or dc != 0:
                n = depth[min(max(r + dr, 0), h - 1), min(max(c + dc, 0), w - 1)]
                best_jump, best_far = max(best_jump, abs(n - d)), max(best_far, n)
    return best_jump, best_far


@nb.njit(cache=True)
def _jumps(depth):
    """Per pixel of ``depth (h, w)``: the largest depth difference to its 8 neighbours and the
    largest neighbouring depth (the image border counts as the pixel itself). Inner pixels
    take their 8 neighbours in a straight loop along the row, which vectorises; the border
    clamps (:func:`_clamped_jump`)."""
    h, w = depth.shape
    jump = np.empty((h, w))
    far = np.empty((h, w))
    for r in range(h):
        if 0 < r < h - 1:
            up, mid, down = depth[r - 1], depth[r], depth[r + 1]
            for c in range(1, w - 1):
                d = mid[c]
                j = max(max(max(abs(up[c - 1] - d), abs(up[c] - d)), max(abs(up[c + 1] - d), abs(mid[c - 1] - d))),
                        max(max(abs(mid[c + 1] - d), abs(down[c - 1] - d)), max(abs(down[c] - d), abs(down[c + 1] - d))))
                f = max(max(max(up[c - 1], up[c]), max(up[c + 1], mid[c - 1])),
                        max(max(mid[c + 1], down[c - 1]), max(down[c], down[c + 1])))
                jump[r, c], far[r, c] = max(j, 0.0), f
            for c in (0, w - 1):
                jump[r, c], far[r, c] = _clamped_jump(depth, r, c)
        else:
            for c in range(w):
                jump[r, c], far[r, c] = _clamped_jump(depth, r, c)
    return jump, far


def depth_view(caster: RayCaster, camera: CameraModel, pose: np.ndarray, rng: np.random.Generator,
               offset_draw: float = 0.0) -> DepthView:
    """Simulate one depth frame of the mesh in ``caster`` seen by ``camera`` at ``pose``.

    ``offset_draw`` in [-1, 1] scales the ToF systematic offset (11 mm + 0.1 % of z), drawn once
    per camera and sequence by the caller. Draws from ``rng`` in a fixed order, so the view is a
    pure function of its inputs.
    """
    u, v, z = project(caster.vertices, pose, camera)
    in_front, window = view_window(u, v, z, caster.faces, camera)
    if window is None:
        return DepthView(np.empty((0, 3)), np.empty((0, 2), np.int64), np.empty((0, 3)), 0, 0)
    r0, r1, c0, c1 = window
    directions, per_depth, depth = _window_rays(r0, r1, c0, c1, camera.fx, camera.fy, camera.cx, camera.cy,
                                                camera.z_max, np.ascontiguousarray(pose, np.float64))
    face, hit_t = caster.pixel_hits(u, v, in_front, window, pose[:3, 3], directions)
    idx = np.flatnonzero(face >= 0)
    z_true = hit_t[idx] / per_depth[idx]
    depth[idx] = z_true
    jump, far = _jumps(depth.reshape(r1 - r0, c1 - c0))
    jump, far = jump.ravel()[idx], far.ravel()[idx]

    rows, cols, surface, theta = _hits(idx, r0, c0, c1 - c0, np.ascontiguousarray(pose[:3, 3]), directions, hit_t, face,
                                       caster.normals)
    n = len(idx)
    dropped = rng.random(n) < dropout_probability(theta)
    edge = jump > EDGE_JUMP_M
    flying = edge & (rng.random(n) < (FLYING_FRACTION if camera.kind == "tof" else 0.0))
    noise_z, noise_u, noise_v = rng.standard_normal((3, n))
    fly_at = rng.random(n)
    if camera.kind == "tof":
        sigma = tof_sigma_z(z_true, theta)
        offset = offset_draw * (TOF_OFFSET_BASE_M + TOF_OFFSET_PER_M * z_true)
    else:
        sigma = stereo_sigma_z(z_true, camera)
        offset = 0.0
    z = z_true + sigma * noise_z + offset
    z = np.where(flying, z_true + fly_at * (far - z_true), z)
    lateral = lateral_sigma_px(theta)
    mu, mv = cols + 0.5 + lateral * noise_u, rows + 0.5 + lateral * noise_v
    z = np.round(z / DEPTH_STEP_M) * DEPTH_STEP_M
    valid = ((~dropped & ~edge) | flying) & (z >= camera.z_min) & (z <= camera.z_max)
    if camera.kind == "stereo":
        valid &= _seen_from_second_origin(caster, camera, pose, surface, valid)
    points, pixels = _unproject(mu, mv, z, valid, rows, cols, camera.fx, camera.fy, camera.cx, camera.cy,
                                np.ascontiguousarray(pose, np.float64))
    return DepthView(points=points, pixels=pixels, surface=surface, hit_pixels=n, valid_pixels=int(valid.sum()))


def _seen_from_second_origin(caster: RayCaster, camera: CameraModel, pose: np.ndarray, surface: np.ndarray,
                             candidates: np.ndarray) -> np.ndarray:
    """Whether each surface point (among ``candidates``) has a clear line of sight to the stereo
    pair's second ray origin, ``baseline`` metres along the camera's x axis."""
    origin = pose[:3, 3] + camera.baseline * pose[:3, 0]
    seen = np.zeros(len(surface), bool)
    idx = np.flatnonzero(candidates)
    if len(idx):
        seen[idx] = ~caster.bvh.blocked(origin, surface[idx], STEREO_VISIBILITY_TOLERANCE_M)
    return seen
