"""Turn a body template with open pockets (mouth, eye sockets) into one closed surface.

Pure index bookkeeping done once per model: drop the pocket faces, drop the vertices no
face uses any more, and close each boundary loop left behind with a fan around a new
vertex at the loop's centroid (recomputed per posed mesh).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClosedMesh:
    """Recipe for the closed mesh.

    Attributes:
        keep: ``(V',)`` indices of the source vertices kept, in output order.
        loops: the boundary loops, each an array of *output* vertex indices; loop i gets the
            centroid vertex ``len(keep) + i``.
        faces: ``(F, 3)`` int32 faces over the output vertices.
    """

    keep: np.ndarray
    loops: tuple[np.ndarray, ...]
    faces: np.ndarray

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        """``(..., V, 3)`` source vertices -> ``(..., V' + len(loops), 3)`` closed-mesh vertices."""
        kept = vertices[..., self.keep, :]
        centroids = [kept[..., loop, :].mean(axis=-2, keepdims=True) for loop in self.loops]
        return np.concatenate([kept, *centroids], axis=-2)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Ordered boundary loops of a manifold triangle mesh.

    Each loop follows its half-edges in the faces' own orientation (a -> b for an edge
    a -> b of a face with no twin b -> a).
    """
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    twins = {(int(a), int(b)) for a, b in half}
    succ = {int(a): int(b) for a, b in half if (int(b), int(a)) not in twins}
    loops, seen = [], set()
    for start in sorted(succ):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = succ[v]
        loops.append(np.array(loop))
    return loops


def close_pockets(faces: np.ndarray, pocket_faces: np.ndarray, num_vertices: int) -> ClosedMesh:
    """Drop ``pocket_faces`` (boolean ``(F,)``) and fill the holes they leave."""
    kept_faces = faces[~pocket_faces]
    keep = np.unique(kept_faces)
    remap = np.full(num_vertices, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    kept_faces = remap[kept_faces]
    loops = boundary_loops(kept_faces)
    fans = []
    for i, loop in enumerate(loops):
        centre = len(keep) + i
        nxt = np.roll(loop, -1)
        # The hole's half-edges run a -> b; the fan triangle uses b -> a to stay consistent.
        fans.append(np.stack([nxt, loop, np.full_like(loop, centre)], axis=1))
    all_faces = np.concatenate([kept_faces, *fans]).astype(np.int32)
    return ClosedMesh(keep=keep, loops=tuple(loops), faces=all_faces)
