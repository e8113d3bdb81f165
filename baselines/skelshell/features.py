"""Per-query features of SkelShell (ours): what a keypoint body prior, the nearest observed
surface points and the cameras' free space say about a point. numpy and numba, float32.

``frame_state`` runs once per frame (the method's ``prepare``): the 19 capsules of the
keypoint skeleton with radii from the stature (:mod:`baselines.capsules`), a body frame
(forward, left, up), a KD-tree over the observed points and, per camera, a coarse depth map
(the nearest observed point per ``CELL_PX`` x ``CELL_PX`` pixel cell). ``query_features``
then gives, per point ``x``:

* the capsule prior: the SDF of the nearest and second-nearest capsule, the nearest one's
  index (one-hot), axial position, radius, the lower confidence of its two keypoints, and the
  direction ``u`` from its axis to ``x`` in the body frame;
* what the observed points say of that capsule (``prepare`` assigns each point to the capsule
  whose surface is nearest): how far beyond its surface they lie on average (clipped to
  +-``FIT_CLIP``), the mean of that excess along each point's direction from the axis (where
  the estimated keypoints put the axis off, in the body frame), and how many points it got,
  so the side no camera sees is corrected by what the seen side shows;
* the ``k`` nearest observed points: distances, offsets ``x - p`` in the body frame and along
  ``u``, and the distance of ``x`` to the plane through the three nearest (its normal turned
  along ``u``), so a small network can tell the tangent-plane distance and the side;
* the cameras' free space: ``x``'s depth minus the cell's nearest observed depth (most
  negative over the cameras: in front of the measured surface means outside), whether some
  camera sees ``x``'s cell empty (its ray met no person), and whether there are cameras at all.

Lengths are decimetres (metres x ``SCALE``). The features are translation- and
heading-invariant: offsets are expressed in the body frame.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pykdtree
from pykdtree.kdtree import KDTree

from baselines.camera_kernels import depth_cells
from baselines.capsules import RADIUS_FRACTIONS
from baselines.geometry import BODY_SEGMENTS, L_HIP, NECK, PELVIS, R_HIP, fill_missing_keypoints, skeleton, stature
from baselines.skelshell import kernels
from core.types import CameraModel, Observation

SCALE = 10.0
CELL_PX = 10            # depth-map cell, pixels
FREE_CLIP = 0.5         # m, the free-space depth difference is clipped to +-FREE_CLIP
FIT_STRIDE = 4         # capsule_fit uses every FIT_STRIDE-th observed point
FIT_CLIP = 0.05         # m, a point's excess over its capsule's surface is clipped to +-FIT_CLIP
CAPSULES = len(BODY_SEGMENTS)
_ENDS = np.asarray(BODY_SEGMENTS)


def single_threaded_kdtree() -> None:
    """Run pykdtree's queries on one thread when they go through its own copy of libgomp.
    pykdtree parallelises queries with OpenMP; when torch was loaded first its queries share
    torch's OpenMP runtime (and the network's thread team, which is cheap), but with its own
    copy two teams spin against each other on a 2-core CPU (measured: 2-4x slower per 1K
    queries). Nothing else uses that copy; without one, nothing is changed."""
    for lib in sorted((Path(pykdtree.__file__).parent.parent / "pykdtree.libs").glob("libgomp*")):
        ctypes.CDLL(str(lib)).omp_set_num_threads(1)


def query_feature_count(k: int) -> int:
    """Per-query features with ``k`` nearest points: 2 capsule SDFs, axial t, u (3); k distances,
    3k offsets, k offsets along u, plane distance, |n . u|; free-space depth difference, empty cell."""
    return 2 + 1 + 3 + 5 * k + 2 + 2


CAPSULE_FEATURES = CAPSULES + 1 + 1 + 5 + 1
"""Per-capsule features, the same for every query that capsule is nearest to: one-hot (19),
radius, confidence, the observed excess, its direction (3) and point share, cameras present."""


def feature_count(k: int) -> int:
    """All features of a query: :func:`query_feature_count` then :data:`CAPSULE_FEATURES`."""
    return query_feature_count(k) + CAPSULE_FEATURES


@dataclass(frozen=True)
class QueryFeatures:
    """``values (N, query_feature_count(k))`` float32, ``capsule (N,)`` the nearest capsule's
    index (its row of :func:`capsule_table`), and the two estimates the network corrects (metres):
    ``nearest (N,)`` the distance to the nearest observed point, ``prior (N,)`` the capsule SDF."""

    values: np.ndarray
    capsule: np.ndarray
    nearest: np.ndarray
    prior: np.ndarray

    def full(self, table: np.ndarray) -> np.ndarray:
        """``(N, feature_count(k))``: the per-query values followed by their capsule's row of ``table``."""
        return np.concatenate([self.values, table[self.capsule]], axis=1)


@dataclass(frozen=True)
class DepthMap:
    """One camera's coarse depth map: ``rotation (3, 3)`` and ``centre (3,)`` (world from camera,
    OpenCV axes), its ``camera`` model (intrinsics, range) and ``depth (rows, cols)`` the nearest
    observed depth per ``CELL_PX`` cell (metres along the optical axis; ``inf`` where no observed
    point falls)."""

    rotation: np.ndarray
    centre: np.ndarray
    camera: CameraModel
    depth: np.ndarray


def intrinsics(model: CameraModel) -> np.ndarray:
    """``(6,)`` float32 the kernels' camera: fx, fy, cx, cy (pixels), z_min, z_max (metres)."""
    return np.array([model.fx, model.fy, model.cx, model.cy, model.z_min, model.z_max], np.float32)


def depth_map(points: np.ndarray, pose: np.ndarray, model: CameraModel) -> DepthMap:
    """The coarse depth map of ``points (N, 3)`` float32 as the camera at ``pose`` (4, 4) with
    intrinsics ``model`` sees them."""
    rotation, centre = pose[:3, :3].astype(np.float32), pose[:3, 3].astype(np.float32)
    rows, cols = -(-model.height // CELL_PX), -(-model.width // CELL_PX)
    depth = depth_cells(points, rotation, centre, intrinsics(model), rows, cols, np.float32(CELL_PX))
    return DepthMap(rotation, centre, model, depth.reshape(rows, cols))


@dataclass(frozen=True)
class CameraArrays:
    """The depth maps of a frame packed for :func:`baselines.skelshell.kernels.query_rows`:
    ``rotations (C, 3, 3)``, ``centres (C, 3)``, ``intrinsics (C, 6)``, every map's cells in one
    ``depths`` array (camera ``c``'s from ``starts[c]``) and ``shapes (C, 2)`` (rows, columns)."""

    rotations: np.ndarray
    centres: np.ndarray
    intrinsics: np.ndarray
    depths: np.ndarray
    starts: np.ndarray
    shapes: np.ndarray

    @classmethod
    def of(cls, maps: tuple[DepthMap, ...]) -> "CameraArrays":
        sizes = [m.depth.size for m in maps]
        return cls(np.array([m.rotation for m in maps], np.float32).reshape(-1, 3, 3),
                   np.array([m.centre for m in maps], np.float32).reshape(-1, 3),
                   np.array([intrinsics(m.camera) for m in maps], np.float32).reshape(-1, 6),
                   np.concatenate([m.depth.reshape(-1) for m in maps] or [np.zeros(0, np.float32)]),
                   np.cumsum([0] + sizes[:-1]).astype(np.int64), np.array([m.depth.shape for m in maps],
                                                                           np.int64).reshape(-1, 2))


@dataclass(frozen=True)
class FrameState:
    """What ``prepare`` keeps of a frame (metres, world frame): capsule starts ``a (19, 3)``,
    directions ``ab (19, 3)``, ``radii (19,)``, end confidences ``confidence (19,)``, the body
    frame ``frame (3, 3)`` (rows: forward, left, up), per capsule ``fit (19, 5)`` what the
    observed points say of it (mean excess, its direction in the body frame, point share), the
    observed ``points (S, 3)`` and their ``tree``, one :class:`DepthMap` per camera and the
    same packed for the kernels (``cameras``)."""

    a: np.ndarray
    ab: np.ndarray
    radii: np.ndarray
    confidence: np.ndarray
    frame: np.ndarray
    fit: np.ndarray
    points: np.ndarray
    tree: KDTree
    depth_maps: tuple[DepthMap, ...]
    cameras: CameraArrays


def capsule_distances(x: np.ndarray, a: np.ndarray, ab: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, ...]:
    """For points ``x (N, 3)`` and capsules ``a, ab (K, 3)``, ``radii (K,)``: the SDF to each
    capsule ``(N, K)``, the nearest capsule ``j (N,)``, its SDF ``(N,)`` and the unit direction
    from its axis to the point ``(N, 3)``, and the axial position on it ``(N,)``."""
    ab2 = np.maximum((ab * ab).sum(1), 1e-12)
    xa = x @ ab.T - (a * ab).sum(1)
    t = np.clip(xa / ab2, 0.0, 1.0)
    xa2 = (x * x).sum(1)[:, None] - 2 * x @ a.T + (a * a).sum(1)
    sdf = np.sqrt(np.maximum(xa2 - 2 * t * xa + t * t * ab2, 0.0)) - radii
    j = sdf.argmin(1)
    rows = np.arange(len(x))
    tj = t[rows, j]
    radial = x - (a[j] + tj[:, None] * ab[j])
    u = radial / np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-6)
    return sdf, j, sdf[rows, j], u, tj


def capsule_fit(points: np.ndarray, a: np.ndarray, ab: np.ndarray, radii: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """``(K, 5)`` per capsule: the mean excess of its observed points over its surface (each
    clipped to +-``FIT_CLIP``; metres), the mean of excess x direction from the axis in the
    body frame (3), and its share of the points x K; every ``FIT_STRIDE``-th point is used."""
    _, j, excess, u, _ = capsule_distances(points[::FIT_STRIDE], a, ab, radii)
    excess = np.clip(excess, -FIT_CLIP, FIT_CLIP)
    count = np.bincount(j, minlength=len(a)).astype(np.float32)
    per = np.maximum(count, 1.0)
    moved = (u * excess[:, None]) @ frame.T
    out = [np.bincount(j, excess, len(a)) / per] + [np.bincount(j, moved[:, c], len(a)) / per for c in range(3)]
    return np.stack(out + [count * len(a) / max(len(j), 1)], axis=1).astype(np.float32)


def body_frame(keypoints: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rows forward, left, up of the body: up along pelvis -> neck, left along the
    right hip -> left hip line made orthogonal to up."""
    up = keypoints[NECK] - keypoints[PELVIS]
    up = up / max(np.linalg.norm(up), 1e-9)
    left = keypoints[L_HIP] - keypoints[R_HIP]
    left = left - (left @ up) * up
    left = left / max(np.linalg.norm(left), 1e-9)
    return np.stack([np.cross(left, up), left, up])


@dataclass(frozen=True)
class Skeleton:
    """The capsules of a frame's keypoints (metres, world, float32): starts ``a (19, 3)``,
    directions ``ab (19, 3)``, ``radii (19,)`` from the stature, and the body ``frame (3, 3)``."""

    a: np.ndarray
    ab: np.ndarray
    radii: np.ndarray
    frame: np.ndarray

    @classmethod
    def of(cls, keypoints: np.ndarray) -> "Skeleton":
        """Of ``keypoints (32, 3)``, missing ones (NaN) put at their nearest present ancestor."""
        filled = fill_missing_keypoints(keypoints)
        a, b = skeleton(filled)
        return cls(a.astype(np.float32), (b - a).astype(np.float32),
                   (RADIUS_FRACTIONS * stature(filled)).astype(np.float32), body_frame(filled).astype(np.float32))


def frame_state(obs: Observation) -> FrameState:
    """Once per frame: the capsules, body frame, KD-tree and depth maps of ``obs`` (its
    keypoints, confidences, surface points and cameras; missing keypoints are put at their
    nearest present ancestor)."""
    bones = Skeleton.of(obs.keypoints)
    confidence = np.ones(len(obs.keypoints), np.float32) if obs.keypoint_confidence is None \
        else np.asarray(obs.keypoint_confidence, np.float32)
    points = np.ascontiguousarray(obs.surface_points, dtype=np.float32)
    maps = tuple(depth_map(points, c.pose, c.model) for c in (obs.cameras or ()))
    a, ab, radii, frame = bones.a, bones.ab, bones.radii, bones.frame
    return FrameState(a, ab, radii, np.minimum(confidence[_ENDS[:, 0]], confidence[_ENDS[:, 1]]), frame,
                      capsule_fit(points, a, ab, radii, frame), points, KDTree(points), maps, CameraArrays.of(maps))


def capsule_table(state: FrameState) -> np.ndarray:
    """``(19, CAPSULE_FEATURES)`` float32: each capsule's one-hot, radius, confidence, fit and
    whether there are cameras (lengths x ``SCALE``)."""
    cams = np.full((CAPSULES, 1), float(bool(state.depth_maps)), np.float32)
    return np.concatenate([np.eye(CAPSULES, dtype=np.float32), SCALE * state.radii[:, None], state.confidence[:, None],
                           SCALE * state.fit[:, :4], state.fit[:, 4:], cams], axis=1)


def query_features(state: FrameState, points: np.ndarray, k: int) -> QueryFeatures:
    """The features of ``points (N, 3)`` (metres, world frame) with ``k`` nearest observed points:
    the capsule prior here, the rest per point in :func:`baselines.skelshell.kernels.query_rows`."""
    x = np.ascontiguousarray(points, np.float32)
    n = len(x)
    sdf, j, s1, u, tj = capsule_distances(x, state.a, state.ab, state.radii)
    sdf[np.arange(n), j] = np.inf
    dist, idx = state.tree.query(x, k=k)
    dist, idx = dist.reshape(n, k).astype(np.float32), idx.reshape(n, k).astype(np.int64)
    c = state.cameras
    values = kernels.query_rows(x, j, s1, sdf.min(1), tj, np.ascontiguousarray(u, np.float32), state.frame,
                                state.points, idx, dist, c.rotations, c.centres, c.intrinsics, c.depths, c.starts,
                                c.shapes, np.float32(CELL_PX), np.float32(FREE_CLIP), np.float32(SCALE))
    return QueryFeatures(values, j, np.ascontiguousarray(dist[:, 0]), s1)
