"""What a record rests on, by hash: the files its method loaded and the training record bound
to its checkpoint.

The worker reports every file the method opened (:class:`benchmark.harness.worker.OpenedFiles`: its
code, checkpoints, configs); the harness hashes each itself. A learned method's training data
is what the training record beside its checkpoint says (``NAME.training.json`` beside
``NAME.pt``, or ``training.json`` in a run folder), and only if that record names the
checkpoint's sha256 (``checkpoint_sha256``, written by :class:`baselines.training.TrainingRun`):
a field inside the checkpoint, or what the method says of itself, is not trusted.

``training`` in the block is ``bound`` (such a training record was found), ``self-reported``
(no bound record, but the method declares its training data), ``undeclared`` (a learned method,
``parameter_count`` not ``None``, that declares nothing) or ``not learned``.
"""

from __future__ import annotations

import json
from pathlib import Path

from core.files import file_sha256

REPO = Path(__file__).resolve().parents[2]
CODE_SUFFIXES = (".py",)


def shown(path: Path) -> str:
    """``path`` relative to the repository when inside it, else absolute."""
    path = Path(path).resolve()
    return str(path.relative_to(REPO)) if REPO in path.parents else str(path)


def located(shown_path: str) -> Path:
    """The file a record's ``path`` names (relative ones are in the repository)."""
    path = Path(shown_path)
    return path if path.is_absolute() else REPO / path


def file_entries(paths: list[str]) -> list[dict]:
    """``{"path", "sha256", "kind"}`` of each existing file (``kind``: ``code`` or ``data``), by path."""
    entries = {}
    for p in paths:
        path = Path(p)
        if path.is_file():
            entries[shown(path)] = {"path": shown(path), "sha256": file_sha256(path),
                                    "kind": "code" if path.suffix in CODE_SUFFIXES else "data"}
    return [entries[k] for k in sorted(entries)]


def bound_training_record(files: list[dict]) -> dict | None:
    """The training record that names one of the loaded data files' sha256 as its checkpoint:
    ``{"path", "sha256", "checkpoint", "dataset"}`` (``dataset``: what it trained on), or ``None``."""
    for entry in (f for f in files if f["kind"] == "data"):
        checkpoint = located(entry["path"])
        for candidate in (checkpoint.with_suffix(".training.json"), checkpoint.parent / "training.json"):
            try:
                record = json.loads(candidate.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(record, dict) and record.get("checkpoint_sha256") == entry["sha256"]:
                return {"path": shown(candidate), "sha256": file_sha256(candidate), "checkpoint": entry["path"],
                        "dataset": record.get("dataset")}
    return None


def provenance_block(opened: list[str], source: str | None, learned: bool, claimed: dict | None) -> dict:
    """The record's ``provenance``: the hashed files (``opened`` and the method's ``source``
    file), the bound training record and the ``training`` status (module docstring)."""
    files = file_entries([*opened, *([source] if source else [])])
    bound = bound_training_record(files)
    if bound is not None:
        status = "bound"
    elif claimed is not None:
        status = "self-reported"
    else:
        status = "undeclared" if learned else "not learned"
    return {"files": files, "training_record": bound, "training": status}


def bound_dataset(provenance: dict | None) -> tuple[dict | None, str | None]:
    """The training data of a record's bound training record, read again from its file, and
    what is wrong (the file is gone or is not the one the record names); ``(None, None)`` without one."""
    bound = (provenance or {}).get("training_record")
    if not bound:
        return None, None
    path = located(bound["path"])
    try:
        if file_sha256(path) != bound["sha256"]:
            return None, f"the training record {bound['path']} no longer matches the sha256 the record names"
        return json.loads(path.read_text()).get("dataset"), None
    except (OSError, ValueError) as exc:
        return None, f"the training record {bound['path']} is unreadable ({exc})"


def changed_files(provenance: dict | None) -> list[str]:
    """The data files (checkpoints, configs) of a record that are missing or no longer match its hash."""
    out = []
    for entry in (provenance or {}).get("files", []):
        if entry["kind"] != "data":
            continue
        path = located(entry["path"])
        if not path.is_file():
            out.append(f"{entry['path']}, which the method loaded, is missing")
        elif file_sha256(path) != entry["sha256"]:
            out.append(f"{entry['path']} no longer matches the sha256 the record names (the method loaded another file)")
    return out
