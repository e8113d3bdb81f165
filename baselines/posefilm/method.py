"""``posefilm``: the trained network behind the SDFMethod interface (sensor track).

``prepare`` centres the frame on its pelvis and encodes it once (PointNet, keypoint MLP,
fusion, FiLM generator); ``query`` decodes batches of points under ``torch.inference_mode``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from baselines.base import Observation, SDFMethod
from baselines.posefilm.model import PELVIS, centre_on_pelvis, parameter_count
from baselines.posefilm.train import load_checkpoint, model_from_checkpoint
from generators.errors import UserError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SHIPPED = "posefilm-synthetic.pt"
PRECISIONS = ("fp32", "bf16")


def resolve_checkpoint(name: str) -> Path:
    """A path, or the name of a checkpoint shipped in ``baselines/posefilm/weights/``."""
    path = Path(name)
    if not path.exists() and (WEIGHTS_DIR / name).exists():
        path = WEIGHTS_DIR / name
    if not path.exists():
        raise UserError(f"PoseFiLM checkpoint {name} not found (shipped ones: "
                        f"{', '.join(p.name for p in sorted(WEIGHTS_DIR.glob('*.pt'))) or 'none'}); "
                        "pass --param checkpoint=PATH (python cli.py train writes RUN_DIR/best.pt)")
    return path


class PoseFiLMMethod(SDFMethod):
    """PoseFiLM-SDF from a checkpoint; ``precision="bf16"`` decodes under bf16 autocast."""

    name = "posefilm"
    inputs = frozenset({"keypoints", "surface_points"})
    devices = ("cpu", "cuda")

    def __init__(self, checkpoint: str = SHIPPED, precision: str = "fp32", batch: int = 65536,
                 device: str = "cpu") -> None:
        super().__init__(device)
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.checkpoint, self.precision, self.batch = checkpoint, precision, batch
        path = resolve_checkpoint(checkpoint)
        self.model = model_from_checkpoint(load_checkpoint(path), path).to(device)
        self.version = f"1+{self.model.config.variant}"

    def parameter_count(self) -> int:
        return parameter_count(self.model)

    def _autocast(self):
        return torch.autocast(device_type=self.device, dtype=torch.bfloat16, enabled=self.precision == "bf16")

    @torch.inference_mode()
    def prepare(self, obs: Observation) -> tuple[torch.Tensor, torch.Tensor]:
        kp = torch.as_tensor(np.asarray(obs.keypoints, np.float32), device=self.device)[None]
        surf = torch.as_tensor(np.asarray(obs.surface_points, np.float32), device=self.device)[None]
        with self._autocast():
            c, _ = self.model.encode(*centre_on_pelvis(kp, surf)[:2])
        return c, kp[:, PELVIS:PELVIS + 1]

    @torch.inference_mode()
    def query(self, state, points: np.ndarray) -> np.ndarray:
        c, origin = state
        q = torch.as_tensor(np.asarray(points, np.float32), device=self.device)[None] - origin
        out = []
        with self._autocast():
            for b in range(0, q.shape[1], self.batch):
                out.append(self.model.decode(c, q[:, b:b + self.batch]).float())
        return torch.cat(out, dim=1)[0].cpu().numpy()
