"""Result records (docs/ARCHITECTURE.md, result record): building, validating against ``schemas/result.schema.json``,
and writing them with the per-query predictions beside them."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import zipfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from baselines.base import SDFMethod
from benchmark.harness.record_kinds import kind_named
from benchmark.harness.signature import signed
from core.files import file_sha256, write_json, write_npz
from schemas import schema_errors

RECORD_VERSION = kind_named(None).version
REPO = Path(__file__).resolve().parents[2]


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


# What the benchmark writes into the repository: changes there say nothing of the code that ran.
OUTPUTS = ("leaderboard/results", "leaderboard/site", "leaderboard/bench", "LEADERBOARD.md")


def _git_commit() -> str | None:
    """HEAD, with ``-dirty`` when a tracked file other than the benchmark's own outputs
    (:data:`OUTPUTS`: the records a run is writing, for one) differs from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                *(f":(exclude){path}" for path in OUTPUTS)],
                               cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("-dirty" if dirty else "")


def environment() -> dict:
    """The machine and software a record was measured on."""
    import scipy
    import torch

    return {
        "cpu": _cpu_name(),
        "cpu_count": os.cpu_count(),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "torch": torch.__version__,
        "platform": platform.platform(),
        "git_commit": _git_commit(),
    }


def method_block(method: SDFMethod) -> dict:
    return {"name": method.name, "version": method.version, "params": method.get_params(), "track": method.track,
            "inputs": sorted(method.inputs), "parameter_count": method.parameter_count(), "device": method.device,
            "training_data": method.training_data()}


def people(data) -> dict:
    """How many distinct sequences (the units the intervals resample) and subjects the frames of
    the eval set ``data`` come from: what the intervals can speak for."""
    return {"sequences": len(set(data.sequence_ids)), "subjects": len(set(data.subject_ids))}


def new_record(name: str, data, protocol: dict) -> dict:
    """A record with everything but the outcome (status, metrics, timing)."""
    return {
        "record_version": RECORD_VERSION,
        "status": "failed",
        "error": None,
        "method": {"name": name},
        "dataset": {**{k: data.dataset[k] for k in ("name", "version", "content_hash", "split", "observation")},
                    "frames": len(data.sample_ids), "queries_per_frame": int(data.sdf.shape[1]), **people(data)},
        "protocol": protocol,
        "metrics": None,
        "timing": None,
        "speedup": None,
        "predictions": None,
        "environment": environment(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def validation_errors(record: dict) -> list[str]:
    """Where ``record`` breaks ``schemas/result.schema.json`` (empty when it is valid)."""
    return schema_errors("result", record)


def write_checked(path: Path, record: dict, schema: str) -> dict:
    """Write ``record`` to ``path`` (JSON, atomically, signed by this harness:
    :mod:`benchmark.harness.signature`) if it obeys ``schemas/<schema>.schema.json``; ``ValueError`` (a
    bug of the code that built it) otherwise. Returns the record as written."""
    errors = schema_errors(schema, record)
    if errors:
        raise ValueError(f"record breaks schemas/{schema}.schema.json: {errors[0]}")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    record = signed(record)
    write_json(Path(path), record)
    return record


def write_result(path: Path, record: dict, predictions: np.ndarray | None, data,
                 slice_pred: np.ndarray | None = None) -> dict:
    """Write ``record`` to ``path`` (JSON) and, for a finished method, its predictions to
    ``path`` with suffix ``.npz`` (sample_ids, query_points, sdf (ground truth), pred,
    stratum, and its answers on the leaderboard's slice, ``slice_pred``, where asked); the
    record names the npz and its sha256. Returns the record as written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if predictions is not None:
        npz = path.with_suffix(".npz")
        extra = {"slice_pred": slice_pred} if slice_pred is not None else {}
        digest = write_npz(npz, {"sample_ids": np.array(data.sample_ids), "query_points": data.query_points,
                                 "sdf": data.sdf, "pred": predictions, "stratum": data.stratum, **extra})
        record = {**record, "predictions": {"file": npz.name, "sha256": digest}}
    return write_checked(path, record, "result")


def read_predictions(npz: Path, keys: tuple[str, ...]) -> tuple[dict | None, str | None]:
    """The arrays of a predictions file and ``None``, or ``None`` and what is wrong with it (not
    an archive, an object array, which is never unpickled, or a missing array)."""
    try:
        with np.load(npz, allow_pickle=False) as z:
            stored = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        return None, f"predictions {npz.name} are unreadable ({exc})"
    missing = [k for k in keys if k not in stored]
    if missing:
        return None, f"predictions {npz.name} lack the arrays {', '.join(missing)}"
    return stored, None


def identity_problems(dataset: dict, data_root: Path) -> list[str]:
    """Where a record's ``dataset`` (name, version, content hash) is not the dataset in ``data_root``."""
    card = json.loads((Path(data_root) / "dataset.json").read_text())
    return [f"dataset {k}: record {dataset[k]!r}, {data_root} {card[k]!r}" for k in ("name", "version", "content_hash")
            if dataset[k] != card[k]]


def predictions_file_problems(path: Path, record: dict) -> list[str]:
    """What is wrong with the predictions file a record at ``path`` names: missing, or another sha256."""
    npz = Path(path).parent / record["predictions"]["file"]
    if not npz.exists():
        return [f"predictions {npz.name} are missing beside the record"]
    if file_sha256(npz) != record["predictions"]["sha256"]:
        return [f"predictions {npz.name} do not match the sha256 the record names"]
    return []
