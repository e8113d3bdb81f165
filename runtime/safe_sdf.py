"""Margin-applied distances for a robot: a model's SDF less the safety margin its calibration
record (``python cli.py calibrate``) fitted at a violation rate ``alpha``. numpy only.

Copy this file beside ``onnx_sdf.py`` and the record on the robot::

    from onnx_sdf import ExportedSDF
    from safe_sdf import SafeSDF
    safe = SafeSDF(ExportedSDF("skelshell-tof1.onnx"), "skelshell-tof1.json", alpha=0.01)
    clearance = safe(queries, keypoints=keypoints, surface=surface, ...)    # (N,) metres
    push = safe.gradient(queries, keypoints=keypoints, surface=surface, ...)  # (N, 3)

The record holds three variants (``core/conformal.py`` says how each is fitted): one
margin (``global``), one per band of the predicted distance (``per_band``), or a scale of the
method's per-point spread (``normalised``). ``variant="best"`` takes the one that gave up the
least clearance on the calibration split (val), as the leaderboard does. :attr:`SafeSDF.warnings`
says when the margin missed ``alpha`` on the test split, or rests on too few val points near the
body. The margin applies only to the method, the profile and the kind of data it was fitted on.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

# Bands of the predicted distance (metres): pred < 1 cm (touching or inside), 1-5 cm, 5-25 cm, beyond.
PRED_BANDS = (("lt_1cm", -np.inf, 0.01), ("1_5cm", 0.01, 0.05), ("5_25cm", 0.05, 0.25), ("ge_25cm", 0.25, np.inf))
MIN_EXCEEDANCES = 10    # a margin rests on too few val points when fewer than this many lie beyond it (n * alpha)


def band_index(pred: np.ndarray) -> np.ndarray:
    """``(N,)`` the :data:`PRED_BANDS` band of each predicted distance."""
    edges = np.array([hi for _, _, hi in PRED_BANDS[:-1]])
    return np.searchsorted(edges, pred, side="right")


def point_margins(variant: str, fitted: dict, pred: np.ndarray, spread: np.ndarray | None = None) -> np.ndarray:
    """``(N,)`` the margin (metres) each prediction gets under ``variant`` of ``fitted``
    (``{"global": m, "per_band": {band: m}, "normalised": q}``)."""
    if variant == "global":
        return np.full(len(pred), fitted["global"])
    if variant == "per_band":
        per = np.array([fitted["per_band"][name] for name, _, _ in PRED_BANDS])
        return per[band_index(np.asarray(pred, np.float64))]
    return fitted["normalised"] * np.asarray(spread, np.float64)


def best_variant(results: dict, alpha: float) -> str:
    """The variant that gives up the least clearance on the calibration split at ``alpha``
    (chosen on val, so that the test figures stay honest)."""
    block = results[f"{alpha:g}"]
    given = {v: b["calibration"]["clearance_given_up_m"] for v, b in block.items()}
    return min(given, key=lambda v: math.inf if given[v] is None else given[v])


def chosen_margin(record: dict, alpha: float, variant: str = "best") -> tuple[str, dict]:
    """The variant of a calibration ``record`` at ``alpha`` (``best``: :func:`best_variant`) and
    the record's block of every variant there; ``ValueError`` naming what the record holds."""
    block = record["results"].get(f"{alpha:g}")
    if block is None:
        raise ValueError(f"the record holds no alpha {alpha:g} (it holds {', '.join(record['results'])})")
    chosen = best_variant(record["results"], alpha) if variant == "best" else variant
    if chosen not in block:
        raise ValueError(f"variant {chosen!r}: the record holds {', '.join(block)}")
    return chosen, block


def fitted_margins(block: dict) -> dict:
    """The fitted margins of every variant of a record's ``block`` at one alpha, as
    :func:`point_margins` takes them."""
    return {"global": block["global"]["margin_m"], "per_band": block["per_band"]["band_margins_m"],
            "normalised": block.get("normalised", {}).get("spread_scale")}


def alpha_mark(block: dict, alpha: float) -> str:
    """How one variant's ``block`` of a calibration record held ``alpha`` on test: ``""`` (its
    violation rate at most ``alpha``), ``"!"`` (above, its 95 % interval over test sequences
    reaching down to ``alpha``), ``"!!"`` (its whole interval above: it misses ``alpha``)."""
    rate, ci = block["test"]["violation_rate"], block["test"].get("violation_rate_ci95")
    if rate is None or rate <= alpha:
        return ""
    return "!!" if ci is None or ci[0] > alpha else "!"


def too_few_points(block: dict, alpha: float) -> bool:
    """One variant's ``block`` rests on too few val points near the body: fewer than
    :data:`MIN_EXCEEDANCES` of them lie beyond its margin."""
    return block["calibration"]["points"] * alpha < MIN_EXCEEDANCES


def thin_val_warning(block: dict, alpha: float) -> str | None:
    """The sentence :func:`too_few_points` calls for, or None."""
    if not too_few_points(block, alpha):
        return None
    return (f"val has {block['calibration']['points']} points within 0.25 m of the body, too few for alpha = "
            f"{100 * alpha:g} % (fewer than {MIN_EXCEEDANCES} beyond the margin); calibrate on more frames")


def margin_warnings(block: dict, alpha: float) -> list[str]:
    """What a robot should know of one variant's ``block`` of a calibration record at ``alpha``
    (:func:`alpha_mark`, :func:`too_few_points`), one sentence each."""
    out, mark, rate = [], alpha_mark(block, alpha), block["test"]["violation_rate"]
    if mark == "!!":
        out.append(f"misses alpha on test: {100 * rate:.2f} % violations against {100 * alpha:g} %, its 95 % "
                   "interval above it")
    elif mark == "!":
        out.append(f"test violations {100 * rate:.2f} % above alpha {100 * alpha:g} %, within their 95 % interval")
    thin = thin_val_warning(block, alpha)
    return out + ([thin] if thin else [])


class SafeSDF:
    """``model``'s distances less its calibrated margin: ``safe(queries, ...) -> (N,)`` metres.

    Args:
        model: an exported graph (``onnx_sdf.ExportedSDF``, called as ``model(queries, **arrays)``)
            or a registered method (``prepare`` / ``query``; pass the frame as ``observation=``).
        calibration: the method's calibration record (a path to its JSON, or the dict).
        alpha: the violation rate its margin was fitted at (one the record holds).
        variant: ``best`` (val's choice), ``global``, ``per_band`` or ``normalised``.
    """

    def __init__(self, model, calibration, alpha: float = 0.01, variant: str = "best") -> None:
        record = calibration if isinstance(calibration, dict) else json.loads(Path(calibration).read_text())
        if record.get("kind") != "calibration":
            raise ValueError(f"{calibration} is not a calibration record (python cli.py calibrate writes them)")
        self.variant, block = chosen_margin(record, alpha, variant)
        self.model, self.alpha, self.method = model, alpha, record["method"]["name"]
        self.observation = record["dataset"]["observation"]
        self.fitted = fitted_margins(block)
        self.test = block[self.variant]["test"]
        self.warnings = margin_warnings(block[self.variant], alpha)
        if self.variant == "normalised" and not hasattr(model, "query_with_uncertainty"):
            raise ValueError("the normalised margin scales the method's own spread, which this model does not give; "
                             "pass variant='per_band' or 'global'")

    def __repr__(self) -> str:
        rate = self.test["violation_rate"]
        return (f"SafeSDF({self.method} under {self.observation}, {self.variant} margin at alpha {self.alpha:g}: "
                f"{'-' if rate is None else f'{100 * rate:.2f} %'} test violations"
                + "".join(f"; {w}" for w in self.warnings) + ")")

    def _predict(self, queries: np.ndarray, observation, arrays: dict) -> tuple[np.ndarray, np.ndarray | None]:
        q = np.asarray(queries, np.float32)
        if hasattr(self.model, "prepare"):
            if observation is None:
                raise ValueError(f"{self.method} is a registered method: pass the frame as observation=")
            state = self.model.prepare(observation)
            if self.variant == "normalised":
                pred, spread = self.model.query_with_uncertainty(state, q)
                if spread is None:
                    raise ValueError(f"{self.method} gave no uncertainty, which its normalised margin scales")
                return np.asarray(pred, np.float64), np.asarray(spread, np.float64)
            return np.asarray(self.model.query(state, q), np.float64), None
        return np.asarray(self.model(q, **arrays), np.float64), None

    def __call__(self, queries: np.ndarray, observation=None, **arrays) -> np.ndarray:
        """``(N,)`` float32 the margin-applied distance of ``queries (N, 3)`` (metres): what the
        robot may treat as clearance."""
        pred, spread = self._predict(queries, observation, arrays)
        return (pred - point_margins(self.variant, self.fitted, pred, spread)).astype(np.float32)

    def gradient(self, queries: np.ndarray, observation=None, step: float = 1e-3, **arrays) -> np.ndarray:
        """``(N, 3)`` float32 the gradient of the margin-applied distance, by central differences
        ``step`` m apart (the margin of a band is constant within it, so it is the field's own
        gradient there; the normalised margin's spread is differenced with it)."""
        q = np.asarray(queries, np.float64)
        offsets = np.concatenate([np.eye(3), -np.eye(3)]) * step
        probes = (q[None, :, :] + offsets[:, None, :]).reshape(-1, 3)
        pred, spread = self._predict(probes, observation, arrays)
        if self.variant == "normalised":
            pred = pred - point_margins(self.variant, self.fitted, pred, spread)
        f = pred.reshape(6, len(q))
        return ((f[:3] - f[3:]).T / (2 * step)).astype(np.float32)
