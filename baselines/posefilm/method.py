"""``posefilm``: the trained network behind the SDFMethod interface (sensor track).

``prepare`` centres the frame on its pelvis and encodes it once (PointNet, with its
BatchNorms folded, keypoint MLP, fusion, FiLM generator); ``query`` decodes batches of points under ``torch.inference_mode``.

Inference paths (the record's ``method.params`` say which ran): ``precision`` ``fp32`` or
``bf16`` (the decoder's hidden layers under bf16 autocast, on the bf16 matrix units of the
CPU or GPU; the encoder, run once per frame, the input layer and the head stay fp32), and ``compiled`` (the encoder
and decoder through ``torch.compile``, which fuses each FiLM layer's LayerNorm, scale, shift
and ReLU; the decoder is compiled for dynamic query counts, once per method instance, on the
first call, so it is paid in the harness's warm-up).
For the ``local`` variant ``prepare`` also builds the frame's oriented point cloud and
``query`` computes each point's local features before decoding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from baselines.base import SDFMethod
from baselines.geometry import fill_missing_keypoints
from baselines.posefilm.local_features import frame_cloud, local_features
from baselines.posefilm.model import PELVIS, FoldedPointNet, centre_on_pelvis, parameter_count
from baselines.posefilm.train import load_checkpoint, model_from_checkpoint, neighbours
from baselines.training import resolve_checkpoint as find_checkpoint
from core.types import Observation

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SHIPPED = "posefilm-synthetic.pt"
PRECISIONS = ("fp32", "bf16")


def resolve_checkpoint(name: str, flag: str = "--param checkpoint=PATH") -> Path:
    """A path, or the name of a checkpoint shipped in ``baselines/posefilm/weights/``."""
    return find_checkpoint(name, WEIGHTS_DIR, "PoseFiLM", flag)


class PoseFiLMMethod(SDFMethod):
    """PoseFiLM-SDF from a checkpoint, run along the inference path that ``precision`` and ``compiled`` pick."""

    name = "posefilm"
    inputs = frozenset({"keypoints", "surface_points"})
    devices = ("cpu", "cuda")

    def __init__(self, checkpoint: str = SHIPPED, precision: str = "fp32", compiled: bool = False,
                 batch: int = 65536, device: str = "cpu") -> None:
        super().__init__(device)
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.checkpoint, self.precision, self.compiled, self.batch = checkpoint, precision, compiled, batch
        path = resolve_checkpoint(checkpoint)
        ckpt = load_checkpoint(path)
        self.model = model_from_checkpoint(ckpt, path).to(device)
        self._training_data = {"observation": "ideal", **ckpt["dataset"]}   # checkpoints before profiles saw ideal
        self._parameters = parameter_count(self.model)
        self.model.pointnet = FoldedPointNet(self.model.pointnet).to(device)
        self._encode, self._decode = self.model.encode, self._decode_eager
        if compiled:
            self._encode = torch.compile(self.model.encode, dynamic=False)
            self._decode = torch.compile(self._decode_eager, dynamic=True)
        self.version = f"1+{self.model.config.variant}"
        self.neighbours = neighbours(self.model.config)

    def parameter_count(self) -> int:
        return self._parameters

    def training_data(self) -> dict:
        """The checkpoint's training split (:func:`dataset.reader.split_identity`) and the
        observation profile it trained on."""
        return self._training_data

    def _autocast(self):
        return torch.autocast(device_type=self.device, dtype=torch.bfloat16, enabled=self.precision == "bf16")

    def _decode_eager(self, cond: torch.Tensor, q: torch.Tensor, local: torch.Tensor | None) -> torch.Tensor:
        """The decoder with only its hidden layers under ``precision``: the input layer and the
        head stay fp32 (bf16 coordinates would be rounded to 2-4 mm, and so would the SDF)."""
        h = self.model.embed(cond, q, local)
        with self._autocast():
            h = self.model.hidden_layers(cond, h)
        return self.model.output(h.float(), local)

    @torch.inference_mode()
    def prepare(self, obs: Observation) -> tuple:
        """``(cond, pelvis, cloud)``: the decoder's per-frame condition (FiLM parameters), the
        frame's origin and (``local``) its point cloud."""
        keypoints = fill_missing_keypoints(obs.keypoints)
        kp = torch.tensor(keypoints.astype(np.float32), device=self.device)[None]
        surf = torch.tensor(np.asarray(obs.surface_points, np.float32), device=self.device)[None]
        c, _ = self._encode(*centre_on_pelvis(kp, surf)[:2])
        c = self.model.condition(c)
        cloud = frame_cloud(obs.surface_points, keypoints) if self.neighbours else None
        return c, kp[:, PELVIS:PELVIS + 1], cloud

    @torch.inference_mode()
    def query(self, state, points: np.ndarray) -> np.ndarray:
        c, origin, cloud = state
        points = np.asarray(points, np.float32)
        q = torch.tensor(points, device=self.device)[None] - origin
        out = []
        for b in range(0, q.shape[1], self.batch):
            local = None if cloud is None else torch.as_tensor(
                local_features(cloud, points[b:b + self.batch], self.neighbours), device=self.device)[None]
            out.append(self._decode(c, q[:, b:b + self.batch], local))
        return torch.cat(out, dim=1)[0].cpu().numpy()

    def gradient(self, state, points: np.ndarray) -> np.ndarray:
        """By autograd through the eager decoder (fp32, the condition held fixed); the ``local``
        variant's features are numpy, so it takes the default central differences."""
        c, origin, cloud = state
        if cloud is not None:
            return super().gradient(state, points)
        c, origin = c.clone(), origin.clone()          # prepare's tensors are inference tensors
        out = []
        for b in range(0, len(points), self.batch):
            q = (torch.tensor(np.asarray(points[b:b + self.batch], np.float32), device=self.device)[None]
                 - origin).requires_grad_(True)
            with torch.enable_grad():
                sdf = self.model.output(self.model.hidden_layers(c, self.model.embed(c, q, None)), None)
                (grad,) = torch.autograd.grad(sdf.sum(), q)
            out.append(grad[0])
        return torch.cat(out).cpu().numpy().astype(np.float32)
