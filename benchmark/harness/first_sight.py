"""Accuracy and timing in one pass, each frame shown once: no timed answer goes unscored, and no
call is a repeat.

The frames are visited in an order drawn from the operating system's randomness
(:func:`secrets.randbits`), each once. On a frame the method is asked ``prepare``, then, in an
order drawn the same way, the frame's stored queries (the answer the accuracy metrics score)
and one query per timed size on points drawn anew by the strata law
(:meth:`dataset.frames.EvalSet.timing_points`). The calls look alike from the method's side (the
stored queries follow the same law, and 1K of them is a timed size), every call is timed from
the harness's side while its figure wants runs, and every timed answer is checked:
:data:`CHECK_POINTS` of its points, picked after it answered, against the exact ground truth of
the frame's mesh (:class:`generators.ground_truth.MeshSDF`). A method that answers well when
scored and cheaply (or from a memo) when timed shows a timed median error above its scored
one and fails (:func:`check_block`). A figure gets at most ``frames - warmup`` timed runs: the paper's
100 need 110 frames.
"""

from __future__ import annotations

import secrets
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from baselines.base import SDFMethod
from benchmark.harness.calls import call_method, checked
from benchmark.harness.runner import AWAKE_S, WorkerMethod
from benchmark.harness.timing import Measurement, PerfCounterClock, clock_for
from core.errors import UserError
from dataset.frames import EvalSet
from generators.ground_truth import MeshSDF

CHECK_POINTS = 64           # of each timed answer, compared with the exact ground truth
CHECK_RATIO = 1.5           # a timed median error above CHECK_RATIO x the scored one + CHECK_SLACK_M fails the record
CHECK_SLACK_M = 0.002


@dataclass
class Draw:
    """What one run draws for every method it scores, from the OS's randomness, so that methods
    scored together see the same frames, points and order (a paired comparison): ``seed`` for the
    timing points, and the truth of each checked point, computed once per run (``truth``)."""

    seed: int = field(default_factory=lambda: secrets.randbits(63))
    truth: dict = field(default_factory=dict)
    _mesh: tuple[int, MeshSDF] | None = None           # the last frame's mesh: methods visit frames in one order

    def order(self, count: int) -> np.ndarray:
        return np.random.default_rng([self.seed, 1]).permutation(count)

    def calls(self, frame: int, sizes: tuple[int, ...]) -> list[int | None]:
        """The order of a frame's query calls: ``None`` is the accuracy call, a number a timed size."""
        calls: list[int | None] = [None, *sizes]
        return [calls[i] for i in np.random.default_rng([self.seed, 2, frame]).permutation(len(calls))]

    def checked(self, frame: int, size: int) -> np.ndarray:
        return np.sort(np.random.default_rng([self.seed, 3, frame, size]).choice(size, min(CHECK_POINTS, size),
                                                                                  replace=False))

    def true_sdf(self, data: EvalSet, frame: int, size: int, points: np.ndarray) -> np.ndarray:
        """The exact SDF at the checked points of ``(frame, size)``'s timed call (cached: every method gets these points)."""
        key = (frame, size)
        if key not in self.truth:
            if self._mesh is None or self._mesh[0] != frame:
                self._mesh = (frame, MeshSDF(data.vertices[frame], data.faces, check=False))
            self.truth[key] = self._mesh[1](points[self.checked(frame, size)]).astype(np.float32)
        return self.truth[key]


def check_block(errors: list[np.ndarray], scored: np.ndarray, slack: float = CHECK_SLACK_M) -> dict:
    """The record's ``timing.check``: the error of the checked timed points against the scored
    errors ``scored`` (absolute, any shape; metres, or degrees for gradients with their own
    ``slack``). The test is on medians (robust to the heavy tails a few sign flips give a small
    sample); the MAEs are reported beside them."""
    err = np.concatenate(errors) if errors else np.zeros(0, np.float32)
    scored = np.abs(np.asarray(scored, np.float64)).ravel()
    limit = CHECK_RATIO * float(np.median(scored)) + slack
    median = float(np.median(err)) if len(err) else None
    return {"points": int(len(err)), "mae": float(err.mean()) if len(err) else None, "median": median,
            "scored_mae": float(scored.mean()), "scored_median": float(np.median(scored)), "limit": float(limit),
            "ok": median is None or median <= limit}


def check_failure(check: dict, unit: str = "m") -> str | None:
    """What is wrong with a :func:`check_block` that did not hold (``None``: it held); its
    errors are in ``unit`` (``deg`` for gradients)."""
    if check["ok"]:
        return None
    return (f"its timed answers are worse than its scored ones: median error {check['median']:.4f} {unit} (MAE "
            f"{check['mae']:.4f} {unit}) on {check['points']} checked timed points against "
            f"{check['scored_median']:.4f} {unit} (MAE {check['scored_mae']:.4f} {unit}) scored (at most "
            f"{check['limit']:.4f} {unit})")


def measure(method: SDFMethod, data: EvalSet, sizes: tuple[int, ...], warmup: int, runs: int,
            budget_s: float | None, draw: Draw) -> tuple[np.ndarray, dict, list[np.ndarray]]:
    """``(predictions (F, q), timing block, checked errors)`` of one pass (see the module); each
    call into the method goes through :func:`benchmark.harness.calls.call_method`, which names its frame."""
    isolated = isinstance(method, WorkerMethod)
    clock = PerfCounterClock() if isolated else clock_for(method.device)
    figures = {"prepare": Measurement(warmup, runs, budget_s), **{n: Measurement(warmup, runs, budget_s) for n in sizes}}
    out = np.empty(data.sdf.shape, np.float32)
    errors: list[np.ndarray] = []
    if data.vertices is None and sizes:
        raise UserError(f"timing checks each answer against the frames' meshes, and split {data.dataset['split']!r} "
                        "stores none (time on val/test, or generate with --train-vertices)")
    with method.kept_awake(AWAKE_S) if isolated else nullcontext():
        for frame in draw.order(len(data.sample_ids)).tolist():
            sid = data.sample_ids[frame]
            obs = data.observation(frame, method.inputs)
            ms, state = call_method("prepare", sid, lambda: clock.time_ms(lambda: method.prepare(obs)))
            if kind := figures["prepare"].next_call():
                figures["prepare"].add(kind, ms, sid)
            for n in draw.calls(frame, sizes):
                if n is None:
                    points = data.query_points[frame]
                    out[frame] = call_method("query", sid, lambda: checked(method.query(state, points), len(points)))
                    continue
                kind = figures[n].next_call()
                if kind is None:
                    continue
                points = data.timing_points(frame, n, draw.seed, 0)
                ms, answer = call_method("query", sid, lambda: clock.time_ms(lambda: method.query(state, points)))
                answer = call_method("query", sid, lambda: checked(answer, n))
                figures[n].add(kind, ms, sid)
                errors.append(np.abs(answer[draw.checked(frame, n)] - draw.true_sdf(data, frame, n, points)))
    timing = {"clock": clock.name, "device": method.device, "frames": len(data.sample_ids),
              "basis": "harness round trip" if isolated else "in-process call", "order": "each frame once",
              "prepare": figures["prepare"].stats().to_dict(),
              "query": {str(n): figures[n].stats().to_dict() for n in sizes}}
    return out, ({**timing, "awake_s": AWAKE_S} if isolated else timing), errors
