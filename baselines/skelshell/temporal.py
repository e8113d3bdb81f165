"""``skelshell-temporal-tof1`` / ``-tof2`` (ours): SkelShell that remembers what the cameras saw
a moment ago (the streaming track, docs/streaming.md).

Each frame's observed points are stored in the body's own frame (:class:`BodyPoints`): each on
its nearest capsule, as its axial position and its offset in that capsule's frame (the
capsule's axis, and the body's forward direction made orthogonal to it). At the next frames the
keypoints move the capsules, and the remembered points move with them
(:class:`StreamMemory`). A remembered point is kept while

* it is at most ``memory_s`` seconds old;
* no observed point of this frame lies within ``redundant_m`` of it (where the cameras see
  the surface now, what they see now is what counts);
* no camera sees through it now (:func:`seen_through`): its depth lies more than ``free_m``
  in front of the surface that camera measures in its cell, or its cell and the cells around
  it are empty. Such a point is where the body was, not where it is: carrying it would leave
  a ghost.

The network is SkelShell's with :data:`MEMORY_FEATURES` more inputs per query
(:func:`memory_features`), fine-tuned from its per-frame parent
(:mod:`baselines.skelshell.temporal_train`); everything else (the capsules, the observed points,
the cameras' free space) is the parent's features of the frame. ``prepare`` (one frame alone)
remembers nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pykdtree.kdtree import KDTree

from baselines.skelshell.features import (CELL_PX, SCALE, DepthMap, FrameState, QueryFeatures, Skeleton,
                                          capsule_distances, capsule_table, frame_state, query_features)
from baselines.skelshell.method import CHUNK, SkelShell
from core.types import Observation

MEMORY_FEATURES = 4        # per query: nearest remembered point's distance, its age, its excess over the
                           # nearest observed point's distance, whether any is remembered
NONE_REMEMBERED_M = 1.0    # the distance a query is given when nothing is remembered (m)


def capsule_frames(bones: Skeleton) -> np.ndarray:
    """``(19, 3, 3)`` float64 per capsule the rows axis, across, across2: the unit axis, the body's
    forward direction made orthogonal to it (its left where forward lies along the axis), and
    their cross product."""
    axis = (bones.ab / np.maximum(np.linalg.norm(bones.ab, axis=1, keepdims=True), 1e-9)).astype(np.float64)
    forward, left = bones.frame[0].astype(np.float64), bones.frame[1].astype(np.float64)
    ref = np.where(np.abs(axis @ forward)[:, None] < 0.9, forward, left)
    across = ref - (ref * axis).sum(axis=1, keepdims=True) * axis
    across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-9)
    return np.stack([axis, across, np.cross(axis, across)], axis=1)


@dataclass(frozen=True)
class BodyPoints:
    """Points in the body's frame: ``capsule (N,)`` each one's capsule, ``t (N,)`` its axial
    position on it (0..1), ``offset (N, 3)`` metres from that axis point in the capsule's frame,
    and ``time (N,)`` seconds when it was observed."""

    capsule: np.ndarray
    t: np.ndarray
    offset: np.ndarray
    time: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, bones: Skeleton, time: float) -> "BodyPoints":
        """``points (N, 3)`` (metres, world) on the capsules of ``bones``, observed at ``time``."""
        _, j, _, _, t = capsule_distances(np.asarray(points, np.float32), bones.a, bones.ab, bones.radii)
        axis_point = bones.a[j].astype(np.float64) + t[:, None] * bones.ab[j]
        offset = (capsule_frames(bones)[j] * (np.asarray(points, np.float64) - axis_point)[:, None, :]).sum(axis=2)
        return cls(j, t.astype(np.float64), offset, np.full(len(j), float(time)))

    def in_world(self, bones: Skeleton) -> np.ndarray:
        """``(N, 3)`` float32 where the points are when the capsules are those of ``bones``."""
        axis_point = bones.a[self.capsule].astype(np.float64) + self.t[:, None] * bones.ab[self.capsule]
        turned = (capsule_frames(bones)[self.capsule] * self.offset[:, :, None]).sum(axis=1)
        return (axis_point + turned).astype(np.float32)

    def where(self, keep: np.ndarray) -> "BodyPoints":
        """The points ``keep (N,)`` (bool) selects."""
        return BodyPoints(self.capsule[keep], self.t[keep], self.offset[keep], self.time[keep])

    def __add__(self, other: "BodyPoints") -> "BodyPoints":
        return BodyPoints(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in ("capsule", "t", "offset",
                                                                                               "time")))


def seen_through(points: np.ndarray, maps: tuple[DepthMap, ...], free_m: float) -> np.ndarray:
    """``(M,)`` bool: some camera sees through ``points (M, 3)`` now (``maps``: each camera's
    coarse depth map of this frame's observed points, :class:`DepthMap`): the point lies in its
    view and range, more than ``free_m`` in front of the nearest observed depth of its
    ``CELL_PX`` cell, or its cell and the eight around it hold no observed point (the ray met no
    person)."""
    out = np.zeros(len(points), bool)
    for dmap in maps:
        m, depths = dmap.camera, dmap.depth
        local = (np.asarray(points, np.float64) - dmap.centre) @ dmap.rotation
        z = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            col = np.floor((m.fx * local[:, 0] / z + m.cx) / CELL_PX)
            row = np.floor((m.fy * local[:, 1] / z + m.cy) / CELL_PX)
        view = (z > m.z_min) & (z < m.z_max) & (col >= 0) & (col < depths.shape[1]) & (row >= 0) & (row < depths.shape[0])
        r, c = row[view].astype(np.int64), col[view].astype(np.int64)
        padded = np.pad(depths, 1, constant_values=np.inf)
        around = np.full(len(r), np.inf, np.float32)
        for dr in (0, 1, 2):
            for dc in (0, 1, 2):
                np.minimum(around, padded[r + dr, c + dc], out=around)
        depth = depths[r, c]
        through = (z[view] < depth - free_m) | (np.isinf(depth) & np.isinf(around))
        out[np.flatnonzero(view)[through]] = True
    return out


@dataclass(frozen=True)
class Remembered:
    """The points a frame carries from earlier ones (metres, world, float32): ``points (M, 3)``,
    ``age (M,)`` seconds since each was observed, and their KD-tree (``None`` when M = 0)."""

    points: np.ndarray
    age: np.ndarray
    tree: KDTree | None


def memory_features(memory: Remembered, points: np.ndarray, nearest: np.ndarray, memory_s: float) -> np.ndarray:
    """``(N, MEMORY_FEATURES)`` float32 of queries ``points (N, 3)`` whose nearest observed point
    is ``nearest (N,)`` metres away: the distance to the nearest remembered point (x ``SCALE``),
    its age in units of ``memory_s``, that distance less ``nearest`` (x ``SCALE``) and 1 (or,
    with nothing remembered, :data:`NONE_REMEMBERED_M`, 1, its excess and 0)."""
    n = len(points)
    if memory.tree is None:
        d, age, has = np.full(n, NONE_REMEMBERED_M, np.float32), np.ones(n, np.float32), np.zeros(n, np.float32)
    else:
        d, idx = memory.tree.query(np.ascontiguousarray(points, np.float32), k=1)
        d, idx = d.reshape(n).astype(np.float32), idx.reshape(n)
        age, has = (memory.age[idx] / memory_s).astype(np.float32), np.ones(n, np.float32)
    return np.stack([SCALE * d, age, SCALE * (d - nearest), has], axis=1).astype(np.float32)


def temporal_features(frame, memory: Remembered, points: np.ndarray, k: int, memory_s: float) -> QueryFeatures:
    """SkelShell's features of ``points (N, 3)`` (:func:`query_features` of the frame state
    ``frame``), the :func:`memory_features` following the per-query ones."""
    q = query_features(frame, points, k)
    extra = memory_features(memory, points, q.nearest, memory_s)
    return QueryFeatures(np.concatenate([q.values, extra], axis=1), q.capsule, q.nearest, q.prior)


@dataclass
class StreamMemory:
    """What a take's frames leave behind (see the module): ``memory_s``, ``redundant_m`` and
    ``free_m`` as :class:`TemporalSkelShell` takes them; :meth:`step` per frame."""

    memory_s: float
    redundant_m: float
    free_m: float
    points: BodyPoints | None = None

    def step(self, obs: Observation, t: float, frame: FrameState) -> Remembered:
        """Frame ``obs`` at ``t`` seconds, whose SkelShell state is ``frame`` (its observed points'
        tree and depth maps are used here): the remembered points carried to it (those at most
        ``memory_s`` old, not within ``redundant_m`` of an observed point, not seen through);
        then this frame's observed points join those kept."""
        bones = Skeleton.of(obs.keypoints)
        now = BodyPoints.of(frame.points, bones, t)
        remembered = Remembered(np.zeros((0, 3), np.float32), np.zeros(0, np.float32), None)
        if self.points is not None:
            memory = self.points.where(self.points.time >= t - self.memory_s)
            carried = memory.in_world(bones)
            keep = np.ones(len(carried), bool)
            if len(carried):
                keep = frame.tree.query(carried, k=1)[0].reshape(-1) >= self.redundant_m
                keep &= ~seen_through(carried, frame.depth_maps, self.free_m)
            memory, carried = memory.where(keep), carried[keep]
            if len(carried):
                remembered = Remembered(carried, (t - memory.time).astype(np.float32), KDTree(carried))
            now = memory + now
        self.points = now
        return remembered


class TemporalSkelShell(SkelShell):
    """SkelShell with a memory of the take's observed points in the body's frame (see the module).
    Parameters: ``checkpoint`` (one trained with memory features,
    :mod:`baselines.skelshell.temporal_train`), ``memory_s``, ``redundant_m``, ``free_m``."""

    name = "skelshell-temporal"

    def __init__(self, checkpoint: str = "skelshell-temporal-tof1.pt", memory_s: float = 0.5,
                 redundant_m: float = 0.015, free_m: float = 0.03, device: str = "cpu") -> None:
        super().__init__(checkpoint, device)
        if memory_s <= 0 or redundant_m < 0 or free_m < 0:
            raise ValueError("memory_s must be > 0, redundant_m and free_m >= 0")
        if self._memory_inputs != MEMORY_FEATURES:
            raise ValueError(f"checkpoint {checkpoint} has {self._memory_inputs} memory features, not {MEMORY_FEATURES}: "
                             "train one with configs/skelshell-temporal-*.json")
        self.memory_s, self.redundant_m, self.free_m = memory_s, redundant_m, free_m
        self._memory = StreamMemory(memory_s, redundant_m, free_m)

    def reset(self) -> None:
        self._memory = StreamMemory(self.memory_s, self.redundant_m, self.free_m)

    def prepare(self, obs: Observation):
        """One frame alone: nothing remembered."""
        return self._state(obs, StreamMemory(self.memory_s, self.redundant_m, self.free_m), 0.0)

    def update(self, obs: Observation, t: float):
        return self._state(obs, self._memory, t)

    def _state(self, obs: Observation, memory: StreamMemory, t: float):
        state = frame_state(obs)
        return state, self._net.frame_bias(capsule_table(state)), memory.step(obs, t, state)

    def _blocks(self, state, points: np.ndarray):
        """The features of ``points`` in blocks, each with its memory features."""
        frame, _, remembered = state
        points = np.asarray(points, np.float32)
        for b in range(0, len(points), CHUNK):
            yield temporal_features(frame, remembered, points[b:b + CHUNK], self.neighbours, self.memory_s)
