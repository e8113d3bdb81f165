"""Timing: CUDA events on a GPU, ``time.perf_counter_ns`` on a CPU; warm-up, then repeated runs
under an optional time budget (a slow method runs fewer times, and the stats say how many)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np


class PerfCounterClock:
    """Wall-clock time of a call on the CPU."""

    name = "perf_counter_ns"

    def time_ms(self, fn: Callable[[], object]) -> float:
        start = time.perf_counter_ns()
        fn()
        return (time.perf_counter_ns() - start) / 1e6


class CudaEventClock:
    """GPU time between two CUDA events around a call (the device is synchronised after)."""

    name = "cuda_event"

    def __init__(self) -> None:
        import torch

        self._torch = torch

    def time_ms(self, fn: Callable[[], object]) -> float:
        start = self._torch.cuda.Event(enable_timing=True)
        end = self._torch.cuda.Event(enable_timing=True)
        start.record()
        fn()
        end.record()
        end.synchronize()
        return float(start.elapsed_time(end))


def clock_for(device: str):
    """The clock of DESIGN.md's protocol for ``device``."""
    return CudaEventClock() if device == "cuda" else PerfCounterClock()


@dataclass(frozen=True)
class TimingStats:
    """Median and 90th percentile of ``runs`` timed calls after ``warmup`` untimed ones (ms)."""

    median_ms: float
    p90_ms: float
    runs: int
    warmup: int

    def to_dict(self) -> dict:
        return asdict(self)


def measure(fn: Callable[[], object], clock, warmup: int = 10, runs: int = 100,
            budget_s: float | None = None) -> TimingStats:
    """Time ``fn``: up to ``warmup`` warm-up calls, then up to ``runs`` timed calls.

    With a ``budget_s``, warm-up stops once a quarter of the budget is spent and timing once
    all of it is (wall clock, from the first call); at least one call of each kind runs when
    asked for, so a method slower than the budget is still measured once.
    """
    start = time.perf_counter()

    def spent(fraction: float) -> bool:
        return budget_s is not None and time.perf_counter() - start > fraction * budget_s

    done_warmup = 0
    while done_warmup < warmup and not (done_warmup and spent(0.25)):
        clock.time_ms(fn)
        done_warmup += 1
    samples: list[float] = []
    while len(samples) < max(runs, 1) and not (samples and spent(1.0)):
        samples.append(clock.time_ms(fn))
    return TimingStats(median_ms=float(np.median(samples)), p90_ms=float(np.percentile(samples, 90)),
                       runs=len(samples), warmup=done_warmup)
