"""95 % bootstrap intervals of the accuracy and safety metrics, resampling test *sequences*.

The frames of one sequence (its frames and its 5 shape variants) are strongly correlated, so a
bootstrap over points or frames would give intervals far too narrow. Each replicate draws the
sequences with replacement (:data:`REPLICATES` times, seeded), and every point of a drawn
sequence counts once per draw. Means (MAE, RMSE, Std, sign accuracy, missed contacts,
clearance given up) come from per-sequence sums; percentiles (P95, overestimate P99/P99.9)
are weighted percentiles of the sorted values. The interval is the 2.5-97.5 % range of the
replicates. Pure functions: ``verify`` recomputes them bit for bit.
"""

from __future__ import annotations

import numpy as np

REPLICATES = 1000
LEVEL = 0.95


def replicate_weights(groups: np.ndarray, seed: int = 0, replicates: int = REPLICATES) -> np.ndarray:
    """``(replicates, G)`` float64: how often each of the G groups (``groups`` holds their
    indices 0..G-1) is drawn in each replicate; every replicate draws G groups."""
    count = int(groups.max()) + 1 if groups.size else 0
    rng = np.random.default_rng([seed, 0x626F6F74])
    return rng.multinomial(count, np.full(count, 1.0 / max(count, 1)), size=replicates).astype(np.float64)


def interval(values: np.ndarray) -> list[float] | None:
    """The 95 % interval ``[lo, hi]`` of the finite replicate ``values`` (None: none is finite)."""
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    lo, hi = np.percentile(values, [100 * (1 - LEVEL) / 2, 100 * (1 + LEVEL) / 2])
    return [float(lo), float(hi)]


def weighted_means(x: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(replicates,)`` mean of ``x`` (N,) in each replicate (NaN where it holds no point)."""
    g = weights.shape[1]
    sums = np.bincount(groups, weights=x, minlength=g)
    counts = np.bincount(groups, minlength=g).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (weights @ sums) / (weights @ counts)


def mean_ci(x: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> list[float] | None:
    """The 95 % interval ``[lo, hi]`` of the mean of ``x`` (N,) over the replicates (None: no point)."""
    return interval(weighted_means(x, groups, weights))


def weighted_percentiles(x: np.ndarray, groups: np.ndarray, weights: np.ndarray, q: float) -> np.ndarray:
    """``(replicates,)`` the ``q``-th percentile of ``x`` (N,) in each replicate: the smallest
    value whose cumulative weight reaches q % of the replicate's total.

    A point's weight is its group's, so the sorted values are cut into blocks of about sqrt(N)
    whose group counts give every replicate's cumulative weight at each block's end (one
    product); the block that reaches the target is then summed point by point. The weights are
    whole draws, so every sum is exact and the answer is the one a full cumulative sum gives.
    """
    out = np.full(len(weights), np.nan)
    if x.size == 0:
        return out
    order = np.argsort(x, kind="stable")
    xs, gs = x[order], groups[order]
    n, count = x.size, weights.shape[1]
    step = max(1, int(np.sqrt(n)))
    blocks = -(-n // step)
    per_block = np.bincount(np.arange(n) // step * count + gs, minlength=blocks * count).reshape(blocks, count)
    reached = np.cumsum(per_block, axis=0).astype(np.float64) @ weights.T           # (blocks, replicates)
    total = reached[-1]
    target = (q / 100.0) * total
    block = np.argmax(reached >= target, axis=0)
    replicate = np.arange(len(weights))
    before = np.where(block > 0, reached[np.maximum(block - 1, 0), replicate], 0.0)
    at = block[:, None] * step + np.arange(step)                                      # (replicates, step)
    inside = at < n
    running = before[:, None] + np.cumsum(np.where(inside, weights[replicate[:, None], gs[np.minimum(at, n - 1)]], 0.0),
                                          axis=1)
    position = block * step + np.argmax(running >= target[:, None], axis=1)
    return np.where(total > 0, xs[position], np.nan)


def accuracy_ci(pred: np.ndarray, gt: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> dict:
    """``ci95`` of an accuracy block: ``{"mae": [lo, hi], "rmse", "std", "p95", "sign_accuracy"}``."""
    err = np.abs(pred - gt)
    mae = weighted_means(err, groups, weights)
    mse = weighted_means(err ** 2, groups, weights)
    return {
        "mae": interval(mae),
        "rmse": interval(np.sqrt(mse)),
        "std": interval(np.sqrt(np.maximum(mse - mae ** 2, 0.0))),
        "p95": interval(weighted_percentiles(err, groups, weights, 95)),
        "sign_accuracy": mean_ci(((pred > 0) == (gt > 0)).astype(np.float64), groups, weights),
    }


def safety_ci(pred: np.ndarray, gt: np.ndarray, groups: np.ndarray, weights: np.ndarray, safety_range: float) -> dict:
    """``ci95`` of the safety block (see :func:`core.metrics.safety`)."""
    inside = gt < 0
    near = np.abs(gt) < safety_range
    over = np.maximum(0.0, pred[near] - gt[near])
    return {
        "missed_contact_rate": mean_ci((pred[inside] > 0).astype(np.float64), groups[inside], weights),
        "overestimate_p99": interval(weighted_percentiles(over, groups[near], weights, 99)),
        "overestimate_p999": interval(weighted_percentiles(over, groups[near], weights, 99.9)),
        "conservativeness": mean_ci(np.maximum(0.0, gt[near] - pred[near]), groups[near], weights),
    }


def separated(a: list[float] | None, b: list[float] | None) -> bool:
    """Whether two intervals do not overlap (a ranking between them is more than noise)."""
    return a is not None and b is not None and (a[1] < b[0] or b[1] < a[0])
