"""Checking a result record against its dataset: every metric is recomputed.

A record verifies when it passes the result schema, its predictions file is the one it
names (sha256), its dataset (name, version, content hash, split) is the dataset given, the
frames and queries in the predictions are those the record's protocol selects from it, their
ground truth is the dataset's, and the metrics recomputed from the predictions equal the
record's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmark.metrics import evaluate_predictions
from benchmark.records import validation_errors
from generators.errors import UserError
from generators.writer import file_sha256

RELATIVE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Checked:
    """A record file, its content (None if unreadable) and what is wrong with it (empty: verified)."""

    path: Path
    record: dict | None
    problems: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems


def read_record(path: Path) -> tuple[dict | None, list[str]]:
    """The record in ``path`` and its schema problems (a planning record against its own schema)."""
    try:
        record = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None, [f"{path} does not exist"]
    except (OSError, json.JSONDecodeError) as exc:
        return None, [f"{path} is not valid JSON ({exc})"]
    if isinstance(record, dict) and record.get("kind") == "planning":
        from benchmark.planning.run import validation_errors as planning_errors

        return record, [f"schema: {e}" for e in planning_errors(record)]
    return record, [f"schema: {e}" for e in validation_errors(record)]


def _differences(recomputed, stored, where: str = "metrics") -> list[str]:
    """Where two metric trees differ (numbers beyond a relative 1e-9)."""
    if isinstance(recomputed, dict) and isinstance(stored, dict):
        out = []
        for key in sorted(set(recomputed) | set(stored)):
            if key not in stored or key not in recomputed:
                out.append(f"{where}.{key} is {'missing from the record' if key not in stored else 'not recomputed'}")
            else:
                out += _differences(recomputed[key], stored[key], f"{where}.{key}")
        return out
    if recomputed is None or stored is None:
        return [] if recomputed is stored else [f"{where}: record {stored}, recomputed {recomputed}"]
    if not np.isclose(float(recomputed), float(stored), rtol=RELATIVE_TOLERANCE, atol=1e-12):
        return [f"{where}: record {stored}, recomputed {recomputed}"]
    return []


def verify_record(path: Path, data_root: Path) -> Checked:
    """Verify the record in ``path`` against the dataset in ``data_root``."""
    from benchmark.frames import load_eval_set

    path = Path(path)
    record, problems = read_record(path)
    if record is None or problems:
        return Checked(path, record, problems)
    if record["status"] != "ok":
        return Checked(path, record, [f"the method failed ({record['error']}); nothing to verify"])
    card = json.loads((Path(data_root) / "dataset.json").read_text()) if (Path(data_root) / "dataset.json").exists() \
        else None
    if card is None:
        raise UserError(f"--data {data_root} is not a dataset directory (no dataset.json)")
    ds = record["dataset"]
    for key in ("name", "version", "content_hash"):
        if ds[key] != card[key]:
            problems.append(f"dataset {key}: record {ds[key]!r}, {data_root} {card[key]!r}")
    npz = path.parent / record["predictions"]["file"]
    if not npz.exists():
        problems.append(f"predictions {npz.name} are missing beside the record")
    elif file_sha256(npz) != record["predictions"]["sha256"]:
        problems.append(f"predictions {npz.name} do not match the sha256 the record names")
    if problems:
        return Checked(path, record, problems)
    with np.load(npz) as z:
        stored = {k: z[k] for k in z.files}
    data = load_eval_set(Path(data_root), split=ds["split"], frames=ds["frames"], queries=ds["queries_per_frame"],
                         seed=record["protocol"]["seed"], check=False)
    if list(stored["sample_ids"]) != data.sample_ids:
        problems.append("the frames in the predictions are not those the protocol selects from the dataset")
    elif not np.array_equal(stored["query_points"], data.query_points):
        problems.append("the query points in the predictions are not those the protocol selects")
    elif not (np.array_equal(stored["sdf"], data.sdf) and np.array_equal(stored["stratum"], data.stratum)):
        problems.append("the ground truth in the predictions is not the dataset's")
    else:
        problems += _differences(evaluate_predictions(stored["pred"], data.sdf, data.stratum), record["metrics"])
    return Checked(path, record, problems)
