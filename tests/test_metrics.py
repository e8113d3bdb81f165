"""Metric and timing functions on hand-made arrays."""

import numpy as np
import pytest

from benchmark.metrics import accuracy, evaluate_predictions, safety
from benchmark.timing import PerfCounterClock, measure


def test_accuracy_by_hand():
    gt = np.array([0.1, -0.2, 0.3, 0.5])
    pred = gt + np.array([0.1, -0.1, 0.0, 0.2])
    m = accuracy(pred, gt)
    assert m["count"] == 4
    assert m["mae"] == pytest.approx(0.1)
    assert m["rmse"] == pytest.approx(np.sqrt((0.01 + 0.01 + 0 + 0.04) / 4))
    assert m["std"] == pytest.approx(np.std([0.1, 0.1, 0.0, 0.2]))
    assert m["p95"] == pytest.approx(0.185)  # linear interpolation between 0.1 and 0.2 at 0.95 * 3
    assert m["sign_accuracy"] == 1.0


def test_sign_accuracy_counts_zero_as_inside():
    m = accuracy(np.array([0.0, 0.0, 0.1, -0.1]), np.array([-0.1, 0.1, 0.1, 0.1]))
    assert m["sign_accuracy"] == 0.5


def test_empty_selection_gives_none():
    assert accuracy(np.array([]), np.array([]))["mae"] is None


def test_safety_by_hand():
    gt = np.array([-0.10, -0.05, 0.10, 0.30])
    pred = np.array([0.02, -0.05, 0.20, 0.00])
    s = safety(pred, gt)
    assert s["inside_count"] == 2 and s["missed_contact_rate"] == 0.5
    assert s["near_count"] == 3                          # |gt| < 0.25: the first three
    assert s["overestimate_p99"] == pytest.approx(0.1 + 0.98 * 0.02)   # over = [0.12, 0, 0.10]
    assert s["conservativeness"] == pytest.approx(0.0)
    s2 = safety(np.array([-0.2, 0.0]), np.array([-0.1, 0.1]))
    assert s2["missed_contact_rate"] == 0.0 and s2["conservativeness"] == pytest.approx(0.1)


def test_bands_and_strata_partition_the_points():
    gt = np.array([0.005, -0.02, 0.1, -0.4, 0.3])
    pred = gt + np.array([0.001, 0.002, 0.003, 0.004, 0.005])
    stratum = np.array([0, 0, 1, 2, 2], np.uint8)
    m = evaluate_predictions(pred, gt, stratum)
    assert [m["per_band"][b]["count"] for b in ("lt_1cm", "1_5cm", "5_25cm", "ge_25cm")] == [1, 1, 1, 2]
    assert m["per_band"]["ge_25cm"]["mae"] == pytest.approx(0.0045)
    assert [m["per_stratum"][s]["count"] for s in ("near", "mid", "uniform")] == [2, 1, 2]
    assert m["per_stratum"]["near"]["mae"] == pytest.approx(0.0015)
    assert m["overall"]["mae"] == pytest.approx(0.003)


def test_measure_counts_warmup_and_runs():
    calls = []
    stats = measure(lambda: calls.append(1), PerfCounterClock(), warmup=3, runs=5, budget_s=None)
    assert (stats.warmup, stats.runs, len(calls)) == (3, 5, 8)
    assert 0 <= stats.median_ms <= stats.p90_ms


def test_measure_budget_cuts_but_runs_once():
    calls = []
    stats = measure(lambda: calls.append(1), PerfCounterClock(), warmup=10, runs=100, budget_s=1e-12)
    assert (stats.warmup, stats.runs, len(calls)) == (1, 1, 2)


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="no CUDA GPU")
def test_cuda_event_clock_times_gpu_work():
    import torch

    from benchmark.timing import CudaEventClock

    x = torch.randn(2048, 2048, device="cuda")
    stats = measure(lambda: x @ x, CudaEventClock(), warmup=2, runs=5)
    assert stats.runs == 5 and stats.median_ms > 0
