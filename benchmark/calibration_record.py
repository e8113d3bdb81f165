"""``python cli.py calibrate``: a method's safety margins fitted on the val split and checked on
test (:mod:`core.conformal`), as a record (``schemas/calibration_result.schema.json``)
with the predictions beside it, so that the leaderboard recomputes every figure."""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from benchmark.harness.calls import predict
from benchmark.harness.record_kinds import kind_named
from benchmark.harness.records import (environment, identity_problems, method_block, people, predictions_file_problems,
                                       read_predictions, write_checked)
from benchmark.harness.runner import Isolation, MethodFailure, close_method, default_isolation, open_method
from benchmark.harness.trust import trust_of
from core.conformal import ALPHAS, SAFETY_RANGE_M, calibrate
from core.errors import UserError
from core.files import write_npz
from core.metrics import metric_differences
from dataset.frames import EvalSet, load_eval_set
from dataset.leakage import training_overlap
from schemas import schema_errors

RECORD_VERSION = kind_named('calibration').version


@dataclass(frozen=True)
class CalibrationProtocol:
    """Which frames and queries: ``calibration_frames`` of val and ``test_frames`` of test (the
    evaluation protocol's default 100 x 1000, so its test points are the leaderboard's), chosen by ``seed``."""

    calibration_frames: int = 200
    test_frames: int = 100
    queries: int = 1000
    seed: int = 0
    alphas: tuple[float, ...] = ALPHAS

    def to_dict(self) -> dict:
        return {"calibration_split": "val", "calibration_frames": self.calibration_frames, "test_split": "test",
                "test_frames": self.test_frames, "queries_per_frame": self.queries, "seed": self.seed,
                "alphas": list(self.alphas), "safety_range_m": SAFETY_RANGE_M}


def load_splits(root: Path, observation: str, protocol: CalibrationProtocol, check: bool = True,
                load=load_eval_set) -> tuple[EvalSet, EvalSet]:
    """The calibration (val) and test frames of ``protocol`` under ``observation``, read by
    ``load`` (:func:`dataset.frames.load_eval_set` or a caller's memo of it)."""
    return tuple(load(root, split=split, frames=frames, queries=protocol.queries, seed=protocol.seed,
                               check=check and split == "val", observation=observation)
                 for split, frames in (("val", protocol.calibration_frames), ("test", protocol.test_frames)))


def _split_arrays(data: EvalSet, pred: np.ndarray, spread: np.ndarray | None) -> dict:
    return {"pred": pred.ravel(), "gt": data.sdf.ravel(), "groups": data.groups().ravel(),
            "spread": None if spread is None else spread.ravel()}


def results_of(val: EvalSet, test: EvalSet, predictions: dict[str, np.ndarray], protocol: dict) -> dict:
    """The record's ``results`` from stored ``predictions`` (``val_pred``, ``test_pred`` and,
    if the method gives one, ``val_spread``, ``test_spread``)."""
    return calibrate(_split_arrays(val, predictions["val_pred"], predictions.get("val_spread")),
                     _split_arrays(test, predictions["test_pred"], predictions.get("test_spread")),
                     tuple(protocol["alphas"]), protocol["seed"])


def run_calibration(name: str, val: EvalSet, test: EvalSet, protocol: CalibrationProtocol,
                    params: dict[str, str] | None = None, progress: bool = False,
                    isolation: Isolation | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Calibrate method ``name`` on ``val``, check it on ``test``: ``(record, predictions)``.
    The method runs where ``isolation`` says (default: its own sandboxed process where
    bubblewrap works), and its leakage check reads the training record bound to its checkpoint."""
    method = open_method(name, params, "cpu", isolation or Isolation(default_isolation()))
    try:
        trust = trust_of(method)
        for data in (val, test):
            leak = trust.leak(data.identity)
            if leak:
                raise UserError(f"{name} may not be calibrated on this split: {leak}")
        predictions = {}
        for split, data in (("val", val), ("test", test)):
            pred, spread = predict(method, data, progress, uncertainty=True)
            predictions[f"{split}_pred"] = pred
            if spread is not None:
                predictions[f"{split}_spread"] = spread
        block = {**method_block(method), "training_data": trust.trained_on}
    except MethodFailure as exc:
        raise UserError(f"{name}: {exc}") from None
    finally:
        close_method(method)
    record = {
        "record_version": RECORD_VERSION,
        "kind": "calibration",
        "isolation": trust.isolation,
        "method": block,
        "dataset": {**{k: test.dataset[k] for k in ("name", "version", "content_hash", "observation")},
                    "people": {"val": people(val), "test": people(test)}},
        "protocol": protocol.to_dict(),
        "uncertainty": "val_spread" in predictions,
        "results": results_of(val, test, predictions, protocol.to_dict()),
        "predictions": None,
        "environment": environment(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    return json.loads(json.dumps(record)), predictions


def validation_errors(record: dict) -> list[str]:
    """Where ``record`` breaks ``schemas/calibration_result.schema.json`` (empty when it is valid)."""
    return schema_errors("calibration_result", record)


def write_calibration(path: Path, record: dict, predictions: dict[str, np.ndarray], val: EvalSet, test: EvalSet) -> dict:
    """``path`` (JSON) and the predictions beside it (``.npz``: sample ids of both splits and the
    arrays of :func:`run_calibration`), named with their sha256 in the record."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    npz = path.with_suffix(".npz")
    digest = write_npz(npz, {"val_sample_ids": np.array(val.sample_ids), "test_sample_ids": np.array(test.sample_ids),
                             **predictions})
    record = {**record, "predictions": {"file": npz.name, "sha256": digest}}
    write_checked(path, record, "calibration_result")
    return record


def verify_calibration(path: Path, record: dict, data_root: Path, load=load_eval_set) -> list[str]:
    """What is wrong with a calibration record: its predictions file, its dataset, its frames,
    and every figure recomputed from the stored predictions and the dataset's ground truth
    (its frames read by ``load``, as in :func:`load_splits`)."""
    ds = record["dataset"]
    problems = identity_problems(ds, data_root) + predictions_file_problems(path, record)
    if problems:
        return problems
    npz = Path(path).parent / record["predictions"]["file"]
    stored, unreadable = read_predictions(npz, ("val_sample_ids", "test_sample_ids", "val_pred", "test_pred"))
    if unreadable:
        return [unreadable]
    p = record["protocol"]
    protocol = CalibrationProtocol(p["calibration_frames"], p["test_frames"], p["queries_per_frame"], p["seed"],
                                   tuple(p["alphas"]))
    val, test = load_splits(Path(data_root), ds["observation"], protocol, check=False, load=load)
    if list(stored["val_sample_ids"]) != val.sample_ids or list(stored["test_sample_ids"]) != test.sample_ids:
        return ["the frames in the predictions are not those the protocol selects from the dataset"]
    counted = {"val": people(val), "test": people(test)}
    if "people" in ds and ds["people"] != counted:
        problems.append(f"dataset people: record {ds['people']}, the frames come from {counted}")
    for split, data in (("val", val), ("test", test)):
        for key in (f"{split}_pred", f"{split}_spread"):
            if key in stored and (stored[key].shape != data.sdf.shape or stored[key].dtype.kind != "f"):
                return [f"the predictions' {key} has shape {stored[key].shape} ({stored[key].dtype}), "
                        f"the protocol's queries {data.sdf.shape} (float)"]
    problems += metric_differences(results_of(val, test, stored, p), record["results"], "results")
    for data in (val, test):
        leak = training_overlap(record["method"].get("training_data"), data.identity)
        if leak:
            problems.append(f"train-on-test: {leak}")
    return problems
