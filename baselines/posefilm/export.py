"""Exports of a trained PoseFiLM: a small fp16 checkpoint to ship, and TorchScript / ONNX
models for robot stacks (one call: keypoints, surface points, queries -> SDF)."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from baselines.geometry import KEYPOINT_PARENTS, PELVIS
from baselines.keypoint_graph import fill_missing
from baselines.posefilm.model import PoseFiLM
from baselines.posefilm.train import CHECKPOINT_FORMAT, load_checkpoint, model_from_checkpoint
from baselines.training import save_checkpoint
from core.errors import UserError

FORMATS = ("torchscript", "onnx")


def export_weights(checkpoint: Path, out: Path, training: dict | None = None) -> Path:
    """``checkpoint``'s weights as fp16 with its model config, dataset identity and (optionally)
    a summary of its ``training`` record: what ``baselines/posefilm/weights/`` ships."""
    ckpt = load_checkpoint(checkpoint)
    small = {"format": CHECKPOINT_FORMAT, "model_config": ckpt["model_config"], "train_config": ckpt["train_config"],
             "dataset": ckpt["dataset"], "state_dict": {k: (v.half() if v.is_floating_point() else v)
                                                        for k, v in ckpt["state_dict"].items()}}
    if training is not None:
        small["training"] = {k: training[k] for k in ("epochs", "steps", "seconds", "best", "parameter_count")}
    out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out, small)
    return out


class SingleFrameSDF(nn.Module):
    """``forward(keypoints (32, 3), surface (2048, 3), queries (N, 3)) -> sdf (N,)``, metres, world
    frame: what the harness's ``posefilm`` does between observation and SDF, in one call (the
    missing keypoints filled as :func:`baselines.keypoint_graph.fill_missing` says, the centring on the pelvis, the
    encoding and the decoding). Keypoints an estimator did not give are NaN, as the datasets
    store them."""

    def __init__(self, model: PoseFiLM) -> None:
        super().__init__()
        self.model = model.eval()
        self.parents, self.pelvis = list(KEYPOINT_PARENTS), PELVIS   # attributes: TorchScript sees no globals

    def forward(self, keypoints: torch.Tensor, surface: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        keypoints = fill_missing(keypoints, self.parents, self.pelvis)
        origin = keypoints[self.pelvis:self.pelvis + 1]
        c, _ = self.model.encode((keypoints - origin)[None], (surface - origin)[None])
        return self.model.decode(c, (queries - origin)[None])[0]


def example_inputs(queries: int = 1000, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(32, 3, generator=g) * 0.3, torch.randn(2048, 3, generator=g) * 0.3,
            torch.randn(queries, 3, generator=g))


def export_model(checkpoint: Path, fmt: str, out: Path) -> Path:
    """Write ``checkpoint`` as a TorchScript (``torch.jit.load``) or ONNX file (inputs
    ``keypoints, surface, queries``; the query count is dynamic)."""
    if fmt not in FORMATS:
        raise UserError(f"unknown export format {fmt!r}; choose one of: {', '.join(FORMATS)}")
    model = model_from_checkpoint(load_checkpoint(checkpoint), checkpoint)
    if model.local_count:
        raise UserError(f"{checkpoint} is the local variant: its decoder needs KD-tree and winding-number features "
                        "computed outside the network, which a single TorchScript/ONNX graph does not hold; "
                        "export the paper's variants, or run it through baselines.posefilm.method")
    module = SingleFrameSDF(model)
    out.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        if fmt == "torchscript":
            torch.jit.save(torch.jit.script(module), str(out))
        else:
            torch.onnx.export(module, example_inputs(), str(out), input_names=["keypoints", "surface", "queries"],
                              output_names=["sdf"], dynamic_axes={"queries": {0: "n"}, "sdf": {0: "n"}}, dynamo=False)
    return out
