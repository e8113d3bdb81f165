"""One depth camera's view of a mesh: ray casting, then the sensor's noise model.

Pure functions of (mesh, camera, pose, rng). Rays are cast only through the pixels that can
see the person: the image cells (4 x 4 px) covered by some triangle's projected bounding box,
a conservative mask. A pixel's measurement follows ``docs/SENSORS.md``: incidence dropout,
invalid pixels at depth jumps (a share of them flying points between the two surfaces, ToF
only), axial and lateral noise, a systematic offset per camera and sequence (ToF), 1 mm
quantisation, and the camera's range; an active-stereo pixel also needs a clear line of sight
to the second ray origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.types import CameraModel
from generators.sensors.profiles import (DEPTH_STEP_M, EDGE_JUMP_M, FLYING_FRACTION, TOF_OFFSET_BASE_M,
                                         TOF_OFFSET_PER_M, dropout_probability, lateral_sigma_px, stereo_sigma_z,
                                         tof_sigma_z)

CELL_PX = 4
STEREO_VISIBILITY_TOLERANCE_M = 0.002


class RayCaster:
    """First-hit ray casting on one triangle mesh (trimesh + embreex, Embree 4 robust mode).

    Hit distances are recomputed in float64 from the hit triangle's plane, so they do not carry
    Embree's single precision."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces)
        self.triangles = self.vertices[self.faces]
        cross = np.cross(self.triangles[:, 1] - self.triangles[:, 0], self.triangles[:, 2] - self.triangles[:, 0])
        self.normals = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-20)[:, None]
        self._intersector = RayMeshIntersector(trimesh.Trimesh(vertices, faces, process=False))

    def first_hit(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face index ``(N,)`` (-1: miss) and distance ``(N,)`` m (inf: miss) of the first hit of
        each ray ``origins (N, 3)`` + t ``directions (N, 3)`` (unit vectors)."""
        origins = np.ascontiguousarray(np.broadcast_to(origins, directions.shape), np.float64)
        face = np.asarray(self._intersector.intersects_first(origins, directions), np.int64)
        t = np.full(len(face), np.inf)
        hit = face >= 0
        n = self.normals[face[hit]]
        t[hit] = np.einsum("nd,nd->n", n, self.triangles[face[hit], 0] - origins[hit]) / \
            np.einsum("nd,nd->n", n, directions[hit])
        return face, t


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


def candidate_cells(triangles_uv: np.ndarray, camera: CameraModel) -> np.ndarray:
    """``(rows, cols)`` bool: the 4 x 4 px image cells that some triangle's projected bounding
    box touches (``triangles_uv (F, 3, 2)`` pixel coordinates); no other pixel can see the mesh."""
    rows, cols = -(-camera.height // CELL_PX), -(-camera.width // CELL_PX)
    lo = np.floor(triangles_uv.min(axis=1) / CELL_PX).astype(np.int64)
    hi = np.floor(triangles_uv.max(axis=1) / CELL_PX).astype(np.int64)
    inside = (hi[:, 0] >= 0) & (lo[:, 0] < cols) & (hi[:, 1] >= 0) & (lo[:, 1] < rows)
    lo, hi = lo[inside], hi[inside]
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [cols - 1, rows - 1])
    mask = np.zeros((rows, cols), bool)
    span = hi - lo
    for du in range(int(span[:, 0].max(initial=-1)) + 1):
        for dv in range(int(span[:, 1].max(initial=-1)) + 1):
            ok = (span[:, 0] >= du) & (span[:, 1] >= dv)
            mask[lo[ok, 1] + dv, lo[ok, 0] + du] = True
    return mask


def _rays(camera: CameraModel, pose: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit world directions ``(N, 3)`` through pixel coordinates ``u, v`` and their length
    factor ``(N,)`` (distance along the ray per metre of depth)."""
    local = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=1)
    norm = np.linalg.norm(local, axis=1)
    return (local / norm[:, None]) @ pose[:3, :3].T, norm


def _background_depth(camera: CameraModel, pose: np.ndarray, directions: np.ndarray, per_depth: np.ndarray) -> np.ndarray:
    """Depth (m) of what lies behind the person along each ray: the floor z = 0, else the far end of the range."""
    down = directions[:, 2] < -1e-9
    t_floor = np.where(down, -pose[2, 3] / np.where(down, directions[:, 2], -1.0), np.inf)
    return np.minimum(t_floor / per_depth, camera.z_max)


def _jumps(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel of ``depth (h, w)``: the largest depth difference to its 8 neighbours and the
    largest neighbouring depth (the image border counts as the pixel itself)."""
    padded = np.pad(depth, 1, mode="edge")
    h, w = depth.shape
    neighbours = np.stack([padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                           for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx])
    return np.abs(neighbours - depth).max(axis=0), neighbours.max(axis=0)


def depth_view(caster: RayCaster, camera: CameraModel, pose: np.ndarray, rng: np.random.Generator,
               offset_draw: float = 0.0) -> DepthView:
    """Simulate one depth frame of the mesh in ``caster`` seen by ``camera`` at ``pose``.

    ``offset_draw`` in [-1, 1] scales the ToF systematic offset (11 mm + 0.1 % of z), drawn once
    per camera and sequence by the caller. Draws from ``rng`` in a fixed order, so the view is a
    pure function of its inputs.
    """
    u, v, z = project(caster.vertices, pose, camera)
    in_front = (z[caster.faces] > 1e-3).all(axis=1)
    cells = candidate_cells(np.stack([u, v], axis=1)[caster.faces][in_front], camera)
    if not cells.any():
        return DepthView(np.empty((0, 3)), np.empty((0, 2), np.int64), np.empty((0, 3)), 0, 0)
    rows, cols = np.nonzero(cells)
    r0, r1 = max(rows.min() * CELL_PX - 1, 0), min((rows.max() + 1) * CELL_PX + 1, camera.height)
    c0, c1 = max(cols.min() * CELL_PX - 1, 0), min((cols.max() + 1) * CELL_PX + 1, camera.width)
    pv, pu = np.mgrid[r0:r1, c0:c1]
    pu, pv = pu.ravel() + 0.5, pv.ravel() + 0.5
    directions, per_depth = _rays(camera, pose, pu, pv)
    depth = _background_depth(camera, pose, directions, per_depth)
    cast = cells[(pv // CELL_PX).astype(np.int64), (pu // CELL_PX).astype(np.int64)]
    cast_face, cast_t = caster.first_hit(pose[:3, 3], directions[cast])
    face = np.full(len(pu), -1, np.int64)
    face[cast] = cast_face
    hit_t = np.full(len(pu), np.inf)
    hit_t[cast] = cast_t
    hit = face >= 0
    depth[hit] = hit_t[hit] / per_depth[hit]
    jump, far = _jumps(depth.reshape(r1 - r0, c1 - c0))
    jump, far = jump.ravel()[hit], far.ravel()[hit]

    idx = np.flatnonzero(hit)
    z_true = depth[idx]
    surface = pose[:3, 3] + directions[idx] * hit_t[idx, None]
    cos_inc = np.abs(np.einsum("nd,nd->n", caster.normals[face[idx]], directions[idx]))
    theta = np.arccos(np.clip(cos_inc, 0.0, 1.0))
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
    mu, mv = pu[idx] + lateral * noise_u, pv[idx] + lateral * noise_v
    z = np.round(z / DEPTH_STEP_M) * DEPTH_STEP_M
    valid = ((~dropped & ~edge) | flying) & (z >= camera.z_min) & (z <= camera.z_max)
    if camera.kind == "stereo":
        valid &= _seen_from_second_origin(caster, camera, pose, surface, valid)
    local = np.stack([(mu - camera.cx) / camera.fx * z, (mv - camera.cy) / camera.fy * z, z], axis=1)[valid]
    points = local @ pose[:3, :3].T + pose[:3, 3]
    pixels = np.stack([r0 + idx // (c1 - c0), c0 + idx % (c1 - c0)], axis=1)[valid]
    return DepthView(points=points, pixels=pixels, surface=surface, hit_pixels=n, valid_pixels=int(valid.sum()))


def _seen_from_second_origin(caster: RayCaster, camera: CameraModel, pose: np.ndarray, surface: np.ndarray,
                             candidates: np.ndarray) -> np.ndarray:
    """Whether each surface point (among ``candidates``) has a clear line of sight to the stereo
    pair's second ray origin, ``baseline`` metres along the camera's x axis."""
    origin = pose[:3, 3] + camera.baseline * pose[:3, 0]
    seen = np.zeros(len(surface), bool)
    idx = np.flatnonzero(candidates)
    if len(idx):
        offset = surface[idx] - origin
        distance = np.linalg.norm(offset, axis=1)
        _, t = caster.first_hit(origin, offset / distance[:, None])
        seen[idx] = t >= distance - STEREO_VISIBILITY_TOLERANCE_M
    return seen
