"""Accuracy and safety metrics of predicted signed distances (metres, positive outside).

Pure functions of ``pred`` and ``gt`` (same shape, any number of points); every figure in a
result record is computed here, so anyone can recompute it from the saved predictions.
"""

from __future__ import annotations

import numpy as np

from core import intervals
from core.types import STRATUM_NAMES

# Distance bands on |gt| (metres): contact, near, mid-range, far.
BANDS = (("lt_1cm", 0.0, 0.01), ("1_5cm", 0.01, 0.05), ("5_25cm", 0.05, 0.25), ("ge_25cm", 0.25, np.inf))
SAFETY_RANGE_M = 0.25
RELATIVE_TOLERANCE = 1e-9    # a recomputed figure equals a recorded one within this
# ISO 13855's approach speeds of a person (m/s): walking, and the hand within 0.5 m of the hazard.
APPROACH_SPEEDS_M_S = (1.6, 2.0)


def separation_cost(margin_m: float, latency_ms: float, speed_m_s: float) -> float:
    """The separation a method costs (metres): its calibrated safety margin plus the distance a
    person approaching at ``speed_m_s`` covers while the method answers (``latency_ms``, its
    prepare + query time), as ISO 13855 prices a protective device's response time."""
    return margin_m + speed_m_s * latency_ms / 1000.0


def accuracy(pred: np.ndarray, gt: np.ndarray) -> dict:
    """MAE, RMSE, Std and P95 of the absolute error (m), sign accuracy (outside is gt > 0 and
    pred > 0; a prediction of exactly 0 counts as inside), and the point count. ``None``
    values for an empty selection."""
    pred, gt = np.asarray(pred, np.float64).ravel(), np.asarray(gt, np.float64).ravel()
    if gt.size == 0:
        return {"count": 0, "mae": None, "rmse": None, "std": None, "p95": None, "sign_accuracy": None}
    err = np.abs(pred - gt)
    return {
        "count": int(gt.size),
        "mae": float(err.mean()),
        "rmse": float(np.sqrt(np.mean(err ** 2))),
        "std": float(err.std()),
        "p95": float(np.percentile(err, 95)),
        "sign_accuracy": float(np.mean((pred > 0) == (gt > 0))),
    }


def safety(pred: np.ndarray, gt: np.ndarray) -> dict:
    """For collision avoidance the dangerous error is claiming more clearance than exists.

    * ``missed_contact_rate``: of the points inside the body (gt < 0), the fraction predicted outside.
    * ``overestimate_p99`` / ``overestimate_p999``: percentiles of max(0, pred - gt) over the
      points within ``SAFETY_RANGE_M`` of the surface (|gt| < 0.25 m).
    * ``conservativeness``: mean of max(0, gt - pred) over the same points (clearance given up).
    """
    pred, gt = np.asarray(pred, np.float64).ravel(), np.asarray(gt, np.float64).ravel()
    inside = gt < 0
    near = np.abs(gt) < SAFETY_RANGE_M
    over = np.maximum(0.0, pred[near] - gt[near])
    under = np.maximum(0.0, gt[near] - pred[near])
    return {
        "inside_count": int(inside.sum()),
        "missed_contact_rate": float(np.mean(pred[inside] > 0)) if inside.any() else None,
        "near_count": int(near.sum()),
        "overestimate_p99": float(np.percentile(over, 99)) if near.any() else None,
        "overestimate_p999": float(np.percentile(over, 99.9)) if near.any() else None,
        "conservativeness": float(under.mean()) if near.any() else None,
    }


def evaluate_predictions(pred: np.ndarray, gt: np.ndarray, stratum: np.ndarray, groups: np.ndarray | None = None,
                         seed: int = 0, seen: np.ndarray | None = None) -> dict:
    """The ``metrics`` block of a result record: overall, per stratum, per band, safety, and with
    ``seen`` (bool, same shape as ``gt``: the nearest body surface was in some camera's sight,
    :func:`generators.visibility.surface_seen`) ``visibility``: the accuracy and missed contacts
    of the ``observed`` and the ``occluded`` points.

    With ``groups`` (the index of each point's test sequence, same shape as ``gt``), every
    block also carries ``ci95``: the 95 % bootstrap interval of each figure over sequences
    (:mod:`core.intervals`, seeded by ``seed``).
    """
    pred, gt, stratum = (np.asarray(x).ravel() for x in (pred, gt, stratum))
    pred64, gt64 = pred.astype(np.float64), gt.astype(np.float64)
    band_of = np.abs(gt)
    selections = {("per_stratum", name): stratum == i for i, name in enumerate(STRATUM_NAMES)}
    selections.update({("per_band", name): (band_of >= lo) & (band_of < hi) for name, lo, hi in BANDS})
    out = {"overall": accuracy(pred, gt), "per_stratum": {}, "per_band": {}, "safety": safety(pred, gt)}
    for (block, name), sel in selections.items():
        out[block][name] = accuracy(pred[sel], gt[sel])
    if groups is not None:
        g = np.asarray(groups).ravel()
        weights = intervals.replicate_weights(g, seed)
        out["overall"]["ci95"] = intervals.accuracy_ci(pred64, gt64, g, weights)
        for (block, name), sel in selections.items():
            out[block][name]["ci95"] = intervals.accuracy_ci(pred64[sel], gt64[sel], g[sel], weights)
        out["safety"]["ci95"] = intervals.safety_ci(pred64, gt64, g, weights, SAFETY_RANGE_M)
    if seen is not None:
        seen = np.asarray(seen, bool).ravel()
        out["visibility"] = {}
        for name, sel in (("observed", seen), ("occluded", ~seen)):
            inside = sel & (gt < 0)
            out["visibility"][name] = {**accuracy(pred[sel], gt[sel]), "missed_contact_rate":
                                       float(np.mean(pred[inside] > 0)) if inside.any() else None}
            if groups is not None:
                out["visibility"][name]["ci95"] = intervals.accuracy_ci(pred64[sel], gt64[sel], g[sel], weights)
    return out


def metric_differences(recomputed, stored, where: str = "metrics") -> list[str]:
    """Where two metric trees differ (numbers beyond :data:`RELATIVE_TOLERANCE`), one line each,
    named by their path from ``where``: what a verifier reports of a record it recomputed."""
    if isinstance(recomputed, dict) and isinstance(stored, dict):
        out = []
        for key in sorted(set(recomputed) | set(stored)):
            if key not in stored or key not in recomputed:
                out.append(f"{where}.{key} is {'missing from the record' if key not in stored else 'not recomputed'}")
            else:
                out += metric_differences(recomputed[key], stored[key], f"{where}.{key}")
        return out
    if isinstance(recomputed, list) and isinstance(stored, list) and len(recomputed) == len(stored):
        return [d for i, (a, b) in enumerate(zip(recomputed, stored)) for d in metric_differences(a, b, f"{where}[{i}]")]
    if recomputed is None or stored is None:
        return [] if recomputed is stored else [f"{where}: record {stored}, recomputed {recomputed}"]
    if not np.isclose(float(recomputed), float(stored), rtol=RELATIVE_TOLERANCE, atol=1e-12):
        return [f"{where}: record {stored}, recomputed {recomputed}"]
    return []
