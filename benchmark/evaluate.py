"""The evaluation runner: every method on the same frames and queries, accuracy then timing.

The harness owns the ground truth and the clock: each method runs where
:class:`benchmark.harness.runner.Isolation` says (by default a sandboxed process of its own), gets only
the inputs it declares (:meth:`dataset.frames.EvalSet.observation`), and its output is checked
for shape and finiteness before any metric is taken. Calls are timed from the harness's side of
the channel, and an empty method's round trip through the same channel is measured in the same
run (``timing.channel``). A method that raises, returns bad output or does not answer in time is
marked failed, with the frame; the run goes on with the other methods. A record carries its
isolation and its provenance (:mod:`benchmark.harness.provenance`): the training data a leakage check
reads is the training record bound to the checkpoint the method loaded.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from baselines.base import SDFMethod
from benchmark.harness import first_sight
from benchmark.harness.calls import call_method, checked, predict
from benchmark.harness.first_sight import Draw
from benchmark.harness.records import method_block, new_record
from benchmark.harness.runner import (AWAKE_S, Isolation, MethodFailure, WorkerMethod, close_method, default_isolation,
                                      open_method)
from benchmark.harness.timing import MIN_RUNS, Measurement, PerfCounterClock, clock_for
from benchmark.harness.trust import trust_of
from core.errors import UserError
from core.metrics import evaluate_predictions
from core.types import Observation
from dataset.frames import EvalSet

REFERENCE = "trimesh-gt"
SIZES = (1000, 5000, 20000, 50000)


@dataclass(frozen=True)
class EvalConfig:
    """How a run measures: the paper's 10 warm-up + 100 timed runs at 1K/5K/20K/50K queries,
    each measurement cut after ``budget_s`` seconds (``None``: never) but never below
    :data:`benchmark.harness.timing.MIN_RUNS` timed runs. ``jobs`` methods are evaluated at once, each
    in its own worker process; only without timing (methods side by side would spoil each
    other's timings), and the records are the same whatever ``jobs``."""

    seed: int = 0
    device: str = "cpu"
    sizes: tuple[int, ...] = SIZES
    warmup: int = 10
    runs: int = 100
    budget_s: float | None = 10.0
    timing: bool = True
    isolation: Isolation = field(default_factory=lambda: Isolation(default_isolation()))
    jobs: int = 1

    def __post_init__(self) -> None:
        if self.runs < MIN_RUNS:
            raise UserError(f"--runs must be at least {MIN_RUNS} (a figure from fewer runs is noise), got {self.runs}")
        if self.warmup < 0:
            raise UserError(f"--warmup must be at least 0, got {self.warmup}")
        if self.jobs < 1:
            raise UserError(f"--jobs must be at least 1, got {self.jobs}")
        if self.jobs > 1 and self.timing:
            raise UserError("--jobs above 1 needs --no-timing: methods run side by side would spoil each other's "
                            "timings")
        if self.jobs > 1 and self.isolation.mode == "none":
            raise UserError("--jobs above 1 runs each method in a process of its own: use --isolation sandbox or "
                            "process")

    def protocol(self) -> dict:
        return {"seed": self.seed, "sizes": list(self.sizes) if self.timing else [], "warmup": self.warmup,
                "runs": self.runs, "budget_s": self.budget_s}


@dataclass
class MethodResult:
    """One method's record (docs/ARCHITECTURE.md, result record) and its ``(F, q)`` predictions (``None`` if it failed)."""

    name: str
    record: dict
    predictions: np.ndarray | None = field(default=None, repr=False)
    probe: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.record["status"] == "ok"


@dataclass(frozen=True)
class Probe:
    """Points off the protocol's queries that every method is also asked, on one frame: the
    leaderboard's slice picture, drawn from these stored answers rather than by running code.
    ``observation(inputs)`` gives the frame as a method declaring ``inputs`` sees it; ``points
    (M, 3)`` float32, metres; ``info`` goes into the record's ``slice``."""

    observation: Callable[[frozenset], Observation]
    points: np.ndarray
    info: dict


def time_method(method: SDFMethod, data: EvalSet, config: EvalConfig) -> dict:
    """``prepare`` and ``query`` at each of ``config.sizes``, timed apart, answers unscored: the
    channel's floor (:func:`channel_floor`, an empty method, whose answers mean nothing). A
    method's own figures come from :func:`benchmark.harness.first_sight.measure`, where every timed
    answer is checked and no frame is shown twice.

    Consecutive calls are on other frames (the eval set's frames in turn, again and again) and
    every query call on points drawn anew for it by the strata law
    (:meth:`EvalSet.timing_points`); each figure gets its warm-up, then at least
    :data:`benchmark.harness.timing.MIN_RUNS` timed calls (:class:`Measurement`).
    """
    isolated = isinstance(method, WorkerMethod)
    clock = PerfCounterClock() if isolated else clock_for(method.device)
    figures = {"prepare": Measurement(config.warmup, config.runs, config.budget_s),
               **{str(n): Measurement(config.warmup, config.runs, config.budget_s) for n in config.sizes}}
    with method.kept_awake() if isolated else nullcontext():
        call = _timed_calls(method, data, config, clock, figures)
    timing = {"clock": clock.name, "device": method.device, "frames": len(set(data.sample_ids[:call])),
              "basis": "harness round trip" if isolated else "in-process call",
              "prepare": figures["prepare"].stats().to_dict(),
              "query": {str(n): figures[str(n)].stats().to_dict() for n in config.sizes}}
    return {**timing, "awake_s": AWAKE_S} if isolated else timing


def _timed_calls(method: SDFMethod, data: EvalSet, config: EvalConfig, clock, figures: dict) -> int:
    """Feed ``figures`` call by call (see :func:`time_method`); the number of frames cycled through."""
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
    return call


def channel_floor(data: EvalSet, config: EvalConfig) -> dict | None:
    """The timing of an empty method (:class:`benchmark.harness.worker.Empty`, the sensor-track inputs)
    through this run's channel and protocol: the floor under every isolated figure (``None``
    in-process, where there is no channel)."""
    if config.isolation.mode == "none":
        return None
    with WorkerMethod(None, None, "cpu", config.isolation) as empty:
        timing = time_method(empty, data, config)
    return {"prepare": timing["prepare"], "query": timing["query"]}


def _probe(method: SDFMethod, probe: Probe) -> np.ndarray:
    state = call_method("prepare", "slice", lambda: method.prepare(probe.observation(method.inputs)))
    return call_method("query", "slice", lambda: checked(method.query(state, probe.points), len(probe.points)))


def _training(method: SDFMethod, record: dict, data: EvalSet) -> str | None:
    """Fill in the record's isolation, provenance, log and training data; what is wrong with
    the training data against this split."""
    trust = trust_of(method)
    record["isolation"], record["method"]["training_data"] = trust.isolation, trust.trained_on
    if trust.provenance is not None:
        record["provenance"], record["log"] = trust.provenance, method.log_path.name
    return trust.leak(data.identity)


def evaluate_method(name: str, data: EvalSet, config: EvalConfig, params: dict[str, str] | None = None,
                    strict: bool = True, progress: bool = False, floor: dict | None = None,
                    probe: Probe | None = None, draw: Draw | None = None) -> MethodResult:
    """Build, run and measure one method where ``config.isolation`` says. With ``strict``, a
    method that cannot be built (unknown name, bad parameter) is a :class:`UserError`; otherwise
    it is a failed record too. With timing, accuracy and timing are one pass in which every
    frame is shown once and every timed answer is checked (:mod:`benchmark.harness.first_sight`, on
    ``draw``, shared by the methods of one run); ``floor`` (:func:`channel_floor`) goes into the
    timing; the method's answers on ``probe`` are kept beside its predictions."""
    record = new_record(name, data, config.protocol())
    try:
        method = open_method(name, params, config.device, config.isolation)
    except UserError as exc:
        if strict:
            raise
        return MethodResult(name, {**record, "status": "failed", "error": str(exc)})
    except MethodFailure as exc:
        return MethodResult(name, {**record, "status": "failed", "error": f"{name}: {exc}"})
    def refused(leak: str) -> MethodResult:
        message = f"{name} may not be scored on this split: {leak}"
        if strict:
            raise UserError(message)
        return MethodResult(name, {**record, "status": "failed", "error": message})

    try:
        record["method"] = method_block(method)
        leak = _training(method, record, data)
        if leak:
            return refused(leak)
        try:
            if config.timing:
                predictions, timing, errors = first_sight.measure(
                    method, data, config.sizes, config.warmup, config.runs, config.budget_s, draw or Draw())
            else:
                predictions = predict(method, data, progress)
            record["metrics"] = evaluate_predictions(predictions, data.sdf, data.stratum, data.groups(), config.seed,
                                                     data.seen)
            answers = _probe(method, probe) if probe is not None else None
            if config.timing:
                timing["check"] = first_sight.check_block(errors, predictions - data.sdf)
                record["timing"] = {**timing, "channel": floor} if floor is not None else timing
                if first_sight.check_failure(timing["check"]):
                    raise MethodFailure(first_sight.check_failure(timing["check"]))
        except (MethodFailure, UserError) as exc:
            return MethodResult(name, {**record, "status": "failed", "error": f"{name}: {exc}"})
        if probe is not None:
            record["slice"] = probe.info
        leak = _training(method, record, data) if isinstance(method, WorkerMethod) else None
        if leak:                                   # a checkpoint it loaded only once it ran counts too
            return refused(leak)
        return MethodResult(name, {**record, "status": "ok"}, predictions, answers)
    finally:
        close_method(method)


def speedup_block(timing: dict, reference: dict) -> dict:
    """The speed-up of a method with ``timing`` over the ``reference`` timing of the same run: the
    ratio of median query times per size, and of median prepare + query. The reference's own
    medians and run counts go with it, so a record's speed-ups can be checked from it alone."""
    sizes = [n for n in timing["query"] if n in reference["query"]]
    ref_total = {n: reference["prepare"]["median_ms"] + reference["query"][n]["median_ms"] for n in sizes}
    return {
        "reference": REFERENCE,
        "basis": timing.get("basis", "in-process call"),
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
                     on_result: Callable[[MethodResult], None] = lambda _: None,
                     probe: Probe | None = None) -> list[MethodResult]:
    """Every method of ``names`` on the same frames and queries, one after the other, or
    ``config.jobs`` at a time (each result is handed to ``on_result`` as soon as it and those
    before it are done, in the order of ``names``); then the speed-ups. ``log`` gets progress
    lines (and, one method at a time, a progress bar). With timing and isolation, the
    channel's floor is measured first (:func:`channel_floor`)."""
    if config.timing and len(data.sample_ids) < config.warmup + MIN_RUNS:
        raise UserError(f"timing shows each frame once: it needs at least --warmup + {MIN_RUNS} = "
                        f"{config.warmup + MIN_RUNS} frames, the run has {len(data.sample_ids)} (evaluate more "
                        "--frames, lower --warmup, or --no-timing)")
    floor = channel_floor(data, config) if config.timing else None
    draw = Draw()
    if log and floor:
        log(f"channel floor ({config.isolation.mode}): prepare {floor['prepare']['median_ms']:.3f} ms, query "
            + ", ".join(f"{n}: {t['median_ms']:.3f} ms" for n, t in floor["query"].items()) + " (medians)")

    def run(name: str) -> MethodResult:
        if log:
            log(f"{name}: {len(data.sample_ids)} frames x {data.sdf.shape[1]} queries"
                + (f", then timing at {', '.join(map(str, config.sizes))} queries" if config.timing else ""))
        return evaluate_method(name, data, config, (params or {}).get(name), strict=len(names) == 1,
                               progress=log is not None and config.jobs == 1, floor=floor, probe=probe, draw=draw)

    results = []
    with ThreadPoolExecutor(max_workers=config.jobs) as pool:   # each thread drives one worker process
        for result in (pool.map(run, names) if config.jobs > 1 else map(run, names)):
            if log and not result.ok:
                log(f"{result.name}: FAILED: {result.record['error']}")
            on_result(result)
            results.append(result)
    add_speedups(results)
    return results
