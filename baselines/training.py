"""The training loop's bookkeeping, shared by every learned method (PoseFiLM, SkelShell).

A run directory holds ``last.pt`` (everything to resume, written after every epoch),
``best.pt`` (the weights of the best validation epoch), ``log.csv`` (one row per epoch) and
``training.json`` (the training record). :class:`TrainingRun` owns them: the guards before a
run starts (a device that is there, no run overwritten without ``--resume``), resuming (same
config but for the wall-clock budget, same dataset), the checkpoints, the epoch log, the
divergence guard and the budget. The methods keep their own data, model, loss and steps.
Checkpoints are written atomically and read back with one-line errors; a checkpoint name is
also looked up in a method's shipped ``weights/`` folder."""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

import torch

from core.errors import UserError
from core.files import atomic_write, file_sha256, write_json


def save_checkpoint(path: Path, obj: dict) -> None:
    """``torch.save`` of ``obj`` to ``path``, atomically (temp file + rename)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    atomic_write(Path(path), buffer.getvalue())


def read_checkpoint(path: Path, fmt: str | tuple[str, ...], kind: str) -> dict:
    """The checkpoint at ``path`` whose ``format`` is ``fmt`` (or one of them); a clear error for a
    missing, unreadable or foreign file (``kind`` names the method in it)."""
    formats = (fmt,) if isinstance(fmt, str) else tuple(fmt)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise UserError(f"checkpoint {path} does not exist") from None
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise UserError(f"checkpoint {path} is unreadable ({type(exc).__name__}: {exc}); is it a {kind} checkpoint?") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") not in formats:
        raise UserError(f"{path} is not a {kind} checkpoint (format {ckpt.get('format') if isinstance(ckpt, dict) else None!r}, "
                        f"expected {' or '.join(map(repr, formats))})")
    return ckpt


def resolve_checkpoint(name: str, weights_dir: Path | tuple[Path, ...], kind: str,
                       flag: str = "--param checkpoint=PATH") -> Path:
    """A path, or the name of a checkpoint shipped in ``weights_dir`` (or one of several; with or
    without ``.pt``); the error names ``flag``, the option that takes it where the user gave it."""
    dirs = (weights_dir,) if isinstance(weights_dir, Path) else tuple(weights_dir)
    path = Path(name)
    for shipped in (d / n for d in dirs for n in (name, f"{name}.pt")):
        if not path.exists() and shipped.is_file():
            path = shipped
    if not path.exists():
        names = sorted(p.name for d in dirs for p in d.glob("*.pt"))
        raise UserError(f"{kind} checkpoint {name} not found (shipped ones: {', '.join(names) or 'none'}); "
                        f"pass {flag} (python cli.py train writes RUN_DIR/best.pt)")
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
        config = cls(**{k: nested[k](**v) if k in nested else v for k, v in d.items()})
    except (TypeError, ValueError) as exc:
        raise UserError(f"bad {kind} config: {exc}") from None
    check_values(config, kind)
    return config


# Config numbers that must be above zero; every other number must be zero or more.
POSITIVE = frozenset({"epochs", "batch_size", "queries", "lr", "val_every", "val_frames", "val_queries", "cache_shards",
                      "patience", "grad_clip", "train_frames", "width", "film_layers", "aux_points", "sign_band",
                      "sign_scale"})


def check_values(config, kind: str, where: str = "") -> None:
    """Every field of the config dataclass ``config`` (and of the dataclasses in it) of the type
    its annotation says (``int``, ``float``, ``bool``, ``str``, or ``None`` where allowed), and
    every number finite and at least zero (above zero for :data:`POSITIVE`); one
    :class:`UserError` line naming the first that is not."""
    for f in fields(config):
        value, name, annotation = getattr(config, f.name), f"{where}{f.name}", str(f.type)
        if is_dataclass(value):
            check_values(value, kind, f"{name}.")
            continue
        base = annotation.replace("| None", "").strip()
        if value is None and "None" in annotation or base not in ("int", "float", "bool", "str"):
            continue
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = {"bool": isinstance(value, bool), "str": isinstance(value, str),
              "int": number and isinstance(value, int), "float": number and math.isfinite(value)}[base]
        if not ok:
            raise UserError(f"bad {kind} config: {name} must be a{'n' if base == 'int' else ''} {base}"
                            f"{' or null' if 'None' in annotation else ''}, got {value!r}")
        if number and (value < 0 or (f.name in POSITIVE and value == 0)):
            raise UserError(f"bad {kind} config: {name} must be {'above' if f.name in POSITIVE else 'at least'} 0, "
                            f"got {value}")


RESUME_FREE = ("max_minutes",)      # config keys a resumed run may change: the budget, not the training


class TrainingDiverged(UserError):
    """The loss became NaN or infinite; the last good checkpoint is kept."""


def plain(config: dict) -> dict:
    """``config`` as JSON reads it back (tuples as lists), the form a checkpoint stores."""
    return json.loads(json.dumps(config))


@dataclass
class TrainingRun:
    """One training run in folder ``run``: checkpoints in format ``fmt`` of method ``kind``,
    trained with ``config`` (its ``to_dict()``) on ``dataset`` (the train split's identity and
    the observation profile). ``state`` is what resuming restores: ``epoch``, ``step``,
    ``history`` (the epoch rows), ``best``, ``seconds`` (training time so far) and whatever
    else the method keeps there."""

    run: Path
    fmt: str
    kind: str
    config: dict
    dataset: dict
    log_columns: tuple[str, ...]
    state: dict = field(default_factory=dict)

    @property
    def last(self) -> Path:
        return self.run / "last.pt"

    def check_start(self, device: str, resume: bool) -> None:
        """The guards before any work: a CUDA device is there if asked for, and a finished or
        interrupted run is continued only with ``resume``."""
        if device == "cuda" and not torch.cuda.is_available():
            raise UserError("device cuda: no CUDA GPU is visible to torch; set \"device\": \"cpu\" in the config")
        if self.last.exists() and not resume:
            raise UserError(f"{self.run} already holds a training run; pass --resume to continue it or choose another --out")

    def resume(self, model: torch.nn.Module, optimiser: torch.optim.Optimizer, log) -> None:
        """Load ``last.pt`` into ``model``, ``optimiser`` and :attr:`state` when it exists; it must
        come from the same config (but for :data:`RESUME_FREE`) and the same dataset."""
        if not self.last.exists():
            return
        ckpt = read_checkpoint(self.last, self.fmt, self.kind)
        missing = [k for k in ("train_config", "dataset", "state_dict", "optimizer", "state") if k not in ckpt]
        if missing or "content_hash" not in (ckpt.get("dataset") or {}):
            raise UserError(f"{self.last} lacks {', '.join(missing) or 'its dataset hash'}: it is not a checkpoint to "
                            "resume from (best.pt holds weights only); rerun without --resume into a new --out")
        if _resumable(ckpt["train_config"]) != _resumable(plain(self.config)):
            raise UserError(f"{self.last} was trained with another config; resume with the same --config")
        if ckpt["dataset"]["content_hash"] != self.dataset["content_hash"]:
            raise UserError(f"{self.last} was trained on another dataset (content hash "
                            f"{ckpt['dataset']['content_hash'][:12]}...)")
        try:
            model.load_state_dict(ckpt["state_dict"])
            optimiser.load_state_dict(ckpt["optimizer"])
        except (RuntimeError, ValueError, KeyError) as exc:
            raise UserError(f"{self.last} does not fit this run's model ({str(exc).splitlines()[0]}); "
                            "rerun without --resume into a new --out") from None
        self.state = ckpt["state"]
        log(f"resuming {self.run} after epoch {self.state['epoch']}")

    def clock(self) -> float:
        """A ``time.perf_counter`` origin that counts the resumed run's earlier seconds."""
        return time.perf_counter() - self.state["seconds"]

    def checkpoint(self, architecture: dict, model: torch.nn.Module, optimiser: torch.optim.Optimizer | None) -> dict:
        """The checkpoint of ``model`` (its ``architecture``: ``{"model_config": ...}``); with
        ``optimiser``, everything to resume."""
        return {"format": self.fmt, **architecture, "train_config": plain(self.config), "dataset": self.dataset,
                "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
                **({"optimizer": optimiser.state_dict(), "state": self.state} if optimiser is not None else {})}

    def check_finite(self, loss: float, epoch: int) -> None:
        """:class:`TrainingDiverged` when ``loss`` is NaN or infinite."""
        if not math.isfinite(loss):
            raise TrainingDiverged(f"loss became {loss} at step {self.state['step']} (epoch {epoch}); "
                                   f"{self.last if self.last.exists() else 'no checkpoint'} holds the last good state")

    def save_best(self, architecture: dict, model: torch.nn.Module) -> None:
        save_checkpoint(self.run / "best.pt", self.checkpoint(architecture, model, None))

    def end_epoch(self, architecture: dict, model: torch.nn.Module, optimiser: torch.optim.Optimizer) -> None:
        """After an epoch whose row is already in ``state["history"]``: ``last.pt`` and ``log.csv``."""
        save_checkpoint(self.last, self.checkpoint(architecture, model, optimiser))
        write_log(self.run / "log.csv", self.state["history"], self.log_columns)

    def over_budget(self, max_minutes: float | None) -> bool:
        """Whether the training time so far passes ``max_minutes`` (never when ``None``)."""
        return max_minutes is not None and self.state["seconds"] > 60 * max_minutes

    def finish(self, record: dict) -> dict:
        """Write the training record ``training.json``, bound to the checkpoint it describes by
        that file's sha256 (``checkpoint_sha256``, of ``best.pt``); returns it."""
        best = self.run / "best.pt"
        record = {**record, "checkpoint": best.name, "checkpoint_sha256": file_sha256(best) if best.exists() else None}
        write_json(self.run / "training.json", record)
        return record


def _resumable(config: dict) -> dict:
    return {k: v for k, v in config.items() if k not in RESUME_FREE}
