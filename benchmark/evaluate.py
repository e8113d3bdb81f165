"""The evaluation runner: every method on the same frames and queries, accuracy then timing.

The harness owns the ground truth and the clock: a method gets only the inputs it declares
(:meth:`dataset.frames.EvalSet.observation`), and its output is checked for shape and
finiteness before any metric is taken. A method that raises or returns bad output is marked
failed, with the frame; the run goes on with the other methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from baselines.base import SDFMethod
from baselines.registry import make_method
from benchmark.records import method_block, new_record
from benchmark.timing import MIN_RUNS, Measurement, clock_for
from core.errors import UserError
from core.metrics import evaluate_predictions
from dataset.frames import EvalSet
from dataset.leakage import training_overlap

REFERENCE = "trimesh-gt"
SIZES = (1000, 5000, 20000, 50000)


@dataclass(frozen=True)
class EvalConfig:
    """How a run measures: the paper's 10 warm-up + 100 timed runs at 1K/5K/20K/50K queries,
    each measurement cut after ``budget_s`` seconds (``None``: never) but never below
    :data:`benchmark.timing.MIN_RUNS` timed runs."""

    seed: int = 0
    device: str = "cpu"
    sizes: tuple[int, ...] = SIZES
    warmup: int = 10
    runs: int = 100
    budget_s: float | None = 10.0
    timing: bool = True

    def __post_init__(self) -> None:
        if self.runs < MIN_RUNS:
            raise UserError(f"--runs must be at least {MIN_RUNS} (a figure from fewer runs is noise), got {self.runs}")
        if self.warmup < 0:
            raise UserError(f"--warmup must be at least 0, got {self.warmup}")

    def protocol(self) -> dict:
        return {"seed": self.seed, "sizes": list(self.sizes) if self.timing else [], "warmup": self.warmup,
                "runs": self.runs, "budget_s": self.budget_s}


@dataclass
class MethodResult:
    """One method's record (docs/ARCHITECTURE.md, result record) and its ``(F, q)`` predictions (``None`` if it failed)."""

    name: str
    record: dict
    predictions: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.record["status"] == "ok"


class MethodFailure(Exception):
    """A method raised or returned unusable output; the message says on which frame."""


def checked(output, count: int) -> np.ndarray:
    """``output`` as ``(count,)`` float32, or :class:`MethodFailure` saying what is wrong with it."""
    try:
        out = np.asarray(output, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise MethodFailure(f"query returned {type(output).__name__}, not an array of floats ({exc})") from None
    if out.shape != (count,):
        raise MethodFailure(f"query returned shape {out.shape} for {count} points, expected ({count},)")
    bad = ~np.isfinite(out)
    if bad.any():
        raise MethodFailure(f"query returned {int(bad.sum())} NaN/inf values of {count}")
    return out


def call_method(what: str, frame: str, fn: Callable):
    """``fn()``, a call into a method: whatever it raises becomes a :class:`MethodFailure` that
    names the frame, so that only the method's own errors are the method's (the harness's
    code runs outside such calls, and its errors stay errors of the run)."""
    try:
        return fn()
    except MethodFailure as exc:
        raise MethodFailure(f"frame {frame}: {exc}") from None
    except Exception as exc:  # a method's own bug: report it, keep the run going
        raise MethodFailure(f"frame {frame}: {what} raised {type(exc).__name__}: {exc}") from None


def predict(method: SDFMethod, data: EvalSet, progress: bool = False, uncertainty: bool = False):
    """``(F, q)`` float32 predictions of ``method`` on every frame's queries; with
    ``uncertainty``, the pair ``(predictions, spread)``, ``spread (F, q)`` the method's
    :meth:`SDFMethod.uncertainty` (``None`` when it gives none; then it is asked on frame 0 only)."""
    from tqdm import tqdm

    out = np.empty(data.sdf.shape, np.float32)
    spread = np.empty(data.sdf.shape, np.float32) if uncertainty else None
    frames = tqdm(data.sample_ids, desc=method.name, unit="frame", leave=False, disable=not progress)
    for i, sid in enumerate(frames):
        obs = data.observation(i, method.inputs)
        state = call_method("prepare", sid, lambda: method.prepare(obs))
        points = data.query_points[i]
        if spread is None:
            out[i] = call_method("query", sid, lambda: checked(method.query(state, points), len(points)))
            continue
        pred, given = call_method("query", sid, lambda: method.query_with_uncertainty(state, points))
        out[i] = call_method("query", sid, lambda: checked(pred, len(points)))
        if given is None:
            spread = None
            continue
        spread[i] = call_method("uncertainty", sid, lambda: checked(given, len(points)))
        if (spread[i] <= 0).any():
            raise MethodFailure(f"frame {sid}: uncertainty returned values <= 0 (a spread must be positive)")
    return (out, spread) if uncertainty else out


def time_method(method: SDFMethod, data: EvalSet, config: EvalConfig) -> dict:
    """``prepare`` and ``query`` at each of ``config.sizes``, timed apart.

    Every call is on another frame (the eval set's frames in turn) and every query call on
    points drawn anew for it by the strata law (:meth:`EvalSet.timing_points`), so a method
    that memoises gains nothing; each figure gets its warm-up, then at least
    :data:`benchmark.timing.MIN_RUNS` timed calls (:class:`Measurement`).
    """
    clock = clock_for(method.device)
    figures = {"prepare": Measurement(config.warmup, config.runs, config.budget_s),
               **{str(n): Measurement(config.warmup, config.runs, config.budget_s) for n in config.sizes}}
    call = 0
    while any(m.next_call() for m in figures.values()):
        frame = call % len(data.sample_ids)
        sid = data.sample_ids[frame]
        obs = data.observation(frame, method.inputs)
        kind = figures["prepare"].next_call()
        ms, state = call_method("prepare", sid, lambda: clock.time_ms(lambda: method.prepare(obs)))
        if kind:
            figures["prepare"].add(kind, ms, sid)
        for n in config.sizes:
            kind = figures[str(n)].next_call()
            if kind is None:
                continue
            points = data.timing_points(frame, n, config.seed, call)
            ms, out = call_method("query", sid, lambda: clock.time_ms(lambda: method.query(state, points)))
            call_method("query", sid, lambda: checked(out, n))
            figures[str(n)].add(kind, ms, sid)
        call += 1
    return {"clock": clock.name, "device": method.device, "frames": len(set(data.sample_ids[:call])),
            "prepare": figures["prepare"].stats().to_dict(),
            "query": {str(n): figures[str(n)].stats().to_dict() for n in config.sizes}}


def evaluate_method(name: str, data: EvalSet, config: EvalConfig, params: dict[str, str] | None = None,
                    strict: bool = True, progress: bool = False) -> MethodResult:
    """Build, run and measure one method. With ``strict``, a method that cannot be built (unknown
    name, bad parameter) is a :class:`UserError`; otherwise it is a failed record too."""
    record = new_record(name, data, config.protocol())
    try:
        method = make_method(name, params, config.device)
    except UserError as exc:
        if strict:
            raise
        return MethodResult(name, {**record, "status": "failed", "error": str(exc)})
    record["method"] = method_block(method)
    leak = training_overlap(method.training_data(), data.identity)
    if leak:
        message = f"{name} may not be scored on this split: {leak}"
        if strict:
            raise UserError(message)
        return MethodResult(name, {**record, "status": "failed", "error": message})
    try:
        predictions = predict(method, data, progress)
        record["metrics"] = evaluate_predictions(predictions, data.sdf, data.stratum, data.groups(), config.seed)
        if config.timing:
            record["timing"] = time_method(method, data, config)
    except (MethodFailure, UserError) as exc:
        return MethodResult(name, {**record, "status": "failed", "error": f"{name}: {exc}"})
    return MethodResult(name, {**record, "status": "ok"}, predictions)


def speedup_block(timing: dict, reference: dict) -> dict:
    """The speed-up of a method with ``timing`` over the ``reference`` timing of the same run: the
    ratio of median query times per size, and of median prepare + query. The reference's own
    medians and run counts go with it, so a record's speed-ups can be checked from it alone."""
    sizes = [n for n in timing["query"] if n in reference["query"]]
    ref_total = {n: reference["prepare"]["median_ms"] + reference["query"][n]["median_ms"] for n in sizes}
    return {
        "reference": REFERENCE,
        "query": {n: reference["query"][n]["median_ms"] / timing["query"][n]["median_ms"] for n in sizes},
        "prepare_plus_query": {n: ref_total[n] / (timing["prepare"]["median_ms"] + timing["query"][n]["median_ms"])
                               for n in sizes},
        "reference_timing": {"prepare": {k: reference["prepare"][k] for k in ("median_ms", "runs")},
                             "query": {n: {k: reference["query"][n][k] for k in ("median_ms", "runs")} for n in sizes}},
    }


def add_speedups(results: list[MethodResult]) -> None:
    """Each timed record gets its speed-up over ``trimesh-gt`` measured in the same run."""
    ref = next((r for r in results if r.name == REFERENCE and r.ok and r.record.get("timing")), None)
    if ref is None:
        return
    for r in results:
        if r.ok and r.record.get("timing"):
            r.record["speedup"] = speedup_block(r.record["timing"], ref.record["timing"])


def evaluate_methods(names: list[str], data: EvalSet, config: EvalConfig,
                     params: dict[str, dict[str, str]] | None = None,
                     log: Callable[[str], None] | None = None,
                     on_result: Callable[[MethodResult], None] = lambda _: None) -> list[MethodResult]:
    """Every method of ``names`` on the same frames and queries, one after the other (each
    result is handed to ``on_result`` as soon as it is done); then the speed-ups. ``log``
    gets progress lines (and turns on a progress bar)."""
    results = []
    for name in names:
        if log:
            log(f"{name}: {len(data.sample_ids)} frames x {data.sdf.shape[1]} queries"
                + (f", then timing at {', '.join(map(str, config.sizes))} queries" if config.timing else ""))
        result = evaluate_method(name, data, config, (params or {}).get(name), strict=len(names) == 1,
                                 progress=log is not None)
        if log and not result.ok:
            log(f"{name}: FAILED: {result.record['error']}")
        on_result(result)
        results.append(result)
    add_speedups(results)
    return results
