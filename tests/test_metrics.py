"""Metric and timing functions on hand-made arrays."""

import numpy as np
import pytest

from benchmark.harness.timing import PerfCounterClock, measure
from core.metrics import accuracy, evaluate_predictions, safety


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
    assert len(stats.runs_ms) == 5 and stats.median_ms == np.median(stats.runs_ms)
    assert stats.p90_ms == np.percentile(stats.runs_ms, 90)


def test_measure_budget_cuts_but_never_below_three_runs():
    calls = []
    stats = measure(lambda: calls.append(1), PerfCounterClock(), warmup=10, runs=100, budget_s=1e-12)
    assert (stats.warmup, stats.runs, len(calls)) == (1, 3, 4)


def test_a_figure_from_fewer_than_three_runs_is_refused():
    from benchmark.harness.timing import Measurement

    with pytest.raises(ValueError, match="at least 3"):
        Measurement(warmup=0, runs=2, budget_s=None)


def _bootstrap_by_repetition(pred, gt, groups, weights):
    """The replicates built literally: each drawn sequence's points repeated as often as drawn."""
    maes, p95s, signs = [], [], []
    for w in weights:
        reps = w[groups].astype(int)
        e = np.repeat(np.abs(pred - gt), reps)
        maes.append(e.mean())
        p95s.append(np.percentile(e, 95, method="inverted_cdf"))
        signs.append(np.repeat((pred > 0) == (gt > 0), reps).mean())
    return [np.percentile(x, [2.5, 97.5]).tolist() for x in (maes, p95s, signs)]


def test_sequence_bootstrap_equals_resampling_whole_sequences():
    from core.intervals import accuracy_ci, replicate_weights

    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(6), 50)                       # 6 sequences of 50 points
    gt = rng.uniform(-0.2, 0.3, groups.size)
    pred = gt + rng.normal(0, 0.01, groups.size) * (1 + groups)  # sequences of very different error
    weights = replicate_weights(groups, seed=3, replicates=200)
    assert weights.shape == (200, 6) and (weights.sum(axis=1) == 6).all()
    ci = accuracy_ci(pred, gt, groups, weights)
    mae, p95, sign = _bootstrap_by_repetition(pred, gt, groups, weights)
    np.testing.assert_allclose(ci["mae"], mae, rtol=1e-12)
    np.testing.assert_allclose(ci["p95"], p95, rtol=1e-12)
    np.testing.assert_allclose(ci["sign_accuracy"], sign, rtol=1e-12)
    point = accuracy(pred, gt)["mae"]
    assert ci["mae"][0] < point < ci["mae"][1]


def test_weighted_percentile_of_each_replicate_is_that_of_its_repeated_points():
    """Each replicate's percentile is the inverted-CDF percentile of its points repeated as
    often as their sequence was drawn: sequences interleaved in value, ties, the far tail."""
    from core.intervals import replicate_weights, weighted_percentiles

    rng = np.random.default_rng(4)
    groups = rng.integers(0, 9, 3000)
    x = np.round(rng.gamma(2.0, 0.01, groups.size), 3)          # many ties
    weights = replicate_weights(groups, seed=5, replicates=60)
    for q in (50.0, 95.0, 99.9):
        got = weighted_percentiles(x, groups, weights, q)
        want = [np.percentile(np.repeat(x, w[groups].astype(int)), q, method="inverted_cdf") for w in weights]
        np.testing.assert_array_equal(got, want)


def test_intervals_are_wide_across_sequences_and_tight_within_one():
    """Points of one sequence are one draw: an interval over 1 sequence has no width, and 5
    sequences of different error give a wide one however many points each holds."""
    rng = np.random.default_rng(1)
    gt = rng.uniform(-0.2, 0.3, 5000)
    pred = gt + np.repeat([0.001, 0.002, 0.004, 0.008, 0.016], 1000)
    one = evaluate_predictions(pred, gt, np.zeros(5000, np.uint8), np.zeros(5000, np.int64))
    assert one["overall"]["ci95"]["mae"][0] == pytest.approx(one["overall"]["ci95"]["mae"][1])
    five = evaluate_predictions(pred, gt, np.zeros(5000, np.uint8), np.repeat(np.arange(5), 1000))
    lo, hi = five["overall"]["ci95"]["mae"]
    assert lo < 0.004 < 0.008 < hi                       # the point estimate is 0.0062
    assert five["per_stratum"]["near"]["ci95"]["mae"] == [lo, hi]
    assert five["per_stratum"]["mid"]["ci95"]["mae"] is None          # no point in that stratum


def test_ranking_marks_flag_overlapping_intervals():
    from benchmark.report import ranking_marks

    def record(lo, hi):
        return {"metrics": {"overall": {"ci95": {"mae": [lo, hi]}}}}

    assert ranking_marks([record(0.001, 0.002), record(0.0015, 0.003), record(0.004, 0.005)]) == ["", "≈", ""]


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="no CUDA GPU")
def test_cuda_event_clock_times_gpu_work():
    import torch

    from benchmark.harness.timing import CudaEventClock

    x = torch.randn(2048, 2048, device="cuda")
    stats = measure(lambda: x @ x, CudaEventClock(), warmup=2, runs=5)
    assert stats.runs == 5 and stats.median_ms > 0
