"""The streaming track: each method replays every take of a contiguous set in time order
(``docs/streaming.md``), and is scored on what moving people do to a distance field.

Per take the harness calls ``reset()``, then per frame ``update(observation, t)`` and ``query``
of the frame's stored queries, both timed from the harness's side of the channel (the method
runs where :class:`benchmark.harness.runner.Isolation` says, as in ``evaluate``); then, untimed, the
method's spread at the same points (if it gives one), the take's fixed points (jitter) and the
frame's vacated points (ghosts). A method that remembers nothing runs unchanged: its ``update``
is ``prepare``.

The record (``schemas/stream_result.schema.json``) carries the accuracy and safety of every
frame's answers (observed / occluded split included), and for moving people
(:mod:`benchmark.stream_truth`):

* ``per_speed``: the error by the speed of the nearest surface point (still, moving, fast);
* ``lag``: the shift s (frames, and ms) whose ground truth, of frame t - s, the answers at t
  match best (MAE), over the frames where every shift lies inside the take;
* ``ghost``: per frame, the volume (litres) of the space the body left in the last 0.5 s that
  the method still calls inside, and its share of that vacated space;
* ``jitter``: the RMS frame-to-frame change of the error at fixed points within 25 cm of the
  body (what the field does that the body does not);

and its calibration on the val split's replay at alpha = 1 % (:mod:`core.conformal`,
the variant that gives up the least clearance on val), whose test margin and the latency
(median update + median query of the frame's queries) give the separation cost
(:func:`core.metrics.separation_cost`).
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from baselines.base import SDFMethod
from benchmark.harness.calls import call_method, checked
from benchmark.harness.record_kinds import kind_named
from benchmark.harness.records import method_block, new_record
from benchmark.harness.runner import Isolation, MethodFailure, WorkerMethod, close_method, open_method
from benchmark.harness.timing import PerfCounterClock, TimingStats, clock_for
from benchmark.harness.trust import trust_of
from benchmark.stream_truth import LAG_SHIFTS, SPEED_BANDS, MotionTruth
from core import intervals
from core.conformal import calibrate
from core.metrics import APPROACH_SPEEDS_M_S, SAFETY_RANGE_M, accuracy, evaluate_predictions, separation_cost
from dataset.streams import Stream
from runtime.safe_sdf import best_variant

ALPHA = 0.01
WARMUP = 10        # the first calls of a replay are answered but not timed


@dataclass
class Answers:
    """What a method answered over a stream: ``pred (F, q)`` at the frames' queries, ``spread
    (F, q)`` or ``None``, ``jitter (F, P)`` at the takes' fixed points, ``ghost[f]`` at frame f's
    vacated points (``None`` where there are none), and the harness-side times (ms) of every
    ``update`` and ``query``."""

    pred: np.ndarray
    spread: np.ndarray | None
    jitter: np.ndarray
    ghost: list
    update_ms: list
    query_ms: list


def replay(method: SDFMethod, stream: Stream, truth: MotionTruth, clock) -> Answers:
    """Every take of ``stream`` through ``method`` (see the module); a method's error is a
    :class:`benchmark.harness.runner.MethodFailure` naming the frame."""
    data = stream.data
    frames, q = data.sdf.shape
    out = Answers(np.empty((frames, q), np.float32), np.empty((frames, q), np.float32), np.empty(truth.jitter_sdf.shape,
                  np.float32), [None] * frames, [], [])
    for take in stream.takes:
        call_method("reset", take.name, method.reset)
        fixed = truth.jitter_points[take.name]
        for r, t in zip(take.frames, take.times):
            sid, obs, points = data.sample_ids[r], data.observation(r, method.inputs), data.query_points[r]
            ms, state = call_method("update", sid, lambda: clock.time_ms(lambda: method.update(obs, float(t))))
            out.update_ms.append(ms)
            ms, values = call_method("query", sid, lambda: clock.time_ms(lambda: method.query(state, points)))
            out.query_ms.append(ms)
            out.pred[r] = call_method("query", sid, lambda: checked(values, len(points)))
            if out.spread is not None:
                given = call_method("uncertainty", sid, lambda: method.uncertainty(state, points))
                if given is None:
                    out.spread = None
                else:
                    out.spread[r] = call_method("uncertainty", sid, lambda: checked(given, len(points)))
                    if (out.spread[r] <= 0).any():
                        raise MethodFailure(f"frame {sid}: uncertainty returned values <= 0 (a spread must be positive)")
            out.jitter[r] = call_method("query", sid, lambda: checked(method.query(state, fixed), len(fixed)))
            probe = truth.ghosts[r]
            if probe is not None and len(probe.points):
                out.ghost[r] = call_method("query", sid, lambda: checked(method.query(state, probe.points),
                                                                         len(probe.points)))
    return out


def _take_groups(stream: Stream) -> np.ndarray:
    """``(F,)`` each frame's take index (the unit the intervals resample)."""
    groups = np.empty(len(stream.data.sample_ids), np.int64)
    for i, take in enumerate(stream.takes):
        groups[list(take.frames)] = i
    return groups


def speed_block(pred: np.ndarray, gt: np.ndarray, speed: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> dict:
    """Accuracy and missed contacts of the points in each of :data:`SPEED_BANDS`, with intervals."""
    out = {}
    for name, lo, hi in SPEED_BANDS:
        sel = (speed >= lo) & (speed < hi)
        inside = sel & (gt < 0)
        out[name] = {**accuracy(pred[sel], gt[sel]),
                     "missed_contact_rate": float(np.mean(pred[inside] > 0)) if inside.any() else None,
                     "ci95": intervals.accuracy_ci(pred[sel], gt[sel], groups[sel], weights)}
    return out


def lag_block(pred: np.ndarray, shifted: np.ndarray, fps: float) -> dict:
    """The MAE of ``pred (F, q)`` against each shifted ground truth ``(S, F, q)`` over the frames
    where every shift is defined, and the shift that minimises it (frames and ms)."""
    common = ~np.isnan(shifted[:, :, 0]).any(axis=0)
    if not common.any():                    # every take is shorter than the shifts: no lag to tell
        return {"frames_scored": 0, "shifts_frames": list(LAG_SHIFTS), "mae": None, "lag_frames": None,
                "lag_ms": None, "mae_gain_m": None}
    mae = [float(np.abs(pred[common] - shifted[s][common]).mean()) for s in range(len(LAG_SHIFTS))]
    best = int(np.argmin(mae))
    return {"frames_scored": int(common.sum()), "shifts_frames": list(LAG_SHIFTS), "mae": mae,
            "lag_frames": LAG_SHIFTS[best], "lag_ms": 1000.0 * LAG_SHIFTS[best] / fps,
            "mae_gain_m": mae[LAG_SHIFTS.index(0)] - mae[best]}


def ghost_litres(answers: Answers, truth: MotionTruth) -> tuple[list[int], np.ndarray]:
    """The frames with vacated space, and per frame the litres of it the method calls inside."""
    rows = [r for r, p in enumerate(truth.ghosts) if p is not None]
    return rows, np.array([truth.ghosts[r].cell_l * float(np.sum(answers.ghost[r] < 0)) if answers.ghost[r] is not None
                           else 0.0 for r in rows])


def ghost_block(answers: Answers, truth: MotionTruth, groups: np.ndarray, weights: np.ndarray) -> dict:
    """Per frame with vacated space, the litres the method still calls inside; their mean (and
    interval over takes), the vacated litres, and the share of the vacated space called inside."""
    rows, ghost = ghost_litres(answers, truth)
    vacated = np.array([truth.ghosts[r].cell_l * len(truth.ghosts[r].points) for r in rows])
    g = groups[rows]
    return {"frames": len(rows), "ghost_volume_l": float(ghost.mean()) if rows else None,
            "ghost_volume_ci95": intervals.mean_ci(ghost, g, weights) if rows else None,
            "vacated_volume_l": float(vacated.mean()) if rows else None,
            "ghost_share": float(ghost.sum() / vacated.sum()) if rows and vacated.sum() > 0 else None}


def jitter_block(answers: Answers, truth: MotionTruth, stream: Stream, groups: np.ndarray, weights: np.ndarray) -> dict:
    """RMS of the frame-to-frame change of the error at each take's fixed points, where the point
    lies within 25 cm of the body in both frames (metres), with its interval over takes."""
    steps, owner = [], []
    err = answers.jitter.astype(np.float64) - truth.jitter_sdf
    for take in stream.takes:
        rows = list(take.frames)
        for a, b in zip(rows, rows[1:]):
            near = (np.abs(truth.jitter_sdf[a]) < SAFETY_RANGE_M) & (np.abs(truth.jitter_sdf[b]) < SAFETY_RANGE_M)
            steps.append(err[b][near] - err[a][near])
            owner.append(np.full(int(near.sum()), groups[b]))
    change = np.concatenate(steps) if steps else np.zeros(0)
    who = np.concatenate(owner) if owner else np.zeros(0, np.int64)
    if not change.size:
        return {"points": 0, "jitter_m": None, "jitter_ci95": None}
    ms = intervals.weighted_means(change ** 2, who, weights)
    return {"points": int(change.size), "jitter_m": float(np.sqrt(np.mean(change ** 2))),
            "jitter_ci95": intervals.interval(np.sqrt(ms))}


def stream_metrics(answers: Answers, stream: Stream, truth: MotionTruth, seed: int = 0) -> dict:
    """The record's ``metrics`` (as ``evaluate``'s, over every frame's answers) and ``motion`` blocks."""
    data = stream.data
    groups = _take_groups(stream)
    per_point = np.repeat(groups[:, None], data.sdf.shape[1], axis=1).ravel()
    weights = intervals.replicate_weights(groups, seed)
    pred, gt = answers.pred.astype(np.float64).ravel(), data.sdf.astype(np.float64).ravel()
    metrics = evaluate_predictions(answers.pred, data.sdf, data.stratum, per_point.reshape(data.sdf.shape), seed,
                                   data.seen)
    motion = {"per_speed": speed_block(pred, gt, truth.speed.ravel(), per_point, weights),
              "lag": lag_block(answers.pred.astype(np.float64), truth.shifted_sdf, stream.fps),
              "ghost": ghost_block(answers, truth, groups, weights),
              "jitter": jitter_block(answers, truth, stream, groups, weights)}
    return {"metrics": metrics, "motion": motion}


def calibration_split(answers: Answers, stream: Stream) -> dict:
    """The ``pred``, ``gt``, ``groups`` and ``spread`` of a replay, as :func:`core.conformal.calibrate` takes them."""
    groups = np.repeat(_take_groups(stream)[:, None], stream.data.sdf.shape[1], axis=1).ravel()
    return {"pred": answers.pred.ravel(), "gt": stream.data.sdf.ravel(), "groups": groups,
            "spread": None if answers.spread is None else answers.spread.ravel()}


def calibration_block(val: dict, test: dict, seed: int = 0) -> dict:
    """The margin at :data:`ALPHA` fitted on the val replay, every variant's outcome, and the
    variant chosen on val with its test outcome."""
    results = calibrate(val, test, alphas=(ALPHA,), seed=seed)
    variant = best_variant(results, ALPHA)
    chosen = results[f"{ALPHA:g}"][variant]
    return {"alpha": ALPHA, "variant": variant, "results": results[f"{ALPHA:g}"],
            "margin_m": chosen["test"]["mean_margin_m"], "clearance_given_up_m": chosen["test"]["clearance_given_up_m"],
            "clearance_given_up_ci95": chosen["test"]["clearance_given_up_ci95"],
            "violation_rate": chosen["test"]["violation_rate"]}


def timing_block(answers: Answers, clock, isolated: bool, frames: int) -> dict:
    """Median and p90 of the timed ``update`` and ``query`` calls (after :data:`WARMUP`), and the latency."""
    update = TimingStats.of(answers.update_ms[WARMUP:], WARMUP, frames).to_dict()
    query = TimingStats.of(answers.query_ms[WARMUP:], WARMUP, frames).to_dict()
    return {"clock": clock.name, "basis": "harness round trip" if isolated else "in-process call",
            "update": update, "query": query, "latency_ms": update["median_ms"] + query["median_ms"]}


@dataclass(frozen=True)
class StreamConfig:
    """How a streaming run measures: ``seed`` (the queries and the intervals), ``device``, and
    where each method runs (``isolation``)."""

    seed: int
    device: str
    isolation: Isolation


def stream_method(name: str, params: dict | None, test: Stream, val: Stream, truth: MotionTruth,
                  val_truth: MotionTruth, config: StreamConfig) -> tuple[dict, tuple[Answers, Answers] | None]:
    """One method's streaming record, and its test and val answers (``None`` if it failed)."""
    record = {**new_record(name, test.data, {"seed": config.seed, "fps": test.fps, "takes": len(test.takes),
                                             "lag_shifts_frames": list(LAG_SHIFTS), "warmup": WARMUP}),
              "kind": "stream", "record_version": kind_named("stream").version, "calibration_dataset": {"split": val.data.dataset["split"], "frames":
                                                        len(val.data.sample_ids), "takes": len(val.takes)}}
    try:
        method = open_method(name, params, config.device, config.isolation)
    except MethodFailure as exc:
        return {**record, "error": f"{name}: {exc}"}, None
    try:
        record["method"] = method_block(method)
        trust = trust_of(method)
        record["isolation"], record["method"]["training_data"] = trust.isolation, trust.trained_on
        for data in (test.data, val.data):
            leak = trust.leak(data.identity)
            if leak:
                return {**record, "error": f"{name} may not be scored on this split: {leak}"}, None
        isolated = isinstance(method, WorkerMethod)
        clock = PerfCounterClock() if isolated else clock_for(method.device)
        try:
            with method.kept_awake() if isolated else nullcontext():
                answers = replay(method, test, truth, clock)
                val_answers = replay(method, val, val_truth, clock)
        except MethodFailure as exc:
            return {**record, "error": f"{name}: {exc}"}, None
        record.update(stream_metrics(answers, test, truth, config.seed))
        record["calibration"] = calibration_block(calibration_split(val_answers, val),
                                                  calibration_split(answers, test), config.seed)
        record["timing"] = timing_block(answers, clock, isolated, len(test.data.sample_ids))
        record["separation_m"] = {f"{v:g}": separation_cost(record["calibration"]["margin_m"],
                                                            record["timing"]["latency_ms"], v)
                                  for v in APPROACH_SPEEDS_M_S}
        return {**record, "status": "ok"}, (answers, val_answers)
    finally:
        close_method(method)


def paired_block(ours: Answers, parent: Answers, parent_name: str, stream: Stream, truth: MotionTruth,
                 seed: int = 0) -> dict:
    """A method against ``parent`` on the same frames: the mean difference (ours - parent) of the
    absolute error, of the absolute error within 25 cm, and of the ghost litres per frame, each
    with its 95 % interval over takes (paired: the same takes drawn for both)."""
    groups = _take_groups(stream)
    weights = intervals.replicate_weights(groups, seed)
    gt = stream.data.sdf.astype(np.float64)
    per_point = np.repeat(groups[:, None], gt.shape[1], axis=1)
    diff = np.abs(ours.pred - gt) - np.abs(parent.pred - gt)
    near = np.abs(gt) < SAFETY_RANGE_M
    rows, ours_l = ghost_litres(ours, truth)
    ghost = ours_l - ghost_litres(parent, truth)[1]
    return {"parent": parent_name,
            "mae_difference_m": float(diff.mean()), "mae_difference_ci95": intervals.mean_ci(diff.ravel(), per_point.ravel(),
                                                                                             weights),
            "near_mae_difference_m": float(diff[near].mean()),
            "near_mae_difference_ci95": intervals.mean_ci(diff[near], per_point[near], weights),
            "ghost_difference_l": float(ghost.mean()) if rows else None,
            "ghost_difference_ci95": intervals.mean_ci(ghost, groups[rows], weights) if rows else None}
