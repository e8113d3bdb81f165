"""The PoseFiLM-SDF network (DESIGN.md 3): 32 keypoints + 2,048 surface points -> dual encoder ->
FiLM-conditioned SDF decoder, one forward pass, no per-instance optimisation.

Sizes are exactly the paper's; the paper's "2.8 M parameters" does not follow from them
(:func:`parameter_count` gives the true count). Inputs are normalised by centring every frame
on its pelvis keypoint (:func:`centre_on_pelvis`), identically at training and test time.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

KEYPOINTS = 32
PELVIS = 0
VARIANTS = ("full", "no-film", "no-keypoint-encoder")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture switches: ``variant`` is ``full``, ``no-film`` (c concatenated to the
    decoder input instead of FiLM) or ``no-keypoint-encoder`` (z from the points alone, c = z)."""

    variant: str = "full"
    width: int = 128
    film_layers: int = 5
    aux_points: int = 256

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
    Scriptable (``torch.jit.script``): the parts a variant lacks are parameter-free placeholders.
    """

    __constants__ = ["use_keypoints", "use_film", "width", "aux_count"]

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.config = config
        w, n = config.width, config.film_layers
        self.width, self.aux_count = w, config.aux_points
        self.use_keypoints = config.variant != "no-keypoint-encoder"
        self.use_film = config.variant != "no-film"
        cond = 64 + 32 if self.use_keypoints else 64
        self.pointnet = PointNetEncoder()
        self.keypoint_mlp = _mlp([3 * KEYPOINTS, 128, 64, 32], nn.LayerNorm) if self.use_keypoints else nn.Identity()
        self.fusion = _mlp([cond, 128, 64], nn.LayerNorm)
        self.aux_decoder = _mlp([64, 128, 256, 3 * config.aux_points], None)
        self.input = nn.Sequential(nn.Linear(3 if self.use_film else 3 + cond, w), nn.LayerNorm(w), nn.ReLU())
        self.film = nn.ModuleList(FiLMLayer(w) for _ in range(n) if self.use_film)
        self.film_generator = _mlp([cond, 256, 2 * n * w], None) if self.use_film else nn.Identity()
        self.hidden = nn.ModuleList(nn.Sequential(nn.Linear(w, w), nn.LayerNorm(w), nn.ReLU())
                                    for _ in range(n) if not self.use_film)
        self.head = _mlp([w, 64, 1], None)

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
    def decode(self, c: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """``(B, Q)`` SDF at ``queries (B, Q, 3)`` under condition ``c (B, cond)``."""
        if not self.use_film:
            h = self.input(torch.cat([queries, c[:, None, :].expand(-1, queries.shape[1], -1)], dim=2))
            for layer in self.hidden:
                h = layer(h)
            return self.head(h).squeeze(-1)
        h = self.input(queries)
        film = self.film_generator(c).view(c.shape[0], -1, 2, self.width)
        for i, layer in enumerate(self.film):
            h = layer(h, film[:, None, i, 0], film[:, None, i, 1])
        return self.head(h).squeeze(-1)

    def aux_points(self, z: torch.Tensor) -> torch.Tensor:
        """``(B, 256, 3)`` points decoded from the shape code (the Chamfer auxiliary task)."""
        return self.aux_decoder(z).view(z.shape[0], self.aux_count, 3)

    def forward(self, keypoints: torch.Tensor, surface: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        c, _ = self.encode(keypoints, surface)
        return self.decode(c, queries)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
