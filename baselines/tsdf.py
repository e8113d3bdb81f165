"""``tsdf-fusion``: the baseline robot stacks run. Projective TSDF fusion of the depth stream
with a decaying weight, then a Euclidean signed distance field (ESDF) of the fused map, queried
trilinearly: what voxblox and nvblox do (sensor track; depth only, no keypoints).

The map is a dense voxel grid, fixed in the world at a take's first frame (that frame's points'
box grown by :data:`MAP_MARGIN_M`, the floor included). Each ``update``:

1. per camera, a coarse depth map of the observed points (the nearest depth per ``cell_px``
   pixel cell, :func:`baselines.camera_kernels.depth_cells`): the profile's points are a
   sample of the camera's valid pixels, so a cell stands for the pixels around it;
2. the projective update (:func:`baselines.tsdf_kernels.integrate`) of every voxel in the box
   of the observed points and of the voxels still inside, grown by the truncation: the
   projective distance clipped to ``+-truncation_m``; empty cells are free space; weights
   halve every ``half_life_s`` and are capped at ``max_weight``, so the map clears what the
   cameras see empty within a few frames and forgets, within about
   ``half_life_s * log2(2 max_weight)``, what they no longer see;
3. the ESDF: the voxels inside (negative TSDF, weight at least :data:`MIN_WEIGHT`), and the
   exact Euclidean distance transform (:func:`baselines.tsdf_kernels.squared_distances`) of
   them, in their box grown by :data:`ESDF_MARGIN_M`, and of the rest, within their box; the value at a voxel centre is the distance to the nearest centre
   across the boundary less half a voxel (negative inside).

``query`` interpolates that grid trilinearly; beyond it, the distance to the inside voxels'
box (a lower bound of the field, at least the margin). Unobserved space counts as free, as in
the stacks: the inside of the body deeper than the truncation behind the seen surface reads
as outside, and the side no camera has seen is missing. ``prepare`` is a map of one frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.base import SDFMethod
from baselines.camera_kernels import depth_cells
from baselines.tsdf_kernels import integrate, occupied, squared_distances
from core.types import Observation

MAP_MARGIN_M = 1.0       # the map's box: the first frame's points' box grown by this (m)
ESDF_MARGIN_M = 0.3      # the ESDF's box: the inside voxels' box grown by this (m)
MIN_WEIGHT = 0.5         # a voxel counts once its decayed weight reaches this (one fresh observation: 1)
NOTHING_SEEN_M = 2.0     # the field where the map holds no inside voxel (m)
_F = np.float32


@dataclass(frozen=True)
class ESDF:
    """What ``query`` reads (metres, world): ``values (X, Y, Z)`` the signed distance at the voxel
    centres ``origin + (index + 0.5) * voxel``, and the box ``inside_lo..inside_hi`` of the inside
    voxels (``None`` when there is none)."""

    origin: np.ndarray
    voxel: float
    values: np.ndarray | None
    inside_lo: np.ndarray | None
    inside_hi: np.ndarray | None


@dataclass
class VoxelMap:
    """The fused map of a take: ``tsdf``, ``weight`` (float32) and ``stamp`` (float64 s) grids of
    voxels ``voxel`` metres from ``origin``, and the index box of the voxels inside at the last
    update (``first > last`` when none is)."""

    origin: np.ndarray
    voxel: float
    tsdf: np.ndarray
    weight: np.ndarray
    stamp: np.ndarray
    first: np.ndarray
    last: np.ndarray

    @classmethod
    def around(cls, points: np.ndarray, voxel: float, truncation: float) -> "VoxelMap":
        """An empty map over ``points (N, 3)``'s box grown by :data:`MAP_MARGIN_M`, down to the floor."""
        lo = points.min(0) - MAP_MARGIN_M
        hi = points.max(0) + MAP_MARGIN_M
        lo[2] = min(lo[2] + MAP_MARGIN_M, 0.0) - 2 * voxel
        origin = (np.floor(lo / voxel) * voxel).astype(_F)
        shape = tuple(int(n) for n in np.ceil((hi - origin) / voxel))
        return cls(origin, voxel, np.full(shape, truncation, _F), np.zeros(shape, _F), np.zeros(shape),
                   np.zeros(3, np.int64), np.full(3, -1, np.int64))

    def index_box(self, lo_m: np.ndarray, hi_m: np.ndarray, grow: int) -> tuple[np.ndarray, np.ndarray]:
        """The voxel index box ``[lo, hi)`` covering ``lo_m..hi_m`` (metres) grown by ``grow`` voxels, clipped to the map."""
        shape = np.array(self.tsdf.shape)
        lo = np.clip(np.floor((lo_m - self.origin) / self.voxel).astype(np.int64) - grow, 0, shape)
        hi = np.clip(np.ceil((hi_m - self.origin) / self.voxel).astype(np.int64) + grow + 1, 0, shape)
        return lo, hi


def camera_arrays(obs: Observation, cell_px: int) -> tuple[np.ndarray, ...]:
    """The cameras of ``obs`` packed for :func:`baselines.tsdf_kernels.integrate`: rotations,
    centres, intrinsics, every camera's coarse depth map of the observed points in one array,
    each map's start and shape."""
    points = np.ascontiguousarray(obs.surface_points, _F)
    rotations, centres, intrinsics, depths, starts, shapes = [], [], [], [], [], []
    start = 0
    for camera in obs.cameras or ():
        m = camera.model
        rows, cols = -(-m.height // cell_px), -(-m.width // cell_px)
        rotation, centre = camera.pose[:3, :3].astype(_F), camera.pose[:3, 3].astype(_F)
        intr = np.array([m.fx, m.fy, m.cx, m.cy, m.z_min, m.z_max], _F)
        depths.append(depth_cells(points, rotation, centre, intr, rows, cols, _F(cell_px)))
        rotations.append(rotation), centres.append(centre), intrinsics.append(intr)
        starts.append(start), shapes.append((rows, cols))
        start += rows * cols
    return (np.array(rotations, _F).reshape(-1, 3, 3), np.array(centres, _F).reshape(-1, 3),
            np.array(intrinsics, _F).reshape(-1, 6), np.concatenate(depths or [np.zeros(0, _F)]),
            np.array(starts, np.int64), np.array(shapes, np.int64).reshape(-1, 2))


class TSDFFusion(SDFMethod):
    """Projective TSDF fusion with decay and its ESDF (see the module). Parameters: ``voxel_m``
    (the voxel's side), ``truncation_m``, ``half_life_s`` (the weight's), ``max_weight`` and
    ``cell_px`` (the depth map's cell, pixels)."""

    name = "tsdf-fusion"
    kernels = ("baselines.camera_kernels", "baselines.tsdf_kernels")
    inputs = frozenset({"surface_points", "cameras"})
    requires = frozenset({"cameras"})

    def __init__(self, voxel_m: float = 0.02, truncation_m: float = 0.08, half_life_s: float = 0.25,
                 max_weight: float = 4.0, cell_px: int = 4, device: str = "cpu") -> None:
        super().__init__(device)
        if min(voxel_m, truncation_m, half_life_s) <= 0 or max_weight < 1 or cell_px < 1:
            raise ValueError("voxel_m, truncation_m and half_life_s must be > 0, max_weight >= 1, cell_px >= 1")
        self.voxel_m, self.truncation_m, self.half_life_s = voxel_m, truncation_m, half_life_s
        self.max_weight, self.cell_px = max_weight, cell_px
        self._map: VoxelMap | None = None

    def reset(self) -> None:
        self._map = None

    def prepare(self, obs: Observation) -> ESDF:
        """A map of ``obs`` alone."""
        return self._fuse(None, obs, 0.0)

    def update(self, obs: Observation, t: float) -> ESDF:
        return self._fuse(self._map, obs, t)

    def _fuse(self, voxels: VoxelMap | None, obs: Observation, t: float) -> ESDF:
        if not obs.cameras:
            raise ValueError("tsdf-fusion fuses depth cameras: evaluate it under a camera profile (--observation tof-1)")
        points = np.asarray(obs.surface_points, np.float64)
        if voxels is None:
            voxels = VoxelMap.around(points, self.voxel_m, self.truncation_m)
        grow = int(np.ceil(self.truncation_m / self.voxel_m))
        lo, hi = voxels.index_box(points.min(0), points.max(0), grow)
        if voxels.first[0] <= voxels.last[0]:                # the voxels inside at the last update: cleared if seen empty
            lo, hi = np.minimum(lo, np.maximum(voxels.first - grow, 0)), np.maximum(hi, np.minimum(
                voxels.last + grow + 1, np.array(voxels.tsdf.shape)))
        integrate(voxels.tsdf, voxels.weight, voxels.stamp, voxels.origin, _F(self.voxel_m), lo, hi,
                  *camera_arrays(obs, self.cell_px), _F(self.cell_px), _F(self.truncation_m), _F(self.max_weight),
                  float(t), float(self.half_life_s))
        mask, voxels.first, voxels.last = occupied(voxels.tsdf, voxels.weight, voxels.stamp, lo, hi, float(t),
                                                   float(self.half_life_s), MIN_WEIGHT)
        self._map = voxels
        return self._esdf(voxels, mask)

    def _esdf(self, voxels: VoxelMap, mask: np.ndarray) -> ESDF:
        if voxels.first[0] > voxels.last[0]:
            return ESDF(voxels.origin, self.voxel_m, None, None, None)
        grow = int(np.ceil(ESDF_MARGIN_M / self.voxel_m))
        lo = np.maximum(voxels.first - grow, 0)
        hi = np.minimum(voxels.last + grow + 1, np.array(mask.shape))
        inside = mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        values = np.sqrt(squared_distances(inside)) - 0.5          # voxels to the nearest inside centre
        a, b = voxels.first - lo, voxels.last + 1 - lo               # the inside voxels' box, where depths are
        box = inside[a[0]:b[0], a[1]:b[1], a[2]:b[2]]
        depth = np.sqrt(squared_distances(np.pad(~box, 1, constant_values=True)))[1:-1, 1:-1, 1:-1] - 0.5
        values[a[0]:b[0], a[1]:b[1], a[2]:b[2]][box] = -depth[box]
        values = (values * self.voxel_m).astype(_F)
        origin = voxels.origin + lo * self.voxel_m
        box_lo = voxels.origin + voxels.first * self.voxel_m
        return ESDF(origin.astype(_F), self.voxel_m, values, box_lo, box_lo + (voxels.last - voxels.first + 1) * self.voxel_m)

    def query(self, state: ESDF, points: np.ndarray) -> np.ndarray:
        """The ESDF interpolated trilinearly at ``points (N, 3)``; beyond its grid, the distance to
        the inside voxels' box."""
        x = np.asarray(points, np.float64)
        if state.values is None:
            return np.full(len(x), NOTHING_SEEN_M, np.float32)
        grid = (x - state.origin) / state.voxel - 0.5                # in voxel centres
        shape = np.array(state.values.shape)
        within = np.all((grid >= 0) & (grid <= shape - 1), axis=1)
        out = np.linalg.norm(np.maximum(np.maximum(state.inside_lo - x, x - state.inside_hi), 0.0), axis=1)
        g = grid[within]
        base = np.minimum(np.floor(g).astype(np.int64), shape - 2)
        frac = g - base
        value = np.zeros(len(g))
        for corner in range(8):
            offset = np.array([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1])
            w = np.prod(np.where(offset, frac, 1.0 - frac), axis=1)
            i = base + offset
            value += w * state.values[i[:, 0], i[:, 1], i[:, 2]]
        out[within] = value
        return out.astype(np.float32)
