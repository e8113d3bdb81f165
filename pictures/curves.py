"""The learning-curves figure: validation MAE against training compute, log-log, two panels
(:mod:`benchmark.learning_curves` reads the records and fits the power laws)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from benchmark.learning_curves import PAPER_MAE, PAPER_QUERIES, Curve, extrapolate
from core.files import atomic_write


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
    trained_on = ", ".join(sorted({c.dataset for c in curves if c.dataset})) or "their datasets"
    fig.suptitle(f"Learning curves on {trained_on}: validation MAE against training compute")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    atomic_write(Path(out), buffer.getvalue())
    return Path(out)
