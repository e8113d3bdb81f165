"""The SkelShell network: a small per-query MLP over :mod:`baselines.skelshell.features` that
blends and corrects two estimates of the SDF.

Its four outputs ``(m, w, r_a, r_b)`` give

    f = sigmoid(w) * (tanh(m) * d_nearest + r_a) + (1 - sigmoid(w)) * (s_capsule + r_b)

(metres): where the observed points are close and trusted, the distance to the nearest one,
signed by ``tanh(m)`` and corrected towards the tangent plane by ``r_a``; where they are not
(the side no camera sees), the capsule prior corrected by ``r_b``. ``r_a, r_b`` are predicted
in decimetres. The input is standardised by the training set's mean and spread (buffers).

Training runs the torch module on full feature rows; inference runs :class:`FoldedNet`, the
same function in numpy with the standardisation folded into the first layer and that layer
split: the per-capsule features (:func:`baselines.skelshell.features.capsule_table`) are
multiplied once per frame into a bias per capsule, so a query pays only for its own features.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from baselines.skelshell.features import SCALE, QueryFeatures, feature_count, query_feature_count


@dataclass(frozen=True)
class NetConfig:
    """``neighbours`` k of the features, ``hidden`` widths of the MLP's layers, ``memory_features``
    the per-query features of remembered points that follow the query features (0 but for
    :mod:`baselines.skelshell.temporal`)."""

    neighbours: int = 4
    hidden: tuple[int, ...] = (64, 64)
    memory_features: int = 0

    @property
    def query_inputs(self) -> int:
        """The per-query inputs: :func:`query_feature_count` and the memory's."""
        return query_feature_count(self.neighbours) + self.memory_features

    @property
    def inputs(self) -> int:
        """Every input: :func:`feature_count` and the memory's."""
        return feature_count(self.neighbours) + self.memory_features

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        if self.neighbours < 1 or not self.hidden:
            raise ValueError("neighbours must be >= 1 and hidden must list at least one width")

    def to_dict(self) -> dict:
        return {**asdict(self), "hidden": list(self.hidden)}


class SkelShellNet(nn.Module):
    """``forward(features (N, F), nearest (N,), capsule (N,)) -> (N,)`` SDF in metres."""

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        sizes = [config.inputs, *config.hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes, sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(sizes[-1], 4)
        nn.init.zeros_(self.head.weight)
        with torch.no_grad():
            self.head.bias.copy_(torch.tensor([0.0, -2.0, 0.0, 0.0]))   # start from the capsule prior
        self.register_buffer("mean", torch.zeros(sizes[0]))
        self.register_buffer("scale", torch.ones(sizes[0]))

    def set_normalisation(self, features: torch.Tensor) -> None:
        """Standardise inputs by the mean and spread of ``features (M, F)`` (constant columns keep scale 1)."""
        std = features.std(dim=0)
        self.mean.copy_(features.mean(dim=0))
        self.scale.copy_(torch.where(std > 1e-6, 1.0 / std, torch.ones_like(std)))

    def forward(self, features: torch.Tensor, nearest: torch.Tensor, capsule: torch.Tensor) -> torch.Tensor:
        return blend(self.head(self.body((features - self.mean) * self.scale)), nearest, capsule)


def blend(out, nearest, capsule):
    """The SDF (metres) from the head's outputs ``(N, 4)`` and the two estimates ``(N,)``
    (torch tensors or numpy arrays alike)."""
    xp = torch if isinstance(out, torch.Tensor) else np
    m, w, ra, rb = (out[:, c] for c in range(4))
    gate = 1 / (1 + xp.exp(-w))
    return gate * (xp.tanh(m) * nearest + ra / SCALE) + (1 - gate) * (capsule + rb / SCALE)


class FoldedNet:
    """:class:`SkelShellNet` for inference: ``frame_bias(table)`` once per frame, then
    ``__call__(features, bias)`` per batch of queries, float32 throughout. The matrix products
    run in torch, on the same OpenMP runtime as the KD-tree when both use torch's (numpy's BLAS
    threads and an OpenMP team spin against each other on a 2-core CPU: 2-3x slower)."""

    def __init__(self, model: SkelShellNet) -> None:
        layers = [m for m in model.body if isinstance(m, nn.Linear)] + [model.head]
        w = [l.weight.detach().T.float().contiguous() for l in layers]
        b = [l.bias.detach().float() for l in layers]
        first = model.scale.float()[:, None] * w[0]
        nq = model.config.query_inputs
        self.query_weight, self.capsule_weight = first[:nq].contiguous(), first[nq:].contiguous()
        self.first_bias = b[0] - model.mean.float() @ first
        self.weights, self.biases = w[1:], b[1:]

    @torch.inference_mode()
    def frame_bias(self, table: np.ndarray) -> torch.Tensor:
        """``(19, H)`` the first layer's bias for queries nearest to each capsule."""
        return torch.from_numpy(table) @ self.capsule_weight + self.first_bias

    @torch.inference_mode()
    def head(self, q: QueryFeatures, bias: torch.Tensor) -> torch.Tensor:
        """``(N, 4)`` the head's outputs ``(m, w, r_a, r_b)`` for queries ``q``."""
        h = torch.addmm(bias[torch.from_numpy(q.capsule)], torch.from_numpy(q.values), self.query_weight).relu_()
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            h = torch.addmm(b, h, w).relu_()
        return torch.addmm(self.biases[-1], h, self.weights[-1])

    def __call__(self, q: QueryFeatures, bias: torch.Tensor) -> np.ndarray:
        """``(N,)`` SDF (metres): the matrix products in torch, the blend of ``N`` rows in numpy
        (a dozen small operations, each cheaper there than a torch call)."""
        return blend(self.head(q, bias).numpy(), q.nearest, q.prior)

    def with_spread(self, q: QueryFeatures, bias: torch.Tensor, floor: float, per_nearest: float,
                    per_prior: float) -> tuple[np.ndarray, np.ndarray]:
        """``(N,)`` SDF and ``(N,)`` metres, a scale of its error at queries ``q``: ``floor +
        per_nearest * d_nearest + per_prior * (1 - gate)``, which grows with the distance to the
        nearest observed point and with the weight the network gives the capsule prior (the side
        no camera sees); one pass of the network for both."""
        out = self.head(q, bias).numpy()
        gate = 1 / (1 + np.exp(-out[:, 1]))
        spread = floor + per_nearest * q.nearest + per_prior * (1.0 - gate)
        return blend(out, q.nearest, q.prior), spread.astype(np.float32)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
