"""What the harness knows of a stream's takes (:mod:`dataset.streams`) that no method sees: per
frame, the ground truth at other instants, where the body was and is no longer, and how fast
its surface moves (metres, seconds, world frame).

Everything here is computed from the stored meshes of the split (val and test store them),
once per split, the same for every method and every observation profile (the frames and the
queries do not depend on the profile).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import UserError
from core.seeds import rng_for
from dataset.streams import Stream
from generators.ground_truth import MeshSDF

LAG_SHIFTS = tuple(range(-2, 9))   # frames: the ground truth of frame t - s is scored against the answers at t
GHOST_WINDOW_S = 0.5                # where the body was up to this long ago
GHOST_STRIDE = 3                    # frames between the past bodies compared (0.1 s at 30 Hz)
GHOST_POINTS = 4096                 # uniform points per frame in the past bodies' box
JITTER_POINTS = 500                 # fixed points per take
SPEED_BANDS = (("still", 0.0, 0.2), ("moving", 0.2, 1.0), ("fast", 1.0, np.inf))   # m/s of the nearest surface point


@dataclass(frozen=True)
class GhostProbe:
    """Of one frame: ``points (M, 3)`` inside the body some time in the last
    :data:`GHOST_WINDOW_S` but outside it now (vacated), each standing for ``cell_l`` litres."""

    points: np.ndarray
    cell_l: float


@dataclass(frozen=True)
class MotionTruth:
    """What the harness knows of a stream's motion, per frame ``f`` (rows of its data):

    * ``speed (F, q)``: m/s of the surface point nearest to each query;
    * ``shifted_sdf (S, F, q)``: the ground truth of frame ``f - LAG_SHIFTS[s]`` of the same
      take at frame f's queries (NaN where that frame is outside the take);
    * ``ghosts``: one :class:`GhostProbe` per frame (``None`` for a take's first frame);
    * ``jitter_points[take]`` ``(P, 3)`` fixed points of each take (:data:`JITTER_POINTS` of
      its first frame's queries, all of them if fewer) and ``jitter_sdf (F, P)`` the ground
      truth there at every frame.
    """

    speed: np.ndarray
    shifted_sdf: np.ndarray
    ghosts: tuple[GhostProbe | None, ...]
    jitter_points: dict[str, np.ndarray]
    jitter_sdf: np.ndarray


def surface_speed(meshes: list[MeshSDF], f: int, other: int, closest: np.ndarray, dt: float) -> np.ndarray:
    """``(N,)`` m/s of the surface points ``closest (N, 3)`` of mesh ``f``: each point's triangle
    and barycentric coordinates in frame ``f``, then the same material point in frame ``other``,
    ``dt`` seconds away."""
    _, face, _ = meshes[f].bvh.nearest(closest)
    tri = meshes[f].vertices[meshes[f].faces[face]]                  # (N, 3, 3)
    e0, e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], closest - tri[:, 0]
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = (e2 * e0).sum(1), (e2 * e1).sum(1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-30)
    v, w = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    bary = np.stack([1 - v - w, v, w], axis=1)
    moved = np.einsum("nk,nkc->nc", bary, meshes[other].vertices[meshes[f].faces[face]])
    return np.linalg.norm(moved - closest, axis=1) / abs(dt)


def _ghost_probe(meshes: list[MeshSDF], f: int, past: list[int], rng: np.random.Generator) -> GhostProbe:
    box = np.concatenate([meshes[p].vertices for p in past])
    lo, hi = box.min(0) - 0.02, box.max(0) + 0.02
    points = lo + rng.random((GHOST_POINTS, 3)) * (hi - lo)
    was = np.zeros(len(points), bool)
    for p in past:
        was |= meshes[p].winding_number(points) > 0.5
    vacated = was & ~(meshes[f].winding_number(points) > 0.5)
    return GhostProbe(points[vacated].astype(np.float32), float(np.prod(hi - lo)) * 1000.0 / GHOST_POINTS)


def motion_truth(stream: Stream, seed: int = 0) -> MotionTruth:
    """The :class:`MotionTruth` of ``stream`` (its split must store meshes)."""
    data = stream.data
    if data.vertices is None:
        raise UserError(f"split {data.dataset['split']!r} stores no meshes, which the streaming track's motion metrics need")
    frames, q = data.sdf.shape
    speed = np.empty((frames, q))
    shifted = np.full((len(LAG_SHIFTS), frames, q), np.nan)
    ghosts: list[GhostProbe | None] = [None] * frames
    fixed_count = min(JITTER_POINTS, q)
    jitter_points, jitter_sdf = {}, np.empty((frames, fixed_count))
    for take in stream.takes:
        rows = list(take.frames)
        meshes = [MeshSDF(data.vertices[r], data.faces, check=False) for r in rows]
        rng = rng_for(seed, "jitter-points", take.name)
        fixed = data.query_points[rows[0]][np.sort(rng.choice(q, size=fixed_count, replace=False))]
        jitter_points[take.name] = fixed
        for i, r in enumerate(rows):
            points = data.query_points[r]
            _, closest = meshes[i].signed_with_closest(points)
            other = i - 1 if i > 0 else min(i + 1, len(rows) - 1)
            dt = take.times[other] - take.times[i] if other != i else 1.0
            speed[r] = surface_speed(meshes, i, other, closest, dt) if other != i else 0.0
            for s, shift in enumerate(LAG_SHIFTS):
                if 0 <= i - shift < len(rows):
                    shifted[s, r] = data.sdf[r] if shift == 0 else meshes[i - shift](points)
            past = [i - k for k in range(GHOST_STRIDE, len(rows), GHOST_STRIDE)
                    if i - k >= 0 and take.times[i] - take.times[i - k] <= GHOST_WINDOW_S + 1e-9]
            if past:
                ghosts[r] = _ghost_probe(meshes, i, past, rng_for(seed, "ghost-points", data.sample_ids[r]))
            jitter_sdf[r] = meshes[i](fixed)
    return MotionTruth(speed, shifted, tuple(ghosts), jitter_points, jitter_sdf)
