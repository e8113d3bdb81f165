"""SkelShell exported: TorchScript and ONNX graphs of everything between observation and SDF.

:class:`SkelShellSDF` is one call, ``(keypoints, confidence, surface, camera_poses,
camera_intrinsics, queries) -> sdf``, that does what the harness's ``skelshell`` does in
:func:`baselines.skelshell.features.frame_state`, :func:`~baselines.skelshell.features.query_features`
and :class:`baselines.skelshell.model.FoldedNet`: the missing keypoints filled, the capsules, the
body frame, what the observed points say of each capsule, the cameras' coarse depth maps, the
``k`` nearest observed points (exhaustively: a KD-tree does not live in a graph, and 2,048 points
are few), the per-query features and the network. Keypoint arithmetic runs in float64 as the
harness's does; the rest in float32.

Inputs (metres, world frame): ``keypoints (32, 3)`` (NaN where the estimator gave none),
``confidence (32,)``, ``surface (S, 3)``, ``camera_poses (C, 4, 4)`` world from camera (OpenCV
axes; ``C = 0`` under ``ideal``), ``camera_intrinsics (C, 8)`` fx, fy, cx, cy (pixels), z_min,
z_max (metres), width, height (pixels), ``queries (N, 3)``; every count is dynamic.
``runtime/onnx_sdf.py`` runs the ONNX file with numpy and ONNX Runtime only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from baselines.capsules import RADIUS_FRACTIONS
from baselines.geometry import (BODY_SEGMENTS, HEAD, KEYPOINT_PARENTS, L_ANKLE, L_HIP, L_KNEE, NECK, PELVIS, R_ANKLE,
                                R_HIP, R_KNEE, SPINE1, SPINE2, SPINE3)
from baselines.keypoint_graph import fill_missing
from baselines.skelshell.features import CAPSULES, CELL_PX, FIT_CLIP, FIT_STRIDE, FREE_CLIP, SCALE
from baselines.skelshell.model import FoldedNet, SkelShellNet
from baselines.skelshell.train import load_checkpoint, model_from_checkpoint
from core.errors import UserError

INPUT_NAMES = ("keypoints", "confidence", "surface", "camera_poses", "camera_intrinsics", "queries")
CANDIDATES = 4           # nearest-point candidates beyond k ranked by the fast distance, then ranked exactly
ONNX_OPSET = 17


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise cross product of ``(..., 3)`` tensors (``torch.cross`` has no ONNX form)."""
    return torch.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                        a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], dim=-1)


def _unit(v: torch.Tensor, floor: float) -> torch.Tensor:
    return v / torch.clamp(torch.sqrt((v * v).sum(dim=-1, keepdim=True)), min=floor)


class SkelShellSDF(nn.Module):
    """``forward(keypoints, confidence, surface, camera_poses, camera_intrinsics, queries) -> (N,)``
    SDF in metres; the module docstring lists the inputs."""

    def __init__(self, model: SkelShellNet) -> None:
        super().__init__()
        folded = FoldedNet(model)
        self.k = model.config.neighbours
        # The features' constants as attributes: TorchScript sees no globals.
        self.fit_stride, self.fit_clip, self.cell, self.free_clip = FIT_STRIDE, FIT_CLIP, float(CELL_PX), FREE_CLIP
        self.scale, self.capsules, self.candidates = SCALE, CAPSULES, CANDIDATES
        self.register_buffer("query_weight", folded.query_weight.clone())
        self.register_buffer("capsule_weight", folded.capsule_weight.clone())
        self.register_buffer("first_bias", folded.first_bias.clone())
        self.hidden = nn.ModuleList()
        for w, b in zip(folded.weights[:-1], folded.biases[:-1]):
            layer = nn.Linear(w.shape[0], w.shape[1])
            layer.weight.data, layer.bias.data = w.T.contiguous().clone(), b.clone()
            self.hidden.append(layer)
        self.register_buffer("head_weight", folded.weights[-1].clone())
        self.register_buffer("head_bias", folded.biases[-1].clone())
        self.register_buffer("starts", torch.tensor([a for a, _ in BODY_SEGMENTS]))
        self.register_buffer("ends", torch.tensor([b for _, b in BODY_SEGMENTS]))
        self.register_buffer("radius_fractions", torch.from_numpy(np.asarray(RADIUS_FRACTIONS, np.float64)))
        self.parents, self.pelvis = list(KEYPOINT_PARENTS), PELVIS   # attributes: TorchScript sees no globals
        self.neck, self.l_hip, self.r_hip = NECK, L_HIP, R_HIP
        self.register_buffer("left_leg", torch.tensor([L_ANKLE, L_KNEE, L_HIP, PELVIS]))
        self.register_buffer("right_leg", torch.tensor([R_ANKLE, R_KNEE, R_HIP, PELVIS]))
        self.register_buffer("spine", torch.tensor([PELVIS, SPINE1, SPINE2, SPINE3, NECK, HEAD]))

    def _chain(self, keypoints: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """The length of the keypoint chain ``idx``, as :func:`baselines.geometry.stature` adds it."""
        d = keypoints[idx[1:]] - keypoints[idx[:-1]]
        return torch.sqrt((d * d).sum(dim=1)).sum()

    def _capsules(self, x: torch.Tensor, a: torch.Tensor, ab: torch.Tensor, radii: torch.Tensor):
        """:func:`baselines.skelshell.features.capsule_distances`, operation for operation."""
        ab2 = torch.clamp((ab * ab).sum(dim=1), min=1e-12)
        xa = x @ ab.T - (a * ab).sum(dim=1)
        t = torch.clamp(xa / ab2, 0.0, 1.0)
        xa2 = (x * x).sum(dim=1)[:, None] - (2 * x) @ a.T + (a * a).sum(dim=1)
        sdf = torch.sqrt(torch.clamp(xa2 - 2 * t * xa + t * t * ab2, min=0.0)) - radii
        j = torch.argmin(sdf, dim=1)
        tj = t.gather(1, j[:, None])[:, 0]
        radial = x - (a[j] + tj[:, None] * ab[j])
        return sdf, j, sdf.gather(1, j[:, None])[:, 0], _unit(radial, 1e-6), tj

    def _fit(self, points: torch.Tensor, a: torch.Tensor, ab: torch.Tensor, radii: torch.Tensor,
             frame: torch.Tensor) -> torch.Tensor:
        """:func:`baselines.skelshell.features.capsule_fit` (sums in float64, as ``np.bincount``)."""
        sample = points[::self.fit_stride]
        _, j, excess, u, _ = self._capsules(sample, a, ab, radii)
        excess = torch.clamp(excess, -self.fit_clip, self.fit_clip)
        onehot = (j[:, None] == torch.arange(self.capsules, device=j.device)[None, :]).to(torch.float64)
        count = onehot.sum(dim=0).to(torch.float32)
        per = torch.clamp(count, min=1.0).to(torch.float64)
        moved = (u * excess[:, None]) @ frame.T
        sums = onehot.T @ torch.cat([excess[:, None], moved], dim=1).to(torch.float64)
        share = count * self.capsules / torch.clamp(count.sum(), min=1.0)
        return torch.cat([(sums / per[:, None]).to(torch.float32), share[:, None]], dim=1)

    def _cells(self, world: torch.Tensor, rotation: torch.Tensor, centre: torch.Tensor, intrinsics: torch.Tensor,
               z_min: torch.Tensor, z_max: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor):
        """Per camera (``C``) and point: depth along the optical axis and the cell (row-major), and
        whether it falls in the view and range (``camera_kernels.pixel_cell``)."""
        local = torch.matmul(world[None, :, :] - centre[:, None, :], rotation)            # (C, M, 3)
        z = local[..., 2]
        fx, fy, cx, cy = (intrinsics[:, c:c + 1] for c in range(4))
        col = torch.floor((fx * local[..., 0] / z + cx) / self.cell)
        row = torch.floor((fy * local[..., 1] / z + cy) / self.cell)
        valid = (z > z_min) & (z < z_max) & (col >= 0) & (col < cols[:, None]) & (row >= 0) & (row < rows[:, None])
        cell = torch.where(valid, row, torch.zeros_like(row)) * cols[:, None] + torch.where(valid, col, torch.zeros_like(col))
        return z, cell.to(torch.int64), valid

    def forward(self, keypoints: torch.Tensor, confidence: torch.Tensor, surface: torch.Tensor,
                camera_poses: torch.Tensor, camera_intrinsics: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        # The frame (features.frame_state): keypoint arithmetic in float64, as the harness's.
        kp = fill_missing(keypoints.to(torch.float64), self.parents, self.pelvis)
        a64, b64 = kp[self.starts], kp[self.ends]
        a, ab = a64.to(torch.float32), (b64 - a64).to(torch.float32)
        legs = (self._chain(kp, self.left_leg) + self._chain(kp, self.right_leg)) / 2
        radii = (self.radius_fractions * (1.07 * (legs + self._chain(kp, self.spine)))).to(torch.float32)
        up = _unit(kp[self.neck] - kp[self.pelvis], 1e-9)
        left = kp[self.l_hip] - kp[self.r_hip]
        left = _unit(left - (left * up).sum() * up, 1e-9)
        frame = torch.stack([_cross(left, up), left, up]).to(torch.float32)
        points = surface.to(torch.float32)
        fit = self._fit(points, a, ab, radii, frame)
        conf = confidence.to(torch.float32)
        cams = torch.ones_like(camera_poses[:, 0, 0]).sum().clamp(max=1.0) + torch.zeros(self.capsules, 1)   # 1: some camera
        table = torch.cat([torch.eye(self.capsules), self.scale * radii[:, None], torch.minimum(conf[self.starts], conf[self.ends])[:, None],
                           self.scale * fit[:, :4], fit[:, 4:], cams], dim=1)
        bias = table @ self.capsule_weight + self.first_bias
        # The cameras: each point's cell of each camera's coarse depth map (camera_kernels.depth_cells).
        rotation, centre = camera_poses[:, :3, :3].to(torch.float32), camera_poses[:, :3, 3].to(torch.float32)
        intr = camera_intrinsics.to(torch.float32)
        rows, cols = torch.ceil(intr[:, 7] / self.cell), torch.ceil(intr[:, 6] / self.cell)
        z, cell, valid = self._cells(points, rotation, centre, intr, torch.full_like(intr[:, 4:5], 1e-6),
                                     torch.full_like(intr[:, 5:6], float("inf")), rows, cols)
        # The queries (features.query_features, kernels.query_rows).
        x = queries.to(torch.float32)
        sdf, j, s1, u, tj = self._capsules(x, a, ab, radii)
        s2 = sdf.scatter(1, j[:, None], float("inf")).min(dim=1).values
        fast = (x * x).sum(dim=1)[:, None] - (2 * x) @ points.T + (points * points).sum(dim=1)[None, :]
        candidates = torch.topk(fast, self.k + self.candidates, dim=1, largest=False).indices
        diff = x[:, None, :] - points[candidates]
        exact, order = torch.topk((diff * diff).sum(dim=2), self.k, dim=1, largest=False)
        idx = candidates.gather(1, order)
        dist = torch.sqrt(exact)
        off = x[:, None, :] - points[idx]                                               # (N, k, 3)
        n = _unit(_cross(points[idx[:, 1]] - points[idx[:, 0]], points[idx[:, 2]] - points[idx[:, 0]]), 1e-9)
        facing = (n * u).sum(dim=1)
        plane = (off[:, 0] * n).sum(dim=1)
        # Free space: a query's depth less the nearest observed depth of its cell (the depth map's
        # value, found by matching cells: the map is never built), most negative over the cameras.
        qz, qcell, qvalid = self._cells(x, rotation, centre, intr, intr[:, 4:5], intr[:, 5:6], rows, cols)
        same = (qcell[:, :, None] == cell[:, None, :]) & valid[:, None, :]                # (C, N, M)
        observed = torch.where(same, z[:, None, :], torch.full_like(z[:, None, :], float("inf"))).min(dim=2).values
        free = torch.cat([torch.where(qvalid, qz - observed, torch.full_like(qz, float("inf"))),
                          torch.full_like(x[None, :, 0], float("inf"))]).min(dim=0).values
        free = torch.where(cams[0] > 0, free, torch.zeros_like(free))
        empty = torch.cat([qvalid & torch.isinf(observed), torch.zeros_like(x[None, :, 0], dtype=torch.bool)]).any(dim=0)
        values = torch.cat([self.scale * s1[:, None], self.scale * s2[:, None], tj[:, None], u @ frame.T, self.scale * dist,
                            self.scale * (off @ frame.T).reshape(-1, 3 * self.k), self.scale * (off * u[:, None, :]).sum(dim=2),
                            self.scale * torch.where(facing < 0, -plane, plane)[:, None], facing.abs()[:, None],
                            self.scale * torch.clamp(free, -self.free_clip, self.free_clip)[:, None],
                            empty.to(torch.float32)[:, None]], dim=1)
        # The folded network (model.FoldedNet) and the blend (model.blend).
        h = torch.addmm(bias[j], values, self.query_weight).relu()
        for layer in self.hidden:
            h = layer(h).relu()
        out = torch.addmm(self.head_bias, h, self.head_weight)
        gate = 1 / (1 + torch.exp(-out[:, 1]))
        return gate * (torch.tanh(out[:, 0]) * dist[:, 0] + out[:, 2] / self.scale) + (1 - gate) * (s1 + out[:, 3] / self.scale)


def example_inputs(queries: int = 1000, cameras: int = 1, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Inputs of the right kinds for tracing (a body-sized cloud of points, ``cameras`` cameras 2 m away)."""
    g = torch.Generator().manual_seed(seed)
    pose = torch.eye(4).repeat(cameras, 1, 1)
    pose[:, :3, :3] = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    pose[:, 1, 3] = -2.0
    intrinsics = torch.tensor([[500.0, 500.0, 320.0, 288.0, 0.25, 5.0, 640.0, 576.0]]).repeat(cameras, 1)
    return (torch.randn(32, 3, generator=g) * 0.3, torch.ones(32), torch.randn(2048, 3, generator=g) * 0.3, pose,
            intrinsics, torch.randn(queries, 3, generator=g))


def export_skelshell(checkpoint: Path, fmt: str, out: Path) -> Path:
    """Write the SkelShell ``checkpoint`` as a TorchScript (``torch.jit.load``) or ONNX file with
    the inputs :data:`INPUT_NAMES` and one output, ``sdf``."""
    model = model_from_checkpoint(load_checkpoint(checkpoint))
    if model.config.memory_features:
        raise UserError(f"{checkpoint} is a temporal SkelShell's: its answer rests on the points it remembers across "
                        "frames, which one graph of a frame's inputs does not hold; export its per-frame parent "
                        "(docs/streaming.md)")
    module = SkelShellSDF(model).eval().requires_grad_(False)
    out.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        if fmt == "torchscript":
            torch.jit.save(torch.jit.script(module), str(out))
        else:
            dynamic = {"keypoints": {}, "confidence": {}, "surface": {0: "s"}, "camera_poses": {0: "c"},
                       "camera_intrinsics": {0: "c"}, "queries": {0: "n"}, "sdf": {0: "n"}}
            torch.onnx.export(module, example_inputs(), str(out), input_names=list(INPUT_NAMES), output_names=["sdf"],
                              dynamic_axes=dynamic, opset_version=ONNX_OPSET, dynamo=False)
    return out
