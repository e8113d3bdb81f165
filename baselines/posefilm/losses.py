"""The paper's four training losses (docs/ARCHITECTURE.md, protocol), as pure torch functions."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree

SDF_REDUCTIONS = ("sample_sum", "mean")


@dataclass(frozen=True)
class LossWeights:
    """1.0 SDF term + 0.1 sign BCE + 0.5 Chamfer + reg * ||z||^2. The paper gives no value for the
    latent regulariser; 1e-4 is ours. The sign term sees points with |gt| < ``sign_band`` m,
    its logits are ``sign_scale`` * f. ``sdf_norm="l1"`` (ours) replaces the squared error by
    the absolute error, the benchmark's own metric.

    ``sdf_reduction`` reads the paper's garbled normaliser of the SDF term: ``"sample_sum"``
    (the default) sums the error over each sample's P queries and averages over the batch;
    ``"mean"`` (the paper read literally) averages over all queries. With the mean, the sign
    term's pull outweighs the SDF term's near the surface and the optimum of a query at
    0 < g < ``sign_band`` is f - g = N / (2 N_band) * sigmoid(-scale * f), 12-17 cm off the
    surface; the per-sample sum divides that bias by P (README, *PoseFiLM*)."""

    sdf: float = 1.0
    sign: float = 0.1
    chamfer: float = 0.5
    latent: float = 1e-4
    sign_band: float = 0.05
    sign_scale: float = 10.0
    sdf_norm: str = "l2"
    sdf_reduction: str = "sample_sum"

    def __post_init__(self) -> None:
        if self.sdf_norm not in ("l2", "l1"):
            raise ValueError(f"sdf_norm must be 'l2' (the paper's squared error) or 'l1', got {self.sdf_norm!r}")
        if self.sdf_reduction not in SDF_REDUCTIONS:
            raise ValueError(f"sdf_reduction must be one of {', '.join(SDF_REDUCTIONS)}, got {self.sdf_reduction!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def sign_loss(pred: torch.Tensor, gt: torch.Tensor, band: float, scale: float,
              count: float | None = None) -> torch.Tensor:
    """BCE-with-logits of ``scale * pred`` against 1[gt > 0] over the points with |gt| < ``band``,
    summed and divided by ``count`` (default: how many there are; data-parallel training passes
    its share of the global batch's count, so that the ranks' mean is the global batch's loss)."""
    near = gt.abs() < band
    if not near.any():
        return pred.sum() * 0.0
    total = F.binary_cross_entropy_with_logits(scale * pred[near], (gt[near] > 0).to(pred.dtype), reduction="sum")
    return total / (float(near.sum()) if count is None else count)


def nearest_pairs(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index of the nearest point of ``b`` for each point of ``a`` ``(B, N)`` and of ``a`` for
    each of ``b`` ``(B, M)``. Exact: KD-trees on a CPU (a quarter of a training step's time
    went to the dense B x N x M matrix there), the dense matrix on a GPU."""
    if a.device.type != "cpu":
        d = torch.cdist(a, b)
        return d.argmin(dim=2), d.argmin(dim=1)
    an, bn = a.detach().double().numpy(), b.detach().double().numpy()
    if not (np.isfinite(an).all() and np.isfinite(bn).all()):  # diverged: the loss is NaN whatever the pairs
        return torch.zeros(a.shape[:2], dtype=torch.long), torch.zeros(b.shape[:2], dtype=torch.long)
    a_to_b = np.stack([cKDTree(y).query(x)[1] for x, y in zip(an, bn)])
    b_to_a = np.stack([cKDTree(x).query(y)[1] for x, y in zip(an, bn)])
    return torch.from_numpy(a_to_b), torch.from_numpy(b_to_a)


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric Chamfer distance (mean squared nearest-neighbour distance, both ways) between
    point sets ``a (B, N, 3)`` and ``b (B, M, 3)``. The nearest pairs are found without
    gradient and their distances recomputed with it: the same value and gradient as a min
    over the full distance matrix, without back-propagating through B x N x M entries."""
    with torch.no_grad():
        a_to_b, b_to_a = nearest_pairs(a, b)
    nearest_b = b.gather(1, a_to_b[..., None].expand(-1, -1, 3))
    nearest_a = a.gather(1, b_to_a[..., None].expand(-1, -1, 3))
    return (a - nearest_b).square().sum(-1).mean() + (b - nearest_a).square().sum(-1).mean()


def sdf_loss(pred: torch.Tensor, gt: torch.Tensor, norm: str, reduction: str) -> torch.Tensor:
    """The SDF term over predictions ``pred`` and ground truth ``gt`` ``(B, P)`` (metres):
    squared (``"l2"``) or absolute (``"l1"``) error, summed over each sample's P queries and
    averaged over the B samples (``"sample_sum"``) or averaged over all B x P (``"mean"``)."""
    err = (pred - gt).square() if norm == "l2" else (pred - gt).abs()
    return err.sum(dim=-1).mean() if reduction == "sample_sum" else err.mean()


def training_loss(pred: torch.Tensor, gt: torch.Tensor, aux: torch.Tensor, surface: torch.Tensor, z: torch.Tensor,
                  w: LossWeights, sign_count: float | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted sum and its terms (as floats, for the log); ``sign_count``: see :func:`sign_loss`."""
    terms = {
        "sdf": sdf_loss(pred, gt, w.sdf_norm, w.sdf_reduction),
        "sign": sign_loss(pred, gt, w.sign_band, w.sign_scale, sign_count),
        "chamfer": chamfer(aux, surface),
        "latent": z.square().sum(dim=1).mean(),
    }
    total = w.sdf * terms["sdf"] + w.sign * terms["sign"] + w.chamfer * terms["chamfer"] + w.latent * terms["latent"]
    return total, {k: float(v.detach()) for k, v in terms.items()}
