"""Timing: CUDA events on a GPU, ``time.perf_counter_ns`` on a CPU; warm-up, then repeated runs
under an optional time budget (a slow method runs fewer times, never fewer than
:data:`MIN_RUNS`, and the stats say how many and give every run).

:class:`Measurement` is one figure of the evaluation's timing, fed one call at a time by a
harness that moves to another frame and other points for every call
(:func:`benchmark.harness.first_sight.measure`: each frame once, every timed answer checked; and
:func:`benchmark.evaluate.time_method` for the channel's floor); :func:`measure` repeats one call, for the
microbenchmarks of ``bench``."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np


class PerfCounterClock:
    """Wall-clock time of a call on the CPU."""

    name = "perf_counter_ns"

    def time_ms(self, fn: Callable[[], object]) -> tuple[float, object]:
        """(milliseconds, what ``fn`` returned)."""
        start = time.perf_counter_ns()
        value = fn()
        return (time.perf_counter_ns() - start) / 1e6, value


class CudaEventClock:
    """GPU time between two CUDA events around a call (the device is synchronised after)."""

    name = "cuda_event"

    def __init__(self) -> None:
        import torch

        self._torch = torch

    def time_ms(self, fn: Callable[[], object]) -> tuple[float, object]:
        """(milliseconds, what ``fn`` returned)."""
        start = self._torch.cuda.Event(enable_timing=True)
        end = self._torch.cuda.Event(enable_timing=True)
        start.record()
        value = fn()
        end.record()
        end.synchronize()
        return float(start.elapsed_time(end)), value


def clock_for(device: str):
    """The clock of the evaluation protocol (docs/ARCHITECTURE.md) for ``device``."""
    return CudaEventClock() if device == "cuda" else PerfCounterClock()


MIN_RUNS = 3
UNSTEADY_P90_OVER_MEDIAN = 2.0   # (choice) a figure whose slowest tenth of runs took more than this x its median


def unsteady(stats: dict) -> bool:
    """Whether a timed figure (a record's ``{"median_ms", "p90_ms", ...}``) spread widely: its 90th
    percentile over :data:`UNSTEADY_P90_OVER_MEDIAN` times its median, what a busy machine does
    to a figure (in the committed records, 1 figure in 20); one slow run alone does not."""
    return stats["p90_ms"] > UNSTEADY_P90_OVER_MEDIAN * stats["median_ms"]


UNSTEADY_MEANING = (f"the slowest tenth of its runs took over {UNSTEADY_P90_OVER_MEDIAN:g}x its median (a busy "
                    "machine): time it again on a quiet one")


@dataclass(frozen=True)
class TimingStats:
    """Median and 90th percentile of ``runs`` timed calls after ``warmup`` untimed ones (ms),
    on ``frames`` distinct frames; ``runs_ms`` holds every timed call."""

    median_ms: float
    p90_ms: float
    runs: int
    warmup: int
    frames: int
    runs_ms: tuple[float, ...]

    @classmethod
    def of(cls, samples: list[float], warmup: int, frames: int) -> "TimingStats":
        return cls(median_ms=float(np.median(samples)), p90_ms=float(np.percentile(samples, 90)), runs=len(samples),
                   warmup=warmup, frames=frames, runs_ms=tuple(float(x) for x in samples))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["runs_ms"] = list(self.runs_ms)
        return d


@dataclass
class Measurement:
    """One timed figure built call by call: ``warmup`` untimed calls, then up to ``runs`` timed
    ones. With ``budget_s``, warm-up stops once a quarter of the budget is spent in it (after
    one call) and timing once all of it is, but never before :data:`MIN_RUNS` timed calls."""

    warmup: int
    runs: int
    budget_s: float | None
    warm_ms: list[float] = field(default_factory=list)
    samples: list[float] = field(default_factory=list)
    frames: set = field(default_factory=set)

    def __post_init__(self) -> None:
        if self.runs < MIN_RUNS:
            raise ValueError(f"a timed figure needs at least {MIN_RUNS} runs, got {self.runs}")

    def _over(self, spent_ms: list[float], fraction: float) -> bool:
        return self.budget_s is not None and sum(spent_ms) / 1000.0 > fraction * self.budget_s

    def next_call(self) -> str | None:
        """``"warmup"``, ``"timed"``, or None when the figure is complete."""
        if len(self.warm_ms) < self.warmup and not (self.warm_ms and self._over(self.warm_ms, 0.25)):
            return "warmup"
        if len(self.samples) < self.runs and not (len(self.samples) >= MIN_RUNS and self._over(self.samples, 1.0)):
            return "timed"
        return None

    def add(self, kind: str, ms: float, frame: str) -> None:
        if kind == "warmup":
            self.warm_ms.append(ms)
        else:
            self.samples.append(ms)
            self.frames.add(frame)

    def stats(self) -> TimingStats:
        return TimingStats.of(self.samples, len(self.warm_ms), len(self.frames))


def measure(fn: Callable[[], object], clock, warmup: int = 10, runs: int = 100,
            budget_s: float | None = None) -> TimingStats:
    """Time one call ``fn`` repeated (a microbenchmark on fixed inputs): a :class:`Measurement`
    of ``warmup`` and ``runs`` calls under ``budget_s``."""
    m = Measurement(warmup, max(runs, MIN_RUNS), budget_s)
    while (kind := m.next_call()) is not None:
        m.add(kind, clock.time_ms(fn)[0], "fixed")
    return m.stats()


@dataclass(frozen=True)
class StageRow:
    """One stage of a per-stage benchmark: median and 90th-percentile time (ms) over ``runs`` calls."""

    stage: str
    per: str
    median_ms: float
    p90_ms: float
    runs: int


def stage_timer(rows: list[StageRow], clock, warmup: int, runs: int) -> Callable[[str, str, Callable[[], object]], object]:
    """``timed(stage, per, fn)``: calls ``fn`` once for its result, then :func:`measure` s it
    and appends its :class:`StageRow` to ``rows``."""
    def timed(stage: str, per: str, fn: Callable[[], object]) -> object:
        out = fn()
        stats = measure(fn, clock, warmup, runs)
        rows.append(StageRow(stage, per, stats.median_ms, stats.p90_ms, stats.runs))
        return out
    return timed
