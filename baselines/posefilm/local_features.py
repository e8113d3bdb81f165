"""Per-query local features for the ``local`` PoseFiLM variant (ours, not the paper's).

The paper's decoder sees a query's coordinates and a per-frame code only, so it must carry
the whole body surface in 736 K weights; on our data it stays far behind the learning-free
``nearest-point-wn``. The ``local`` variant adds what that baseline knows to the decoder's
input: for each of the query's ``k`` nearest observed surface points, the offset to it, its
distance and the distance to its tangent plane (PCA normal oriented by the skeleton), and
the point cloud's fast winding number at the query. The decoder's output is a correction
added to that baseline's own estimate (:func:`prior`: the distance to the nearest point, signed
by the winding number), conditioned (FiLM) on the frame code as before; its last layer starts
at zero, so training starts from ``nearest-point-wn`` and learns what it gets wrong. (Without
the residual, the same network at 10 of 20 epochs was at validation MAE 0.017 m, twice the
baseline's: an MLP does not reproduce a millimetre-exact input distance by itself.)

Features are translation-invariant, so they are computed in the world frame. Lengths are in
decimetres (metres x ``SCALE``) to sit near unit scale beside the pelvis-centred coordinates.
"""

from __future__ import annotations

import numpy as np
import torch

from baselines.nearest_point import PointCloud, oriented_cloud, winding_number

SCALE = 10.0
NEIGHBOURS = 10  # for the PCA normals, as in nearest-point


def feature_count(k: int) -> int:
    """Features per query for ``k`` neighbours: 3k offsets, k distances, k plane distances, 1 winding number."""
    return 5 * k + 1


def prior(local: torch.Tensor, k: int, scale: float) -> torch.Tensor:
    """``(..., Q)`` the ``nearest-point-wn`` estimate (metres) from features ``(..., Q, 5k + 1)``
    (lengths x ``scale``, :data:`SCALE`): the nearest point's distance, negative where the
    winding number exceeds 0.5."""
    nearest = local[..., 3 * k] / scale
    return torch.where(local[..., -1] > 0, -nearest, nearest)


def frame_cloud(surface_points: np.ndarray, keypoints: np.ndarray) -> PointCloud:
    """Once per frame: the oriented point cloud with its KD-tree and winding-number octree."""
    return oriented_cloud(surface_points, keypoints, NEIGHBOURS, winding=True)


def local_features(cloud: PointCloud, queries: np.ndarray, k: int, winding: np.ndarray | None = None) -> np.ndarray:
    """``(Q, 5k + 1)`` float32 features of ``queries (Q, 3)`` (metres, world frame): offsets to
    the ``k`` nearest points ``(Q, k, 3)`` flattened, their distances ``(Q, k)``, the signed
    distances to their tangent planes ``(Q, k)`` (lengths x ``SCALE``), and the winding number
    minus 0.5, clipped to [-1, 1]. ``winding (Q,)``, when given, is the winding number already
    computed at these queries (training precomputes it: an octree takes 23 MB per frame)."""
    q = np.asarray(queries, np.float64)
    dist, idx = cloud.tree.query(q, k)
    dist, idx = dist.reshape(len(q), k), idx.reshape(len(q), k)
    offsets = q[:, None, :] - cloud.points[idx]
    plane = np.einsum("qkd,qkd->qk", offsets, cloud.normals[idx])
    wn = np.clip((winding_number(cloud, q) if winding is None else winding) - 0.5, -1.0, 1.0)
    return np.concatenate([SCALE * offsets.reshape(len(q), 3 * k), SCALE * dist, SCALE * plane, wn[:, None]],
                          axis=1).astype(np.float32)
