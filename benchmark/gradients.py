"""``python cli.py gradients``: how well each method's gradient points away from the body, and
what it costs beside a plain query.

A planner that pushes a robot out of the person follows the field's gradient; of an exact SDF
that is the unit vector from the nearest surface point (outward), which the harness takes from
the true mesh (:meth:`generators.ground_truth.MeshSDF.gradient`). The score is the angle between
a method's gradient (:meth:`baselines.base.SDFMethod.gradient`) and that vector, per band of the
true distance; a zero gradient has no direction and counts as 90 degrees (what a random
direction scores on average). The cost is the median time of ``gradient`` against ``query`` at
1,000 fresh points, both timed in the scoring pass that shows each frame once, every timed
answer checked against the exact field (:func:`first_sight`).
"""

from __future__ import annotations

import json
import time
from contextlib import nullcontext
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from baselines.base import GRADIENT_STEP_M, SDFMethod
from benchmark.formatting import number
from benchmark.harness.calls import call_method, checked
from benchmark.harness.first_sight import Draw, check_block, check_failure
from benchmark.harness.record_kinds import kind_named
from benchmark.harness.records import environment, method_block, write_checked
from benchmark.harness.runner import (AWAKE_S, Isolation, MethodFailure, WorkerMethod, close_method, default_isolation,
                                      open_method)
from benchmark.harness.timing import Measurement, PerfCounterClock, clock_for
from benchmark.report import markdown_table
from core.errors import UserError
from core.metrics import BANDS
from dataset.frames import EvalSet
from generators.ground_truth import MeshSDF
from schemas import schema_errors

RECORD_VERSION = kind_named('gradients').version
ZERO_NORM = 1e-9
WITHIN_DEG = 10.0
ANGLE_SLACK_DEG = 2.0       # the timed gradients' check: median angle at most 1.5 x the scored one + 2 degrees


@dataclass(frozen=True)
class GradientConfig:
    """Timing of ``gradient`` against ``query`` at ``size`` points: ``warmup`` then ``runs`` calls
    each (cut after ``budget_s`` seconds, never under 3 runs)."""

    seed: int = 0
    size: int = 1000
    warmup: int = 5
    runs: int = 30
    budget_s: float | None = 5.0

    def to_dict(self) -> dict:
        return {"seed": self.seed, "timing_size": self.size, "warmup": self.warmup, "runs": self.runs,
                "budget_s": self.budget_s, "central_difference_step_m": GRADIENT_STEP_M}


def angle_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """``(N,)`` degrees between ``pred`` and ``true`` ``(N, 3)`` (90 where ``pred`` is zero)."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    norm = np.linalg.norm(pred, axis=1)
    cos = np.einsum("nd,nd->n", pred, true) / np.maximum(norm * np.linalg.norm(true, axis=1), 1e-300)
    return np.where(norm > ZERO_NORM, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 90.0)


def angle_stats(angles: np.ndarray, zero: np.ndarray) -> dict:
    """Mean, median and P95 angle (degrees), the share within :data:`WITHIN_DEG` and of zero gradients."""
    if angles.size == 0:
        return {"count": 0, "mean_deg": None, "median_deg": None, "p95_deg": None, "within_10deg": None,
                "zero_share": None}
    return {"count": int(angles.size), "mean_deg": float(angles.mean()), "median_deg": float(np.median(angles)),
            "p95_deg": float(np.percentile(angles, 95)), "within_10deg": float(np.mean(angles <= WITHIN_DEG)),
            "zero_share": float(np.mean(zero))}


def gradient_metrics(pred: np.ndarray, true: np.ndarray, gt: np.ndarray) -> dict:
    """``{"overall", "per_band"}`` angle statistics of gradients ``pred`` against ``true`` ``(N, 3)``,
    per band of ``|gt| (N,)`` (:data:`core.metrics.BANDS`); points with no true direction
    (on the surface) are left out."""
    pred, true, gt = pred.reshape(-1, 3), true.reshape(-1, 3), np.abs(gt.ravel())
    keep = np.linalg.norm(true, axis=1) > 0.5
    angles = angle_errors(pred, true)
    zero = np.linalg.norm(pred, axis=1) <= ZERO_NORM
    out = {"overall": angle_stats(angles[keep], zero[keep]), "per_band": {}}
    for name, lo, hi in BANDS:
        sel = keep & (gt >= lo) & (gt < hi)
        out["per_band"][name] = angle_stats(angles[sel], zero[sel])
    return out


def exact_gradients(data: EvalSet) -> np.ndarray:
    """``(F, q, 3)`` the exact gradient at every frame's queries, from the true meshes."""
    _require_meshes(data)
    return np.stack([MeshSDF(data.vertices[i], data.faces, check=False).gradient(data.query_points[i])
                     for i in range(len(data.sample_ids))])


def _require_meshes(data: EvalSet) -> None:
    if data.vertices is None:
        raise UserError(f"split {data.dataset['split']!r} stores no meshes, which the exact gradient needs")


def _gradient(method: SDFMethod, sid: str, state, points: np.ndarray) -> np.ndarray:
    """``method``'s gradient at ``points`` ``(n, 3)``, checked: ``(n, 3)`` float32."""
    grad = call_method("gradient", sid, lambda: np.asarray(method.gradient(state, points), np.float32))
    if grad.shape != points.shape:
        raise MethodFailure(f"frame {sid}: gradient returned shape {grad.shape} for {len(points)} points")
    return checked(grad.ravel(), grad.size).reshape(grad.shape)


def first_sight(method: SDFMethod, data: EvalSet, config: GradientConfig,
                draw: Draw) -> tuple[np.ndarray, dict]:
    """``(gradients (F, q, 3) at every frame's stored queries, timing block)`` of one pass in
    which each frame is shown once (:mod:`benchmark.harness.first_sight`'s rule): on a frame, ``prepare``,
    then in a drawn order the scored ``query`` and ``gradient`` at the stored queries and one timed
    ``query`` and one timed ``gradient`` of ``config.size`` points drawn anew. Of every timed
    answer :data:`benchmark.harness.first_sight.CHECK_POINTS` points, picked after it answered, are
    checked against the exact SDF and gradient; ``timing.check`` fails (and so the method's entry)
    where the timed answers are worse than the scored ones."""
    _require_meshes(data)
    isolated = isinstance(method, WorkerMethod)
    clock = PerfCounterClock() if isolated else clock_for(method.device)
    figures = {k: Measurement(config.warmup, config.runs, config.budget_s) for k in ("query", "gradient")}
    out = np.empty(data.query_points.shape, np.float32)
    errors = {"query": [], "gradient": [], "scored query": [], "scored gradient": []}
    with method.kept_awake(AWAKE_S) if isolated else nullcontext():
        for frame in draw.order(len(data.sample_ids)).tolist():
            sid, stored = data.sample_ids[frame], data.query_points[frame]
            obs = data.observation(frame, method.inputs)
            state = call_method("prepare", sid, lambda: method.prepare(obs))
            mesh = MeshSDF(data.vertices[frame], data.faces, check=False)
            for call in draw.calls(frame, (0, 1, 2)):
                if call is None:                       # the scored gradient
                    out[frame] = _gradient(method, sid, state, stored)
                    continue
                if call == 2:                          # the scored query, the timed query's yardstick
                    answer = call_method("query", sid, lambda: checked(method.query(state, stored), len(stored)))
                    errors["scored query"].append(np.abs(answer - data.sdf[frame]))
                    continue
                kind = ("query", "gradient")[call]
                step = figures[kind].next_call()
                if step is None:
                    continue
                points = data.timing_points(frame, config.size, draw.seed, call)
                fn = method.query if kind == "query" else method.gradient
                ms, answer = call_method(kind, sid, lambda: clock.time_ms(lambda: fn(state, points)))
                figures[kind].add(step, ms, sid)
                picked = points[draw.checked(frame, config.size)]
                if kind == "query":
                    answer = call_method("query", sid, lambda: checked(answer, len(points)))
                    errors["query"].append(np.abs(answer[draw.checked(frame, config.size)] - mesh(picked)))
                else:
                    grad = np.asarray(answer, np.float32).reshape(points.shape)[draw.checked(frame, config.size)]
                    errors["gradient"].append(angle_errors(grad, mesh.gradient(picked)))
            errors["scored gradient"].append(angle_errors(out[frame], mesh.gradient(stored)))
    stats = {k: m.stats().to_dict() for k, m in figures.items()}
    check = {"query": check_block(errors["query"], np.concatenate(errors["scored query"])),
             "gradient": check_block(errors["gradient"], np.concatenate(errors["scored gradient"]),
                                     slack=ANGLE_SLACK_DEG)}
    return out, {"clock": clock.name, "device": method.device, "order": "each frame once", **stats,
                 "gradient_over_query": stats["gradient"]["median_ms"] / stats["query"]["median_ms"], "check": check}


def gradient_how(method: SDFMethod) -> str:
    """``"central differences"`` where the method keeps the default gradient, else ``"own"``
    (analytic or autograd); a worker's method, as its class has it."""
    if isinstance(method, WorkerMethod):
        return method.gradient_kind
    return "central differences" if type(method).gradient is SDFMethod.gradient else "own"


def run_gradients(names: list[str], data: EvalSet, config: GradientConfig = GradientConfig(),
                  params: dict | None = None, log=None, isolation: Isolation | None = None) -> dict:
    """Every method of ``names`` scored and timed on ``data``, each where ``isolation`` says
    (default: its own sandboxed process where bubblewrap works; gradient and query times are
    then both round trips): the record (``schemas/gradient_result.schema.json``)."""
    t0 = time.perf_counter()
    truth = exact_gradients(data)
    isolation = isolation or Isolation(default_isolation())
    draw = Draw()                      # every method sees the same frames, points and order
    methods = {}
    for name in names:
        method = open_method(name, (params or {}).get(name), "cpu", isolation)
        try:
            entry = {"method": method_block(method), "gradient": gradient_how(method), "status": "ok", "error": None,
                     "metrics": None, "timing": None, "isolation": isolation.mode}
            try:
                pred, entry["timing"] = first_sight(method, data, config, draw)
                entry["metrics"] = gradient_metrics(pred, truth, data.sdf)
                checks = entry["timing"]["check"]
                failure = check_failure(checks["query"]) or check_failure(checks["gradient"], "deg")
                if failure:
                    entry["status"], entry["error"] = "failed", f"{name}: {failure}"
            except MethodFailure as exc:
                entry["status"], entry["error"] = "failed", f"{name}: {exc}"
        finally:
            close_method(method)
        methods[name] = entry
        if log:
            log(f"{name}: {entry['status']}")
    record = {
        "record_version": RECORD_VERSION, "kind": "gradients",
        "dataset": {**{k: data.dataset[k] for k in ("name", "version", "content_hash", "split", "observation")},
                    "frames": len(data.sample_ids), "queries_per_frame": int(data.sdf.shape[1])},
        "protocol": config.to_dict(), "methods": methods, "seconds": time.perf_counter() - t0,
        "environment": environment(), "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    return json.loads(json.dumps(record))


def validation_errors(record: dict) -> list[str]:
    """Where ``record`` breaks ``schemas/gradient_result.schema.json`` (empty when it is valid)."""
    return schema_errors("gradient_result", record)


def write_gradients(path: Path, record: dict) -> None:
    write_checked(path, record, "gradient_result")


GRADIENT_COLUMNS = ("method", "gradient", "mean deg", "median deg", "P95 deg", "within 10 deg %",
                    *(f"median deg {name}" for name, _, _ in BANDS), "query ms 1K", "gradient ms 1K", "x query")


def gradient_rows(record: dict) -> list[list[str]]:
    """One row of :data:`GRADIENT_COLUMNS` per method of a gradient record, best median first."""
    ok = [(n, e) for n, e in record["methods"].items() if e["status"] == "ok"]
    rows = []
    for name, e in sorted(ok, key=lambda item: item[1]["metrics"]["overall"]["median_deg"]):
        m, t = e["metrics"], e["timing"]
        rows.append([name, e["gradient"], number(m["overall"]["mean_deg"], ".1f"), number(m["overall"]["median_deg"], ".1f"),
                     number(m["overall"]["p95_deg"], ".1f"), number(100 * m["overall"]["within_10deg"], ".1f"),
                     *(number(m["per_band"][b]["median_deg"], ".1f") for b, _, _ in BANDS),
                     number(t["query"]["median_ms"], ".2f"), number(t["gradient"]["median_ms"], ".2f"),
                     number(t["gradient_over_query"], ".1f")])
    rows += [[name, e["gradient"], f"FAILED: {e['error']}"] + ["-"] * (len(GRADIENT_COLUMNS) - 3)
             for name, e in record["methods"].items() if e["status"] != "ok"]
    return rows


def gradient_table(record: dict) -> str:
    return "\n".join(markdown_table(GRADIENT_COLUMNS, gradient_rows(record)))
