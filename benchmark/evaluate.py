"""The evaluation runner: every method on the same frames and queries, accuracy then timing.

The harness owns the ground truth and the clock: a method gets only the inputs it declares
(:meth:`benchmark.frames.EvalSet.observation`), and its output is checked for shape and
finiteness before any metric is taken. A method that raises or returns bad output is marked
failed, with the frame; the run goes on with the other methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from baselines.base import SDFMethod
from baselines.registry import make_method
from benchmark.frames import EvalSet
from benchmark.metrics import evaluate_predictions
from benchmark.records import method_block, new_record
from benchmark.timing import clock_for, measure
from generators.errors import UserError

REFERENCE = "trimesh-gt"
SIZES = (1000, 5000, 20000, 50000)


@dataclass(frozen=True)
class EvalConfig:
    """How a run measures: the paper's 10 warm-up + 100 timed runs at 1K/5K/20K/50K queries,
    each measurement cut after ``budget_s`` seconds (``None``: never)."""

    seed: int = 0
    device: str = "cpu"
    sizes: tuple[int, ...] = SIZES
    warmup: int = 10
    runs: int = 100
    budget_s: float | None = 10.0
    timing: bool = True

    def protocol(self) -> dict:
        return {"seed": self.seed, "sizes": list(self.sizes) if self.timing else [], "warmup": self.warmup,
                "runs": self.runs, "budget_s": self.budget_s}


@dataclass
class MethodResult:
    """One method's record (DESIGN.md 2.4) and its ``(F, q)`` predictions (``None`` if it failed)."""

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


def _call(what: str, frame: str, fn: Callable):
    try:
        return fn()
    except MethodFailure as exc:
        raise MethodFailure(f"frame {frame}: {exc}") from None
    except Exception as exc:  # a method's own bug: report it, keep the run going
        raise MethodFailure(f"frame {frame}: {what} raised {type(exc).__name__}: {exc}") from None


def predict(method: SDFMethod, data: EvalSet, progress: bool = False) -> np.ndarray:
    """``(F, q)`` float32 predictions of ``method`` on every frame's queries."""
    from tqdm import tqdm

    out = np.empty(data.sdf.shape, np.float32)
    frames = tqdm(data.sample_ids, desc=method.name, unit="frame", leave=False, disable=not progress)
    for i, sid in enumerate(frames):
        obs = data.observation(i, method.inputs)
        state = _call("prepare", sid, lambda: method.prepare(obs))
        points = data.query_points[i]
        out[i] = _call("query", sid, lambda: checked(method.query(state, points), len(points)))
    return out


def time_method(method: SDFMethod, data: EvalSet, config: EvalConfig) -> dict:
    """``prepare`` on frame 0 and ``query`` at each of ``config.sizes``, timed apart."""
    clock = clock_for(method.device)
    obs = data.observation(0, method.inputs)
    sid = data.sample_ids[0]
    prepare = _call("prepare", sid, lambda: measure(lambda: method.prepare(obs), clock, config.warmup,
                                                     config.runs, config.budget_s))
    state = _call("prepare", sid, lambda: method.prepare(obs))
    query = {}
    for n in config.sizes:
        points = data.timing_points(n, config.seed)
        _call("query", sid, lambda: checked(method.query(state, points), n))
        query[str(n)] = _call("query", sid, lambda: measure(lambda: method.query(state, points), clock,
                                                             config.warmup, config.runs, config.budget_s)).to_dict()
    return {"clock": clock.name, "device": method.device, "frame": sid, "prepare": prepare.to_dict(), "query": query}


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
    try:
        predictions = predict(method, data, progress)
        record["metrics"] = evaluate_predictions(predictions, data.sdf, data.stratum)
        if config.timing:
            record["timing"] = time_method(method, data, config)
    except (MethodFailure, UserError) as exc:
        return MethodResult(name, {**record, "status": "failed", "error": f"{name}: {exc}"})
    return MethodResult(name, {**record, "status": "ok"}, predictions)


def add_speedups(results: list[MethodResult]) -> None:
    """Each timed record gets its speed-up over ``trimesh-gt`` measured in the same run: the
    ratio of median query times per size, and of median prepare + query."""
    ref = next((r for r in results if r.name == REFERENCE and r.ok and r.record.get("timing")), None)
    if ref is None:
        return
    rt = ref.record["timing"]
    for r in results:
        t = r.record.get("timing")
        if not (r.ok and t):
            continue
        sizes = [n for n in t["query"] if n in rt["query"]]
        total = {n: rt["prepare"]["median_ms"] + rt["query"][n]["median_ms"] for n in sizes}
        r.record["speedup"] = {
            "reference": REFERENCE,
            "query": {n: rt["query"][n]["median_ms"] / t["query"][n]["median_ms"] for n in sizes},
            "prepare_plus_query": {n: total[n] / (t["prepare"]["median_ms"] + t["query"][n]["median_ms"]) for n in sizes},
        }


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
