"""Files of a training run, for every learned method: checkpoints (atomic writes, reads with
one-line errors, names resolved against a method's shipped ``weights/`` folder) and the
per-epoch log."""

from __future__ import annotations

import csv
import io
from dataclasses import fields
from pathlib import Path

import torch

from generators.errors import UserError
from generators.writer import atomic_write


def save_checkpoint(path: Path, obj: dict) -> None:
    """``torch.save`` of ``obj`` to ``path``, atomically (temp file + rename)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    atomic_write(Path(path), buffer.getvalue())


def read_checkpoint(path: Path, fmt: str, kind: str) -> dict:
    """The checkpoint at ``path`` whose ``format`` is ``fmt``; a clear error for a missing,
    unreadable or foreign file (``kind`` names the method in it)."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise UserError(f"checkpoint {path} does not exist") from None
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise UserError(f"checkpoint {path} is unreadable ({type(exc).__name__}: {exc}); is it a {kind} checkpoint?") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != fmt:
        raise UserError(f"{path} is not a {kind} checkpoint (format {ckpt.get('format') if isinstance(ckpt, dict) else None!r}, "
                        f"expected {fmt!r})")
    return ckpt


def resolve_checkpoint(name: str, weights_dir: Path, kind: str) -> Path:
    """A path, or the name of a checkpoint shipped in ``weights_dir``."""
    path = Path(name)
    if not path.exists() and (weights_dir / name).exists():
        path = weights_dir / name
    if not path.exists():
        raise UserError(f"{kind} checkpoint {name} not found (shipped ones: "
                        f"{', '.join(p.name for p in sorted(weights_dir.glob('*.pt'))) or 'none'}); "
                        "pass --param checkpoint=PATH (python cli.py train writes RUN_DIR/best.pt)")
    return path


def write_log(path: Path, rows: list[dict], columns: tuple[str, ...]) -> None:
    """``rows`` as CSV with ``columns`` (others ignored, missing ones empty), atomically."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(Path(path), out.getvalue().encode())


def config_from_dict(cls, d: dict, nested: dict, kind: str):
    """The config dataclass ``cls`` from a JSON object ``d``; keys in ``nested`` are built with
    the class they map to. Unknown keys and bad values raise one :class:`UserError` line."""
    known = {f.name for f in fields(cls)}
    unknown = set(d) - known
    if unknown:
        raise UserError(f"unknown {kind} config keys: {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
    try:
        return cls(**{k: nested[k](**v) if k in nested else v for k, v in d.items()})
    except (TypeError, ValueError) as exc:
        raise UserError(f"bad {kind} config: {exc}") from None
