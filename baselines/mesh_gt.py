"""Oracle-track references on the true mesh: our exact engine and trimesh's (the paper's)."""

from __future__ import annotations

import numpy as np

from baselines.base import SDFMethod
from core.types import Observation
from generators.ground_truth import MeshSDF


class ExactGT(SDFMethod):
    """The dataset's own ground-truth engine (libigl AABB distance, winding-number sign).
    It must score zero error: the harness's check that predictions and ground truth line up."""

    name = "exact-gt"
    kernels = ("generators.mesh_bvh", "generators.winding")
    inputs = frozenset({"mesh"})

    def prepare(self, obs: Observation) -> MeshSDF:
        return MeshSDF(obs.mesh.vertices, obs.mesh.faces, check=False)

    def query(self, state: MeshSDF, points: np.ndarray) -> np.ndarray:
        return state(points).astype(np.float32)

    def gradient(self, state: MeshSDF, points: np.ndarray) -> np.ndarray:
        """The exact gradient, from the nearest boundary point (:meth:`MeshSDF.gradient`)."""
        return state.gradient(points).astype(np.float32)


def trimesh_sdf(mesh, points: np.ndarray, chunk: int = 5000) -> np.ndarray:
    """``trimesh.proximity.signed_distance`` negated to our convention (trimesh is positive
    inside), in chunks of ``chunk`` points to bound its memory."""
    import trimesh

    return np.concatenate([-trimesh.proximity.signed_distance(mesh, points[i:i + chunk])
                           for i in range(0, len(points), chunk)])


class TrimeshGT(SDFMethod):
    """``trimesh.proximity.signed_distance``: the paper's reference and timing anchor. Its sign
    is ray parity, which is wrong where a posed body intersects itself."""

    name = "trimesh-gt"
    inputs = frozenset({"mesh"})

    def __init__(self, chunk: int = 5000, device: str = "cpu") -> None:
        super().__init__(device)
        self.chunk = chunk

    def prepare(self, obs: Observation):
        import trimesh

        mesh = trimesh.Trimesh(np.asarray(obs.mesh.vertices, np.float64), obs.mesh.faces, process=False)
        mesh.triangles_tree  # build the r-tree here (trimesh builds it lazily on the first query)
        return mesh

    def query(self, state, points: np.ndarray) -> np.ndarray:
        return trimesh_sdf(state, np.asarray(points, np.float64), self.chunk).astype(np.float32)
