"""Safety margins by split-conformal calibration: how much a robot must subtract from a method's
distance so that it claims more clearance than exists at most a fraction ``alpha`` of the time.

The violation of a prediction ``pred`` at a point with true distance ``gt`` (metres) under margin
``m`` is ``pred - m > gt``, counted over the points within :data:`core.metrics.SAFETY_RANGE_M`
of the body (|gt| < 0.25 m), where a collision check acts. On the calibration split (val) the
scores ``s = pred - gt`` of those n points give the margin

    m = s_(k),   k = ceil((n + 1) (1 - alpha)),

the k-th smallest score (split-conformal prediction, Vovk et al. 2005; Lei et al. 2018): for a
test point exchangeable with the calibration points, P(pred - m > gt) <= alpha. No margin is
negative (a calibration does not hand out clearance a method does not claim); where k > n the
calibration set is too small for ``alpha`` and the margin is infinite. Three variants:

* ``global``: one m for every point.
* ``per_band``: one m per band of the *predicted* distance (what a robot knows at run time),
  each from the calibration points in that band (Mondrian conformal prediction): the guarantee
  then holds in every band (a band with too few points for ``alpha`` is pooled with the bands
  below it, where it holds for the pool).
* ``normalised``: for a method that gives a per-point spread ``sigma``
  (:meth:`baselines.base.SDFMethod.uncertainty`), the scores are ``(pred - gt) / sigma`` and the
  margin of a point is ``q sigma``, q their conformal quantile: wide where the method is unsure,
  narrow where it is not.

Points of one frame (and frames of one sequence) are not independent: the guarantee holds in
expectation over draws of subjects, and the test split's achieved rate, with its 95 % interval
over test sequences (:mod:`core.intervals`), says how it held on ours. Pure functions: the
leaderboard recomputes a record from the predictions it stores.
"""

from __future__ import annotations

import math

import numpy as np

from core import intervals
from core.errors import UserError
from core.metrics import SAFETY_RANGE_M
from runtime.safe_sdf import PRED_BANDS, band_index, point_margins

ALPHAS = (0.01, 0.001)
VARIANTS = ("global", "per_band", "normalised")


def conformal_quantile(scores: np.ndarray, alpha: float) -> float:
    """The ``ceil((n + 1)(1 - alpha))``-th smallest of ``scores (n,)``: the split-conformal
    quantile at level ``1 - alpha`` (``inf`` when that rank exceeds n)."""
    n = len(scores)
    k = math.ceil((n + 1) * (1 - alpha))
    if k > n:
        return math.inf
    return float(np.partition(np.asarray(scores, np.float64), k - 1)[k - 1])


def fit_margins(pred: np.ndarray, gt: np.ndarray, alpha: float, spread: np.ndarray | None = None) -> dict:
    """The margins of every variant from calibration ``pred``, ``gt`` ``(N,)`` (metres) and, if the
    method gives one, its ``spread (N,)``: ``{"global": m, "per_band": {band: m}, "normalised": q}``
    (``normalised`` only with ``spread``). Margins are >= 0; ``q`` may be 0."""
    near = np.abs(gt) < SAFETY_RANGE_M
    pred, gt = np.asarray(pred, np.float64)[near], np.asarray(gt, np.float64)[near]
    scores = pred - gt
    bands = band_index(pred)
    out = {"global": max(0.0, conformal_quantile(scores, alpha)), "per_band": band_margins(scores, bands, alpha)}
    if spread is not None:
        out["normalised"] = max(0.0, conformal_quantile(scores / np.asarray(spread, np.float64)[near], alpha))
    return out


def band_margins(scores: np.ndarray, bands: np.ndarray, alpha: float) -> dict[str, float]:
    """The margin of each :data:`PRED_BANDS` band from the ``scores`` of its points. A band whose
    points are too few for ``alpha`` (an infinite quantile) is pooled with the bands below it,
    nearest first, until the pool gives a finite margin (the whole set at worst)."""
    out = {}
    for b, (name, _, _) in enumerate(PRED_BANDS):
        margin = math.inf
        for low in range(b, -1, -1):
            margin = conformal_quantile(scores[(bands >= low) & (bands <= b)], alpha)
            if math.isfinite(margin):
                break
        if not math.isfinite(margin):
            margin = conformal_quantile(scores, alpha)
        out[name] = max(0.0, margin)
    return out


def outcome(pred: np.ndarray, gt: np.ndarray, margin: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> dict:
    """What ``margin (N,)`` does on a split: over the points with |gt| < 0.25 m, the violation
    rate (pred - margin > gt) and the clearance given up (mean of gt - (pred - margin), metres),
    each with its 95 % interval over sequences; the mean margin there; and of the points inside
    the body, the share still predicted outside (missed contacts)."""
    pred, gt, margin = (np.asarray(x, np.float64) for x in (pred, gt, margin))
    near, inside = np.abs(gt) < SAFETY_RANGE_M, gt < 0
    shifted = pred - margin
    violated = (shifted[near] > gt[near]).astype(np.float64)
    given_up = gt[near] - shifted[near]
    return {
        "points": int(near.sum()),
        "violation_rate": float(violated.mean()) if near.any() else None,
        "violation_rate_ci95": intervals.mean_ci(violated, groups[near], weights) if near.any() else None,
        "clearance_given_up_m": float(given_up.mean()) if near.any() else None,
        "clearance_given_up_ci95": intervals.mean_ci(given_up, groups[near], weights) if near.any() else None,
        "mean_margin_m": float(margin[near].mean()) if near.any() else None,
        "missed_contact_rate": float(np.mean(shifted[inside] > 0)) if inside.any() else None,
    }


def calibrate(val: dict, test: dict, alphas=ALPHAS, seed: int = 0) -> dict:
    """The ``results`` of a calibration record: per alpha (``"0.01"``), per variant, the fitted
    margin and its outcome on the calibration split (``val``) and on ``test``.

    ``val`` and ``test``: ``pred``, ``gt`` ``(N,)`` metres, ``groups (N,)`` sequence indices, and
    ``spread (N,)`` or ``None``. Normalised results exist only where both have a spread. A
    :class:`UserError` where val holds too few points within 25 cm for some alpha (fewer than
    1 / alpha - 1: no finite margin would be certified)."""
    near = int(np.sum(np.abs(val["gt"]) < SAFETY_RANGE_M))
    for alpha in alphas:
        if near < math.ceil(1 / alpha - 1):
            raise UserError(f"the calibration split has {near} points within {SAFETY_RANGE_M} m of the body; a margin "
                            f"at alpha = {alpha:g} needs at least {math.ceil(1 / alpha - 1)} (give more "
                            "--calibration-frames or --queries)")
    with_spread = val.get("spread") is not None and test.get("spread") is not None
    weights = {k: intervals.replicate_weights(s["groups"], seed) for k, s in (("calibration", val), ("test", test))}
    out = {}
    for alpha in alphas:
        fitted = fit_margins(val["pred"], val["gt"], alpha, val.get("spread") if with_spread else None)
        block = {}
        for variant in VARIANTS:
            if variant == "normalised" and not with_spread:
                continue
            block[variant] = {
                "margin_m": fitted[variant] if variant == "global" else None,
                "band_margins_m": fitted["per_band"] if variant == "per_band" else None,
                "spread_scale": fitted["normalised"] if variant == "normalised" else None,
                **{split: outcome(s["pred"], s["gt"], point_margins(variant, fitted, s["pred"], s.get("spread")),
                                  s["groups"], weights[split])
                   for split, s in (("calibration", val), ("test", test))},
            }
        out[f"{alpha:g}"] = block
    return out
