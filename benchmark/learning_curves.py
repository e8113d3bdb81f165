"""Learning curves: validation MAE against training compute, from the ``training.json`` records
that ``python cli.py train`` writes (PoseFiLM and SkelShell alike).

Compute is counted two ways: query evaluations seen (training steps x batch x queries per
sample; for SkelShell, its rows) and CPU hours (wall seconds x torch threads, features
included). :func:`extrapolate` fits a power law MAE = a x C^-b to the last half of a curve's
validation points and says at what compute it would reach a target MAE (the paper's 0.0088 m):
an extrapolation, reported as such.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmark.report import markdown_table

PAPER_MAE = 0.0088      # m, the paper's CMU test MAE (Table II)
PAPER_QUERIES = 1000 * 4500 * 1024      # the paper's budget: 1,000 epochs of 4,500 samples x 1,024 queries


@dataclass(frozen=True)
class Curve:
    """One run's validation points: ``queries`` seen, ``cpu_hours`` and ``val_mae`` (m), in order;
    ``dataset``: the name and protocol version it trained on (``synthetic 1.4.0``)."""

    label: str
    queries: np.ndarray
    cpu_hours: np.ndarray
    val_mae: np.ndarray
    dataset: str = ""


def read_curve(path: Path, label: str | None = None) -> Curve:
    """The validation points of a ``training.json`` record."""
    record = json.loads(Path(path).read_text())
    config, threads = record["config"], record.get("threads", 1)
    rows = [r for r in record["history"] if r.get("val_mae") not in (None, "")]
    if not rows:
        raise ValueError(f"{path} has no validation points")
    if "queries_seen" in rows[0]:
        seen = [r["queries_seen"] for r in rows]
    else:
        seen = [r["step"] * config["batch_size"] * config["queries"] for r in rows]
    ds = record.get("dataset") or {}
    return Curve(label or Path(path).parent.name, np.asarray(seen, float),
                 np.asarray([r["seconds"] * threads / 3600 for r in rows]), np.asarray([r["val_mae"] for r in rows]),
                 " ".join(str(ds[k]) for k in ("name", "version") if ds.get(k)))


def extrapolate(curve: Curve, target: float = PAPER_MAE) -> dict:
    """Power-law fit of MAE against queries seen and CPU hours over the last half of the points
    (at least 3); the compute at which the fit reaches ``target`` (``None`` where the fit does
    not fall, or is already below)."""
    half = max(3, len(curve.val_mae) // 2)
    out = {"target_mae": target, "final_val_mae": float(curve.val_mae[-1]), "points_fitted": min(half, len(curve.val_mae))}
    for key, x in (("queries", curve.queries), ("cpu_hours", curve.cpu_hours)):
        lx, ly = np.log(x[-half:]), np.log(curve.val_mae[-half:])
        if len(lx) < 3 or np.ptp(lx) == 0:
            out[key] = None
            continue
        slope, icpt = np.polyfit(lx, ly, 1)
        reach = math.exp((math.log(target) - icpt) / slope) if slope < 0 and curve.val_mae[-1] > target else None
        out[key] = {"exponent": float(-slope), "at_target": reach}
    return out


def fits_markdown(fits: dict[str, dict]) -> str:
    """The fits of :func:`extrapolate` (one per curve label), as a Markdown table."""
    def reach(block, fmt):
        return "-" if not block or block["at_target"] is None else format(block["at_target"], fmt)

    rows = [[label, f"{f['final_val_mae']:.4f}", str(f["points_fitted"]),
             "-" if not f["queries"] else f"{f['queries']['exponent']:.3f}", reach(f["queries"], ".3g"),
             reach(f["cpu_hours"], ".1f")] for label, f in fits.items()]
    target = next(iter(fits.values()))["target_mae"] if fits else PAPER_MAE
    return "\n".join(markdown_table(("run", "final val MAE m", "points fitted", "exponent b (queries)",
                                       f"queries seen at {target} m", f"CPU hours at {target} m"), rows))
