"""``python cli.py export``: its arguments and its handler."""

from __future__ import annotations

import json
from pathlib import Path

NAME = "export"
HELP = "export a PoseFiLM checkpoint: fp16 weights to ship, TorchScript or ONNX"


def add_arguments(parser) -> None:
    parser.add_argument("--checkpoint", required=True, help="a checkpoint path (RUN_DIR/best.pt) or a shipped name")
    parser.add_argument("--format", required=True, choices=("weights", "torchscript", "onnx"),
                        help="weights: small fp16 checkpoint (+ training summary); torchscript/onnx: one-call model "
                             "(keypoints, surface, queries) -> sdf")
    parser.add_argument("--out", help="file to write (default: beside the checkpoint, .ts or .onnx)")


def run(args) -> int:
    from baselines.posefilm.export import export_model, export_weights
    from baselines.posefilm.method import resolve_checkpoint

    checkpoint = resolve_checkpoint(args.checkpoint, flag="--checkpoint PATH or a shipped name")
    suffix = {"onnx": ".onnx", "torchscript": ".ts", "weights": ".fp16.pt"}[args.format]
    out = Path(args.out) if args.out else checkpoint.with_suffix(suffix)
    if args.format == "weights":
        record = checkpoint.parent / "training.json"
        print(export_weights(checkpoint, out, json.loads(record.read_text()) if record.exists() else None))
    else:
        print(export_model(checkpoint, args.format, out))
    return 0
