"""Learning curves: validation MAE against training compute, from the ``training.json`` records
that ``python cli.py train`` writes (PoseFiLM and SkelShell alike).

Compute is counted two ways: query evaluations seen (training steps x batch x queries per
sample; for SkelShell, its rows) and CPU hours (wall seconds x torch threads, features
included). :func:`extrapolate` fits a power law MAE = a x C^-b to the last half of a curve's
validation points and says at what compute it would reach a target MAE (the paper's 0.0088 m):
an extrapolation, reported as such.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.files import atomic_write

PAPER_MAE = 0.0088      # m, the paper's CMU test MAE (Table II)
PAPER_QUERIES = 1000 * 4500 * 1024      # the paper's budget: 1,000 epochs of 4,500 samples x 1,024 queries


@dataclass(frozen=True)
class Curve:
    """One run's validation points: ``queries`` seen, ``cpu_hours`` and ``val_mae`` (m), in order."""

    label: str
    queries: np.ndarray
    cpu_hours: np.ndarray
    val_mae: np.ndarray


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
    return Curve(label or Path(path).parent.name, np.asarray(seen, float),
                 np.asarray([r["seconds"] * threads / 3600 for r in rows]), np.asarray([r["val_mae"] for r in rows]))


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


def plot_curves(curves: list[Curve], out: Path, target: float = PAPER_MAE) -> Path:
    """Two panels (MAE vs queries seen, MAE vs CPU hours, log-log) with the target as a line,
    the paper's budget, and dotted power-law fits where they reach the target within 100x; a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for ax, key, name in ((axes[0], "queries", "query evaluations seen in training"),
                          (axes[1], "cpu_hours", "CPU core-hours (2-core Xeon)")):
        for c in curves:
            x = getattr(c, key)
            line, = ax.plot(x, c.val_mae, marker="o", ms=3, label=c.label)
            reach = (extrapolate(c, target)[key] or {}).get("at_target")
            if reach and reach < 100 * x[-1]:            # the power-law fit, drawn on to the target
                xs = np.geomspace(x[-1], reach, 20)
                ax.plot(xs, c.val_mae[-1] * (xs / x[-1]) ** -extrapolate(c, target)[key]["exponent"], ls=":",
                        color=line.get_color(), lw=1.2)
        ax.axhline(target, color="k", ls="--", lw=1, label=f"paper's test MAE {target} m")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(name)
        ax.set_ylabel("validation MAE (m)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].axvline(PAPER_QUERIES, color="0.4", ls="-.", lw=1, label="the paper's budget (1,000 epochs)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Learning curves on the seed-1 dataset (protocol 1.4.0): validation MAE against training compute")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    atomic_write(Path(out), buffer.getvalue())
    return Path(out)
