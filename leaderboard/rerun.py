"""``verify --rerun`` / ``leaderboard --rerun``: a record's method run again, in the isolated
runner, on a sample of the record's frames, and timed next to ``trimesh-gt`` on this machine.

What is checked, and within what:

* the method loads the same data files (checkpoints, configs) as the record says, by sha256;
* its predictions on a quarter of the record's frames (at least :data:`RERUN_FRAMES`), drawn
  from the operating system's randomness at the re-run (no record or public code can say
  which), match the record's stored ones within :data:`PREDICTION_TOLERANCE_M` (largest
  absolute difference);
* its speed-up over ``trimesh-gt`` (prepare + query, at the smallest timed size) is within a
  factor :data:`SPEEDUP_TOLERANCE` of the record's claim, timed as ``evaluate`` times
  (:mod:`benchmark.harness.first_sight`: each re-run frame once, fresh points, every timed answer
  checked against the truth). The re-run figures are round trips through the channel; a
  record timed in-process is compared on both sides' times less the channel floor measured in
  the same re-run.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from benchmark.evaluate import REFERENCE, EvalConfig, channel_floor
from benchmark.harness import first_sight
from benchmark.harness.first_sight import Draw
from benchmark.harness.provenance import file_entries
from benchmark.harness.records import read_predictions
from benchmark.harness.runner import Isolation, MethodFailure, default_isolation, open_method
from benchmark.harness.timing import MIN_RUNS
from core.errors import UserError
from dataset.frames import EvalSet, load_eval_set

RERUN_FRAMES = 4
PREDICTION_TOLERANCE_M = 1e-3
SPEEDUP_TOLERANCE = 3.0
RERUN_TIMING = dict(warmup=1, runs=24, budget_s=5.0)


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


def _sample(data: EvalSet) -> list[int]:
    """A quarter of the frames (at least :data:`RERUN_FRAMES`), drawn from the OS's randomness now."""
    total = len(data.sample_ids)
    count = min(total, max(RERUN_FRAMES, -(-total // 4)))
    return sorted(np.random.default_rng(secrets.randbits(63)).choice(total, count, replace=False).tolist())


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
    picked = _sample(full)
    data, out.frames = full.subset(picked), [full.sample_ids[i] for i in picked]
    params = {k: str(v) for k, v in record["method"].get("params", {}).items() if v is not None}
    device = record["method"].get("device", "cpu")
    try:
        method = open_method(record["method"]["name"], params, device, isolation)
    except (UserError, MethodFailure) as exc:
        return Rerun([f"re-run: the method cannot be built here ({exc})"])
    draw = Draw()
    try:
        loaded = _data_hashes({"files": file_entries(method.opened)})
        for shown_path, digest in _data_hashes(record.get("provenance")).items():
            if loaded.get(shown_path) != digest:
                out.problems.append(f"re-run: the method no longer loads {shown_path} with the sha256 of the record")
        claimed = (record.get("speedup") or {}).get("prepare_plus_query") or {}
        timed = bool(claimed) and record["method"]["name"] != REFERENCE and len(picked) >= RERUN_TIMING["warmup"] + MIN_RUNS
        size = min(claimed, key=int) if timed else None
        pred, mine, errors = first_sight.measure(method, data, (int(size),) if timed else (), RERUN_TIMING["warmup"],
                                                 RERUN_TIMING["runs"], RERUN_TIMING["budget_s"], draw)
        out.max_prediction_difference_m = float(np.abs(pred - stored["pred"][picked]).max())
        if out.max_prediction_difference_m > PREDICTION_TOLERANCE_M:
            out.problems.append(f"re-run: predictions on {len(picked)} frames differ from the record's by up to "
                                f"{out.max_prediction_difference_m:.4f} m (tolerance {PREDICTION_TOLERANCE_M} m)")
        if timed:
            failure = first_sight.check_failure(first_sight.check_block(errors, pred - data.sdf))
            if failure:
                out.problems.append(f"re-run: {failure}")
            out.speedup = _speedup(mine, record, data, size, claimed, isolation, draw)
            if out.speedup.get("problem"):
                out.problems.append(out.speedup["problem"])
    except MethodFailure as exc:
        out.problems.append(f"re-run: the method failed ({exc})")
    finally:
        method.close()
    return out


def _speedup(mine: dict, record: dict, data: EvalSet, size: str, claimed: dict, isolation: Isolation,
             draw: Draw) -> dict:
    config = EvalConfig(seed=record["protocol"]["seed"], sizes=(int(size),), isolation=isolation, **RERUN_TIMING)
    in_process = (record.get("timing") or {}).get("basis", "in-process call") == "in-process call"
    net = channel_floor(data, config) if in_process else None     # only an in-process claim needs the floor
    with open_method(REFERENCE, None, "cpu", isolation) as reference:
        theirs = first_sight.measure(reference, data, (int(size),), config.warmup, config.runs, config.budget_s,
                                     draw)[1]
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
