"""``export`` for every shipped learned method: a checkpoint's ``format`` picks its exporter.

PoseFiLM (:mod:`baselines.posefilm.export`) and SkelShell (:mod:`baselines.skelshell.export`)
export to TorchScript and ONNX graphs of everything between observation and SDF; the ONNX ones
run with ``runtime/onnx_sdf.py`` (numpy and ONNX Runtime only).
"""

from __future__ import annotations

from pathlib import Path

import torch

from baselines.posefilm import export as posefilm_export
from baselines.posefilm.method import WEIGHTS_DIR as POSEFILM_WEIGHTS
from baselines.posefilm.train import CHECKPOINT_FORMAT as POSEFILM_FORMAT
from baselines.skelshell.export import export_skelshell
from baselines.skelshell.method import WEIGHTS_DIR as SKELSHELL_WEIGHTS
from baselines.skelshell.train import CHECKPOINT_FORMAT as SKELSHELL_FORMAT
from core.errors import UserError

GRAPH_FORMATS = ("torchscript", "onnx")
WEIGHTS_DIRS = (POSEFILM_WEIGHTS, SKELSHELL_WEIGHTS)
EXPORTERS = {POSEFILM_FORMAT: posefilm_export.export_model, SKELSHELL_FORMAT: export_skelshell}


def find_checkpoint(name: str, flag: str = "--checkpoint PATH or a shipped name") -> Path:
    """A path, or the name of a shipped checkpoint of any method (with or without ``.pt``)."""
    path = Path(name)
    for shipped in (d / n for d in WEIGHTS_DIRS for n in (name, f"{name}.pt")):
        if not path.exists() and shipped.is_file():
            path = shipped
    if not path.exists():
        names = sorted(p.name for d in WEIGHTS_DIRS for p in d.glob("*.pt"))
        raise UserError(f"checkpoint {name} not found (shipped ones: {', '.join(names)}); pass {flag} "
                        "(python cli.py train writes RUN_DIR/best.pt)")
    return path


def checkpoint_format(path: Path) -> str:
    """The ``format`` a checkpoint declares; a clear error for an unreadable or foreign file."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise UserError(f"checkpoint {path} is unreadable ({type(exc).__name__}: {exc})") from None
    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if fmt not in EXPORTERS:
        raise UserError(f"{path} is not a checkpoint export knows (format {fmt!r}; known: {', '.join(EXPORTERS)})")
    return fmt


def export_graph(checkpoint: Path, fmt: str, out: Path) -> Path:
    """Write ``checkpoint`` (any method's) as a TorchScript or ONNX graph at ``out``."""
    if fmt not in GRAPH_FORMATS:
        raise UserError(f"unknown export format {fmt!r}; choose one of: {', '.join(GRAPH_FORMATS)}")
    if fmt == "onnx":
        try:
            import onnx  # noqa: F401
        except ImportError:
            raise UserError("ONNX export needs the onnx package: pip install 'humansdf-bench[robot]'") from None
    return EXPORTERS[checkpoint_format(checkpoint)](checkpoint, fmt, out)
