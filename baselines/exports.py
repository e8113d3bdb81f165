"""``export`` for every shipped learned method: a checkpoint's ``format`` picks its exporter.

PoseFiLM (:mod:`baselines.posefilm.export`) and SkelShell (:mod:`baselines.skelshell.export`)
export to TorchScript and ONNX graphs of everything between observation and SDF; the ONNX ones
run with ``runtime/onnx_sdf.py`` (numpy and ONNX Runtime only).
"""

from __future__ import annotations

from pathlib import Path

from baselines.posefilm import export as posefilm_export
from baselines.posefilm.method import WEIGHTS_DIR as POSEFILM_WEIGHTS
from baselines.posefilm.train import CHECKPOINT_FORMAT as POSEFILM_FORMAT
from baselines.skelshell.export import export_skelshell
from baselines.skelshell.method import WEIGHTS_DIR as SKELSHELL_WEIGHTS
from baselines.skelshell.train import CHECKPOINT_FORMAT as SKELSHELL_FORMAT
from baselines.training import read_checkpoint, resolve_checkpoint
from core.errors import UserError

GRAPH_FORMATS = ("torchscript", "onnx")
WEIGHTS_DIRS = (POSEFILM_WEIGHTS, SKELSHELL_WEIGHTS)
EXPORTERS = {POSEFILM_FORMAT: posefilm_export.export_model, SKELSHELL_FORMAT: export_skelshell}


def find_checkpoint(name: str, flag: str = "--checkpoint PATH or a shipped name") -> Path:
    """A path, or the name of a shipped checkpoint of any learned method (with or without ``.pt``)."""
    return resolve_checkpoint(name, WEIGHTS_DIRS, "learned-method", flag)


def checkpoint_format(path: Path) -> str:
    """The ``format`` a checkpoint declares, one :data:`EXPORTERS` knows; a clear error otherwise."""
    return read_checkpoint(path, tuple(EXPORTERS), "learned-method")["format"]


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
