"""Nearest surface point (sensor track): no learning, the floor a learned method must beat.

The distance is to the nearest of the 2,048 observed surface points (a KD-tree). The sign
needs normals, which a depth sensor's points do not carry: they are estimated by PCA over
each point's ``neighbours`` nearest points and oriented away from the nearest bone of the
keypoint skeleton (the skeleton lies inside the body; on the demo data this orients
95-96% of points like the true normals, against 82-94% for a minimum-spanning-tree
propagation that sees the points alone). Then:

* ``sign="normal"``: outside when the query lies on the normal's side of its nearest point.
  Wrong far from the body, where the nearest point's normal says little.
* ``sign="wn"``: inside when the fast winding number of the oriented point cloud (Barill et
  al. 2018, libigl) exceeds 0.5. Each point carries the area pi r^2 / k, with r the median
  distance to the k-th neighbour (the points are area-weighted, so one area serves all).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
from scipy.spatial import cKDTree

from baselines.base import SDFMethod
from baselines.geometry import BODY_SEGMENTS, LINK_SEGMENTS, fill_missing_keypoints, segment_distances, skeleton
from core.types import Observation

SIGNS = ("normal", "wn")


def pca_normals(points: np.ndarray, tree: cKDTree, neighbours: int) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented unit normals ``(N, 3)`` (smallest principal axis of each point's neighbours,
    itself included) and the distance of each point to its ``neighbours``-th neighbour ``(N,)``."""
    dist, idx = tree.query(points, neighbours + 1)
    local = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    return vectors[:, :, 0], dist[:, -1]


def orient_outward(points: np.ndarray, normals: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    """``normals`` flipped to point away from the nearest bone of the keypoint skeleton."""
    a, b = skeleton(keypoints, BODY_SEGMENTS + LINK_SEGMENTS)
    d, closest = segment_distances(points, a, b)
    away = points - closest[np.arange(len(points)), d.argmin(axis=1)]
    flip = np.einsum("nd,nd->n", normals, away) < 0
    return np.where(flip[:, None], -normals, normals)


@dataclass(frozen=True)
class PointCloud:
    """An oriented point cloud with its KD-tree and, for ``sign="wn"``, the winding-number octree."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree
    areas: np.ndarray
    octree: tuple | None


def oriented_cloud(surface_points: np.ndarray, keypoints: np.ndarray, neighbours: int = 10,
                   winding: bool = True) -> PointCloud:
    """The observed points ``(N, 3)`` with PCA normals oriented by the ``keypoints (32, 3)``
    skeleton, their KD-tree, per-point areas and (``winding``) the winding-number octree."""
    p = np.asarray(surface_points, np.float64)
    tree = cKDTree(p)
    normals, reach = pca_normals(p, tree, neighbours)
    normals = orient_outward(p, normals, np.asarray(keypoints, np.float64))
    areas = np.full(len(p), np.pi * np.median(reach) ** 2 / neighbours)
    octree = None
    if winding:
        cells, children, _, _ = igl.octree(p)
        octree = (cells, children) + tuple(igl.fast_winding_number_precompute(p, normals, areas, cells, children, 2))
    return PointCloud(points=p, normals=normals, tree=tree, areas=areas, octree=octree)


def winding_number(cloud: PointCloud, queries: np.ndarray) -> np.ndarray:
    """Fast winding number ``(Q,)`` of the oriented ``cloud`` (built with ``winding=True``) at ``queries (Q, 3)``."""
    return igl.fast_winding_number(cloud.points, cloud.normals, cloud.areas, *cloud.octree,
                                   np.asarray(queries, np.float64), 2.0)


class NearestPoint(SDFMethod):
    """Distance to the nearest surface point; sign by its normal or by the winding number."""

    name = "nearest-point"
    inputs = frozenset({"keypoints", "surface_points"})

    def __init__(self, sign: str = "wn", neighbours: int = 10, device: str = "cpu") -> None:
        super().__init__(device)
        if sign not in SIGNS:
            raise ValueError(f"sign must be one of {SIGNS}, got {sign!r}")
        self.sign = sign
        self.neighbours = neighbours

    def prepare(self, obs: Observation) -> PointCloud:
        return oriented_cloud(obs.surface_points, fill_missing_keypoints(obs.keypoints), self.neighbours,
                              winding=self.sign == "wn")

    def query(self, state: PointCloud, points: np.ndarray) -> np.ndarray:
        q = np.asarray(points, np.float64)
        dist, nearest = state.tree.query(q)
        if self.sign == "normal":
            outside = np.einsum("nd,nd->n", q - state.points[nearest], state.normals[nearest]) >= 0
        else:
            outside = winding_number(state, q) <= 0.5
        return np.where(outside, dist, -dist).astype(np.float32)
