"""The paper's four training losses (DESIGN.md 3), as pure torch functions."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossWeights:
    """1.0 MSE(sdf) + 0.1 sign BCE + 0.5 Chamfer + reg * ||z||^2. The paper gives no value for the
    latent regulariser; 1e-4 is ours. The sign term sees points with |gt| < ``sign_band`` m,
    its logits are ``sign_scale`` * f."""

    sdf: float = 1.0
    sign: float = 0.1
    chamfer: float = 0.5
    latent: float = 1e-4
    sign_band: float = 0.05
    sign_scale: float = 10.0

    def to_dict(self) -> dict:
        return asdict(self)


def sign_loss(pred: torch.Tensor, gt: torch.Tensor, band: float, scale: float) -> torch.Tensor:
    """BCE-with-logits of ``scale * pred`` against 1[gt > 0] over the points with |gt| < ``band``."""
    near = gt.abs() < band
    if not near.any():
        return pred.sum() * 0.0
    return F.binary_cross_entropy_with_logits(scale * pred[near], (gt[near] > 0).to(pred.dtype))


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric Chamfer distance (mean squared nearest-neighbour distance, both ways) between
    point sets ``a (B, N, 3)`` and ``b (B, M, 3)``. The nearest pairs are found without
    gradient and their distances recomputed with it: the same value and gradient as a min
    over the full distance matrix, without back-propagating through B x N x M entries."""
    with torch.no_grad():
        d = torch.cdist(a, b)
        a_to_b, b_to_a = d.argmin(dim=2), d.argmin(dim=1)
    nearest_b = b.gather(1, a_to_b[..., None].expand(-1, -1, 3))
    nearest_a = a.gather(1, b_to_a[..., None].expand(-1, -1, 3))
    return (a - nearest_b).square().sum(-1).mean() + (b - nearest_a).square().sum(-1).mean()


def training_loss(pred: torch.Tensor, gt: torch.Tensor, aux: torch.Tensor, surface: torch.Tensor, z: torch.Tensor,
                  w: LossWeights) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted sum and its terms (as floats, for the log)."""
    terms = {
        "sdf": F.mse_loss(pred, gt),
        "sign": sign_loss(pred, gt, w.sign_band, w.sign_scale),
        "chamfer": chamfer(aux, surface),
        "latent": z.square().sum(dim=1).mean(),
    }
    total = w.sdf * terms["sdf"] + w.sign * terms["sign"] + w.chamfer * terms["chamfer"] + w.latent * terms["latent"]
    return total, {k: float(v.detach()) for k, v in terms.items()}
