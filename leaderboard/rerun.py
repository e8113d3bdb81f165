"""``verify --rerun`` / ``leaderboard --rerun``: a record's method run again, in the isolated
runner, on a sample of the record's frames, and timed next to ``trimesh-gt`` on this machine.

What is checked, and within what:

* the method loads the same data files (checkpoints, configs) as the record says, by sha256;
* its predictions on :data:`RERUN_FRAMES` frames (drawn by the record's seed) match the
  record's stored ones within :data:`PREDICTION_TOLERANCE_M` (largest absolute difference);
* its speed-up over ``trimesh-gt`` (prepare + query, at the smallest timed size) is within a
  factor :data:`SPEEDUP_TOLERANCE` of the record's claim. The re-run figures are round trips
  through the channel; a record timed in-process is compared on both sides' times less the
  channel floor measured in the same re-run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from benchmark.evaluate import REFERENCE, EvalConfig, channel_floor, predict, time_method
from benchmark.provenance import file_entries
from benchmark.records import read_predictions
from benchmark.runner import Isolation, MethodFailure, WorkerMethod, default_isolation, open_method
from core.errors import UserError
from core.seeds import rng_for
from dataset.frames import EvalSet, load_eval_set

RERUN_FRAMES = 4
PREDICTION_TOLERANCE_M = 1e-3
SPEEDUP_TOLERANCE = 3.0
RERUN_TIMING = dict(warmup=2, runs=5, budget_s=5.0)


@dataclass
class Rerun:
    """What a re-run found: ``problems`` (empty: reproduced) and the figures it measured."""

    problems: list[str] = field(default_factory=list)
    frames: list[str] = field(default_factory=list)
    max_prediction_difference_m: float | None = None
    speedup: dict | None = None

    @property
    def ok(self) -> bool:
        return not self.problems


def _sample(data: EvalSet, seed: int) -> list[int]:
    count = min(RERUN_FRAMES, len(data.sample_ids))
    return sorted(rng_for(seed, "rerun").choice(len(data.sample_ids), count, replace=False).tolist())


def _total(timing: dict, size: str, floor: dict | None) -> float:
    total = timing["prepare"]["median_ms"] + timing["query"][size]["median_ms"]
    if floor is not None:
        total -= floor["prepare"]["median_ms"] + floor["query"][size]["median_ms"]
    return total


def _data_hashes(provenance: dict | None) -> dict[str, str]:
    return {f["path"]: f["sha256"] for f in (provenance or {}).get("files", []) if f["kind"] == "data"}


def rerun_record(path: Path, record: dict, data_root: Path, isolation: Isolation | None = None) -> Rerun:
    """Run ``record``'s method again on a sample of its frames (see the module docstring)."""
    isolation = isolation or Isolation(default_isolation(), hidden=(Path(data_root).resolve().parent,
                                                                    Path(path).resolve().parent))
    if isolation.mode == "none":
        raise UserError("--rerun runs the record's method in its own process; --isolation none cannot re-run")
    ds, out = record["dataset"], Rerun()
    stored, unreadable = read_predictions(Path(path).parent / record["predictions"]["file"], ("pred",))
    if unreadable:
        return Rerun([unreadable])
    full = load_eval_set(Path(data_root), split=ds["split"], frames=ds["frames"], queries=ds["queries_per_frame"],
                         seed=record["protocol"]["seed"], check=False, observation=ds.get("observation", "ideal"))
    picked = _sample(full, record["protocol"]["seed"])
    data, out.frames = full.subset(picked), [full.sample_ids[i] for i in picked]
    params = {k: str(v) for k, v in record["method"].get("params", {}).items() if v is not None}
    device = record["method"].get("device", "cpu")
    try:
        method = open_method(record["method"]["name"], params, device, isolation)
    except (UserError, MethodFailure) as exc:
        return Rerun([f"re-run: the method cannot be built here ({exc})"])
    try:
        loaded = _data_hashes({"files": file_entries(method.opened)})
        for shown_path, digest in _data_hashes(record.get("provenance")).items():
            if loaded.get(shown_path) != digest:
                out.problems.append(f"re-run: the method no longer loads {shown_path} with the sha256 of the record")
        pred = predict(method, data)
        out.max_prediction_difference_m = float(np.abs(pred - stored["pred"][picked]).max())
        if out.max_prediction_difference_m > PREDICTION_TOLERANCE_M:
            out.problems.append(f"re-run: predictions on {len(picked)} frames differ from the record's by up to "
                                f"{out.max_prediction_difference_m:.4f} m (tolerance {PREDICTION_TOLERANCE_M} m)")
        claimed = (record.get("speedup") or {}).get("prepare_plus_query") or {}
        if claimed and record["method"]["name"] != REFERENCE:
            out.speedup = _speedup(method, record, data, claimed, isolation)
            if out.speedup.get("problem"):
                out.problems.append(out.speedup["problem"])
    except MethodFailure as exc:
        out.problems.append(f"re-run: the method failed ({exc})")
    finally:
        method.close()
    return out


def _speedup(method: WorkerMethod, record: dict, data: EvalSet, claimed: dict, isolation: Isolation) -> dict:
    size = min(claimed, key=int)
    config = EvalConfig(seed=record["protocol"]["seed"], sizes=(int(size),), isolation=isolation, **RERUN_TIMING)
    in_process = (record.get("timing") or {}).get("basis", "in-process call") == "in-process call"
    net = channel_floor(data, config) if in_process else None     # only an in-process claim needs the floor
    mine = time_method(method, data, config)
    with open_method(REFERENCE, None, "cpu", isolation) as reference:
        theirs = time_method(reference, data, config)
    mine_ms, theirs_ms = _total(mine, size, net), _total(theirs, size, net)
    result = {"size": size, "claimed": claimed[size], "basis": "less the channel floor" if net else "round trip"}
    if mine_ms <= 0:           # faster than the channel's own noise: nothing to compare
        return {**result, "measured": None}
    result["measured"] = theirs_ms / mine_ms
    factor = max(result["claimed"] / result["measured"], result["measured"] / result["claimed"])
    if factor > SPEEDUP_TOLERANCE:
        result["problem"] = (f"re-run: speed-up over {REFERENCE} at {size} queries (prepare + query) is "
                             f"{result['measured']:.1f}x here, the record claims {result['claimed']:.1f}x "
                             f"(tolerance: a factor {SPEEDUP_TOLERANCE:g})")
    return result
