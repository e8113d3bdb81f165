"""The PoseFiLM-SDF network (docs/ARCHITECTURE.md, protocol): 32 keypoints + 2,048 surface points -> dual encoder ->
FiLM-conditioned SDF decoder, one forward pass, no per-instance optimisation.

Sizes are exactly the paper's; the paper's "2.8 M parameters" does not follow from them
(:func:`parameter_count` gives the true count). Inputs are normalised by centring every frame
on its pelvis keypoint (:func:`centre_on_pelvis`), identically at training and test time.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

import torch
from torch import nn

from baselines.posefilm.local_features import SCALE, feature_count, prior

KEYPOINTS = 32
PELVIS = 0
VARIANTS = ("full", "no-film", "no-keypoint-encoder", "local")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture switches: ``variant`` is ``full``, ``no-film`` (c concatenated to the
    decoder input instead of FiLM), ``no-keypoint-encoder`` (z from the points alone, c = z)
    or ``local`` (ours: the full model whose decoder also sees the query's local features
    from its ``neighbours`` nearest surface points, :mod:`baselines.posefilm.local_features`)."""

    variant: str = "full"
    width: int = 128
    film_layers: int = 5
    aux_points: int = 256
    neighbours: int = 8

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown PoseFiLM variant {self.variant!r}; choose one of {VARIANTS}")

    def to_dict(self) -> dict:
        return asdict(self)


def centre_on_pelvis(keypoints: torch.Tensor, surface: torch.Tensor, queries: torch.Tensor | None = None):
    """Subtract each frame's pelvis keypoint from all its points. Shapes ``(B, 32, 3)``,
    ``(B, S, 3)``, ``(B, Q, 3)``; the SDF is unchanged by a translation."""
    origin = keypoints[:, PELVIS:PELVIS + 1]
    return keypoints - origin, surface - origin, None if queries is None else queries - origin


def _mlp(sizes: list[int], norm: type[nn.Module] | None, last_plain: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if not (last_plain and i == len(sizes) - 2):
            layers += ([norm(b)] if norm else []) + [nn.ReLU()]
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    """Shared per-point MLP (conv1d 3->32->64->64, BatchNorm + ReLU) and a max-pool -> (B, 64)."""

    def __init__(self) -> None:
        super().__init__()
        sizes = (3, 32, 64, 64)
        layers: list[nn.Module] = []
        for a, b in zip(sizes, sizes[1:]):
            layers += [nn.Conv1d(a, b, 1), nn.BatchNorm1d(b), nn.ReLU()]
        self.net = nn.Sequential(*layers)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.net(points.transpose(1, 2)).amax(dim=2)


class FoldedPointNet(nn.Module):
    """Inference-only :class:`PointNetEncoder`: each BatchNorm (its running statistics, as in
    eval mode) folded into the layer before it, the per-point layers run as matrix products
    over ``(B, N, C)``. The same output as the encoder in eval mode, up to float rounding,
    in about half the time on a CPU."""

    def __init__(self, encoder: PointNetEncoder) -> None:
        super().__init__()
        modules = list(encoder.net)
        layers = []
        for conv, bn in zip(modules[0::3], modules[1::3]):
            scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
            layer = nn.Linear(conv.in_channels, conv.out_channels)
            layer.weight.data = (conv.weight[:, :, 0] * scale[:, None]).detach().clone()
            layer.bias.data = ((conv.bias - bn.running_mean) * scale + bn.bias).detach().clone()
            layers += [layer, nn.ReLU()]
        self.net = nn.Sequential(*layers).requires_grad_(False)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.net(points).amax(dim=1)


class FiLMLayer(nn.Module):
    """h <- ReLU(gamma * LN(FC(h)) + beta)."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.fc = nn.Linear(width, width)
        self.norm = nn.LayerNorm(width)

    def forward(self, h: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
        return torch.relu(gamma * self.norm(self.fc(h)) + beta)


class PoseFiLM(nn.Module):
    """``encode(keypoints, surface) -> (c, z)`` once per frame, ``decode(c, queries) -> sdf``.

    Shapes: keypoints ``(B, 32, 3)``, surface ``(B, 2048, 3)``, queries ``(B, Q, 3)``, all
    centred on the pelvis (:func:`centre_on_pelvis`), metres; sdf ``(B, Q)``, positive outside.
    The ``local`` variant's decoder also takes ``local (B, Q, 5k + 1)``, the features of
    :func:`~baselines.posefilm.local_features.local_features`.
    Scriptable (``torch.jit.script``): the parts a variant lacks are parameter-free placeholders.
    """

    __constants__ = ["use_keypoints", "use_film", "width", "aux_count", "local_count", "neighbours", "feature_scale"]

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.config = config
        w, n = config.width, config.film_layers
        self.width, self.aux_count = w, config.aux_points
        self.use_keypoints = config.variant != "no-keypoint-encoder"
        self.use_film = config.variant != "no-film"
        self.local_count = feature_count(config.neighbours) if config.variant == "local" else 0
        self.neighbours, self.feature_scale = config.neighbours, SCALE
        cond = 64 + 32 if self.use_keypoints else 64
        self.pointnet = PointNetEncoder()
        self.keypoint_mlp = _mlp([3 * KEYPOINTS, 128, 64, 32], nn.LayerNorm) if self.use_keypoints else nn.Identity()
        self.fusion = _mlp([cond, 128, 64], nn.LayerNorm)
        self.aux_decoder = _mlp([64, 128, 256, 3 * config.aux_points], None)
        self.input = nn.Sequential(nn.Linear(3 + self.local_count if self.use_film else 3 + cond, w), nn.LayerNorm(w), nn.ReLU())
        self.film = nn.ModuleList(FiLMLayer(w) for _ in range(n) if self.use_film)
        self.film_generator = _mlp([cond, 256, 2 * n * w], None) if self.use_film else nn.Identity()
        self.hidden = nn.ModuleList(nn.Sequential(nn.Linear(w, w), nn.LayerNorm(w), nn.ReLU())
                                    for _ in range(n) if not self.use_film)
        self.head = _mlp([w, 64, 1], None)
        if self.local_count:            # a correction to the nearest-point-wn prior, zero at the start
            nn.init.zeros_(self.head[-1].weight)
            nn.init.zeros_(self.head[-1].bias)

    @torch.jit.export
    def encode(self, keypoints: torch.Tensor, surface: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``c (B, cond)`` the decoder's condition and ``z (B, 64)`` the shape code."""
        g = self.pointnet(surface)
        if not self.use_keypoints:
            z = self.fusion(g)
            return z, z
        k = self.keypoint_mlp(keypoints.flatten(1))
        z = self.fusion(torch.cat([g, k], dim=1))
        return torch.cat([z, k], dim=1), z

    @torch.jit.export
    def condition(self, c: torch.Tensor) -> torch.Tensor:
        """What the decoder needs per frame: the FiLM parameters ``(B, 5, 2, width)`` (gamma,
        beta of each layer), or ``c`` itself for the ``no-film`` variant. Computed once per frame."""
        if not self.use_film:
            return c
        return self.film_generator(c).view(c.shape[0], -1, 2, self.width)

    @torch.jit.export
    def embed(self, cond: torch.Tensor, queries: torch.Tensor, local: Optional[torch.Tensor] = None) -> torch.Tensor:
        """The decoder's input layer: ``(B, Q, width)`` from the queries (and their local
        features; for ``no-film``, the condition concatenated to them)."""
        if self.local_count > 0:
            if local is None:
                raise ValueError("the local PoseFiLM variant needs the queries' local features")
            queries = torch.cat([queries, local], dim=2)
        if not self.use_film:
            queries = torch.cat([queries, cond[:, None, :].expand(-1, queries.shape[1], -1)], dim=2)
        return self.input(queries)

    @torch.jit.export
    def hidden_layers(self, cond: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """The 5 FiLM layers (plain layers for ``no-film``): ``(B, Q, width)`` -> ``(B, Q, width)``."""
        if not self.use_film:
            for layer in self.hidden:
                h = layer(h)
            return h
        for i, layer in enumerate(self.film):
            h = layer(h, cond[:, None, i, 0], cond[:, None, i, 1])
        return h

    @torch.jit.export
    def decode_conditioned(self, cond: torch.Tensor, queries: torch.Tensor,
                           local: Optional[torch.Tensor] = None) -> torch.Tensor:
        """:meth:`decode` from a frame's :meth:`condition` ``cond``."""
        return self.output(self.hidden_layers(cond, self.embed(cond, queries, local)), local)

    @torch.jit.export
    def output(self, h: torch.Tensor, local: Optional[torch.Tensor] = None) -> torch.Tensor:
        """The head: ``(B, Q)`` SDF from the last hidden layer; for ``local``, added to the
        ``nearest-point-wn`` prior computed from the features."""
        out = self.head(h).squeeze(-1)
        if self.local_count > 0 and local is not None:
            out = out + prior(local, self.neighbours, self.feature_scale)
        return out

    @torch.jit.export
    def decode(self, c: torch.Tensor, queries: torch.Tensor, local: Optional[torch.Tensor] = None) -> torch.Tensor:
        """``(B, Q)`` SDF at ``queries (B, Q, 3)`` under condition ``c (B, cond)`` (and, for
        the ``local`` variant, the queries' ``local (B, Q, 5k + 1)`` features)."""
        return self.decode_conditioned(self.condition(c), queries, local)

    def aux_points(self, z: torch.Tensor) -> torch.Tensor:
        """``(B, 256, 3)`` points decoded from the shape code (the Chamfer auxiliary task)."""
        return self.aux_decoder(z).view(z.shape[0], self.aux_count, 3)

    def forward(self, keypoints: torch.Tensor, surface: torch.Tensor, queries: torch.Tensor,
                local: Optional[torch.Tensor] = None) -> torch.Tensor:
        c, _ = self.encode(keypoints, surface)
        return self.decode(c, queries, local)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
