"""Checking a result record against its dataset: every metric is recomputed.

A record verifies when it passes the result schema, its predictions file is the one it
names (sha256), its dataset (name, version, content hash, split) is the dataset given, the
frames and queries in the predictions are those the record's protocol selects from it, their
ground truth is the dataset's, the metrics and their intervals recomputed from the
predictions equal the record's, every data file its method loaded (checkpoints, configs) still
has the sha256 the record names, every timing figure is the median of the runs it lists (at
least 3 of them), its speed-ups are the ratios of its own timing to the reference's that it
carries, and a learned method's training data shares no sequence or subject with the split.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmark.calibration_record import verify_calibration
from benchmark.harness.provenance import bound_dataset, changed_files
from benchmark.harness.record_kinds import kind_of
from benchmark.harness.records import identity_problems, people, predictions_file_problems, read_predictions
from benchmark.harness.signature import seal_of
from benchmark.harness.timing import MIN_RUNS
from benchmark.stream_record import verify_stream
from core.errors import UserError
from core.metrics import RELATIVE_TOLERANCE, evaluate_predictions, metric_differences
from dataset.frames import load_eval_set
from dataset.leakage import training_overlap
from schemas import schema_errors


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
    """The record in ``path`` and its schema problems (each kind of record against its own schema)."""
    try:
        record = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None, [f"{path} does not exist"]
    except (OSError, json.JSONDecodeError) as exc:
        return None, [f"{path} is not valid JSON ({exc})"]
    return record, [f"schema: {e}" for e in schema_errors(kind_of(record).schema, record)]


def seal_problems(record: dict) -> list[str]:
    """A signed record whose signature does not match this harness's key (:mod:`benchmark.harness.signature`)."""
    if seal_of(record) != "edited":
        return []
    return ["the record is not what the harness wrote: its signature does not match this harness's key (edited by "
            "hand, or written by another machine's harness: evaluate it again here)"]


def verify_record(path: Path, data_root: Path, load=load_eval_set, streams=None) -> Checked:
    """Verify the result, calibration or stream record in ``path`` against the dataset in
    ``data_root`` (:func:`_checked`, :func:`benchmark.calibration_record.verify_calibration`,
    :func:`benchmark.stream_record.verify_stream`; ``load`` and ``streams`` read the frames, or
    a caller's memo of them), and its signature where it has one (:func:`seal_problems`)."""
    checked = _checked(path, data_root, load)
    kind = checked.record.get("kind") if checked.record is not None else None
    if kind == "calibration" and not checked.problems:
        checked = Checked(checked.path, checked.record, verify_calibration(checked.path, checked.record, data_root, load))
    elif kind == "stream" and not checked.problems:
        problems = (verify_stream(checked.path, checked.record, data_root, streams) if checked.record["status"] == "ok"
                    else [f"the method failed ({checked.record['error']}); nothing to verify"])
        checked = Checked(checked.path, checked.record, problems)
    if checked.record is not None and not any(p.startswith("schema:") for p in checked.problems):
        checked.problems.extend(seal_problems(checked.record))
    return checked


def _checked(path: Path, data_root: Path, load) -> Checked:
    """Verify the record in ``path`` against the dataset in ``data_root`` (its frames read by
    ``load``, :func:`dataset.frames.load_eval_set` or a caller's memo of it)."""
    path = Path(path)
    record, problems = read_record(path)
    if record is None or problems or record.get("kind") in ("calibration", "stream"):
        return Checked(path, record, problems)
    if record["status"] != "ok":
        return Checked(path, record, [f"the method failed ({record['error']}); nothing to verify"])
    if not (Path(data_root) / "dataset.json").exists():
        raise UserError(f"--data {data_root} is not a dataset directory (no dataset.json)")
    ds = record["dataset"]
    problems += identity_problems(ds, data_root) + predictions_file_problems(path, record)
    if problems:
        return Checked(path, record, problems)
    npz = path.parent / record["predictions"]["file"]
    stored, unreadable = read_predictions(npz, ("sample_ids", "query_points", "sdf", "pred", "stratum"))
    if unreadable:
        return Checked(path, record, [unreadable])
    data = load(Path(data_root), split=ds["split"], frames=ds["frames"], queries=ds["queries_per_frame"],
                         seed=record["protocol"]["seed"], check=False, observation=ds.get("observation", "ideal"))
    problems += [f"dataset {key}: record {ds[key]}, the frames come from {n}" for key, n in people(data).items()
                 if key in ds and ds[key] != n]
    if list(stored["sample_ids"]) != data.sample_ids:
        problems.append("the frames in the predictions are not those the protocol selects from the dataset")
    elif not np.array_equal(stored["query_points"], data.query_points):
        problems.append("the query points in the predictions are not those the protocol selects")
    elif not (np.array_equal(stored["sdf"], data.sdf) and np.array_equal(stored["stratum"], data.stratum)):
        problems.append("the ground truth in the predictions is not the dataset's")
    elif stored["pred"].shape != data.sdf.shape or stored["pred"].dtype.kind != "f":
        problems.append(f"the predictions have shape {stored['pred'].shape} ({stored['pred'].dtype}), "
                        f"the protocol's queries {data.sdf.shape} (float)")
    else:
        seen = data.seen if "visibility" in record["metrics"] else None      # records from before the split lack it
        problems += metric_differences(evaluate_predictions(stored["pred"], data.sdf, data.stratum, data.groups(),
                                                            record["protocol"]["seed"], seen), record["metrics"])
    leak = training_overlap(record["method"].get("training_data"), data.identity)
    if leak:
        problems.append(f"train-on-test: {leak}")
    trained_on, unbound = bound_dataset(record.get("provenance"))
    leak = training_overlap(trained_on, data.identity)
    if leak:
        problems.append(f"train-on-test (the training record bound to its checkpoint): {leak}")
    problems += [unbound] if unbound else []
    problems += changed_files(record.get("provenance"))
    problems += timing_problems(record)
    return Checked(path, record, problems)


def _close(a: float, b: float) -> bool:
    return bool(np.isclose(a, b, rtol=RELATIVE_TOLERANCE, atol=1e-12))


def timing_problems(record: dict) -> list[str]:
    """Where a record's timing or speed-ups do not follow from the runs it lists."""
    timing, speedup, out = record.get("timing"), record.get("speedup"), []
    if not timing:
        return [] if not speedup else ["speedup given without timing"]
    figures = {"prepare": timing["prepare"], **{f"query {n}": t for n, t in timing["query"].items()}}
    for name, t in figures.items():
        runs = t["runs_ms"]
        if t["runs"] != len(runs) or t["runs"] < MIN_RUNS:
            out.append(f"timing {name}: {t['runs']} runs, {len(runs)} listed (at least {MIN_RUNS} needed)")
        elif not (_close(t["median_ms"], float(np.median(runs))) and _close(t["p90_ms"], float(np.percentile(runs, 90)))):
            out.append(f"timing {name}: median {t['median_ms']} ms is not the median of its runs ({float(np.median(runs))})")
    if not speedup:
        return out
    ref = speedup.get("reference_timing")
    if ref is None:
        return out + ["speedup: the reference's timing is not in the record, so its ratios cannot be checked"]
    for n, ratio in speedup["query"].items():
        if n not in ref["query"] or n not in timing["query"]:
            out.append(f"speedup at {n}: no timing of the method or the reference at that size")
            continue
        if ref["query"][n]["runs"] < MIN_RUNS:
            out.append(f"speedup at {n}: the reference ran {ref['query'][n]['runs']} times (at least {MIN_RUNS} needed)")
        mine, theirs = timing["query"][n]["median_ms"], ref["query"][n]["median_ms"]
        if not _close(ratio, theirs / mine):
            out.append(f"speedup at {n}: record {ratio}, its timings give {theirs / mine}")
        total = speedup["prepare_plus_query"].get(n)
        expected = (ref["prepare"]["median_ms"] + theirs) / (timing["prepare"]["median_ms"] + mine)
        if total is None or not _close(total, expected):
            out.append(f"speedup (prepare + query) at {n}: record {total}, its timings give {expected}")
    if record["method"].get("name") == speedup["reference"]:
        same = _close(ref["prepare"]["median_ms"], timing["prepare"]["median_ms"]) and all(
            _close(ref["query"][n]["median_ms"], timing["query"][n]["median_ms"]) for n in ref["query"])
        if not same:
            out.append("speedup: the reference's own record carries other reference timings than its own")
    return out
