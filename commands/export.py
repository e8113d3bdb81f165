"""``python cli.py export``: its arguments and its handler."""

from __future__ import annotations

import json
from pathlib import Path

NAME = "export"
HELP = "export a learned method's checkpoint (PoseFiLM, SkelShell): TorchScript or ONNX graph, or fp16 weights"


def add_arguments(parser) -> None:
    parser.add_argument("--checkpoint", required=True, help="a checkpoint path (RUN_DIR/best.pt) or a shipped name")
    parser.add_argument("--format", required=True, choices=("weights", "torchscript", "onnx"),
                        help="torchscript/onnx: one-call graph (keypoints, confidence, surface, cameras, queries) -> "
                             "sdf, run by runtime/onnx_sdf.py; weights: small fp16 PoseFiLM checkpoint (+ training "
                             "summary)")
    parser.add_argument("--out", help="file to write (default: beside the checkpoint, .ts or .onnx)")


def run(args) -> int:
    from baselines.exports import checkpoint_format, export_graph, find_checkpoint
    from baselines.posefilm.export import export_weights
    from baselines.posefilm.train import CHECKPOINT_FORMAT
    from core.errors import UserError

    checkpoint = find_checkpoint(args.checkpoint)
    suffix = {"onnx": ".onnx", "torchscript": ".ts", "weights": ".fp16.pt"}[args.format]
    out = Path(args.out) if args.out else checkpoint.with_suffix(suffix)
    if args.format == "weights":
        if checkpoint_format(checkpoint) != CHECKPOINT_FORMAT:
            raise UserError(f"{checkpoint} is not a PoseFiLM checkpoint: --format weights makes PoseFiLM's fp16 "
                            "copy; export it as torchscript or onnx")
        record = checkpoint.parent / "training.json"
        print(export_weights(checkpoint, out, json.loads(record.read_text()) if record.exists() else None))
    else:
        print(export_graph(checkpoint, args.format, out))
    return 0
