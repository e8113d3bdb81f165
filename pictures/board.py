"""The leaderboard's plots of one board table: error against query time (with the Pareto
front), error per distance band, query time against query count."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmark.timing import unsteady
from core.metrics import BANDS
from pictures.samples import save_figure


def board_plots(records: list[dict], slug: str, out: Path) -> dict[str, str]:
    """Pareto (MAE vs query time at 1K), MAE per distance band, query time vs query count of
    one board table's result ``records``: PNG files ``<slug>-*.png`` in ``out``; returns
    {title: file name}."""
    import matplotlib.pyplot as plt

    files = {}
    timed = [r for r in records if r["timing"] and r["timing"]["query"]]
    sizes = {s for r in timed for s in r["timing"]["query"]}
    size = "1000" if "1000" in sizes else min(sizes, key=int, default=None)
    timed = [r for r in timed if size in r["timing"]["query"]]
    if timed:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        pts = sorted((r["timing"]["query"][size]["median_ms"], r["metrics"]["overall"]["mae"], r["method"]["name"],
                      r["method"]["track"], unsteady(r["timing"]["query"][size])) for r in timed)
        for x, y, name, track, shaky in pts:
            colour = "tab:blue" if track == "sensor" else "tab:orange"
            ax.scatter(x, y, s=25, c="none" if shaky else colour, edgecolors=colour)
            ax.annotate(name + ("!" if shaky else ""), (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
        frontier, best = [], np.inf
        for x, y, *_ in pts:
            if y < best:
                frontier.append((x, y))
                best = y
        ax.step(*zip(*frontier), where="post", c="0.5", lw=0.8, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_xlabel(f"query time for {int(size):,} points (ms, log)")
        ax.set_ylabel("MAE (m)")
        ax.scatter([], [], c="tab:blue", label="sensor track")
        ax.scatter([], [], c="tab:orange", label="oracle track")
        if any(p[4] for p in pts):
            ax.scatter([], [], c="none", edgecolors="0.3", label="unsteady timing (!)")
        ax.legend(fontsize=7)
        ax.set_title("error vs. query time", fontsize=9)
        files["Error vs. query time"] = _save(fig, out / f"{slug}-pareto.png")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    width = 0.8 / max(1, len(records))
    for k, r in enumerate(records):
        values = [r["metrics"]["per_band"][b]["mae"] or 0.0 for b, _, _ in BANDS]
        ax.bar(np.arange(len(BANDS)) + k * width, values, width, label=r["method"]["name"], color=plt.cm.tab20(k % 20))
    ax.set_xticks(np.arange(len(BANDS)) + 0.4 - width / 2, ["|d| < 1 cm", "1-5 cm", "5-25 cm", ">= 25 cm"])
    ax.set_yscale("log")
    ax.set_ylabel("MAE (m, log)")
    ax.legend(fontsize=5, ncol=3)
    ax.set_title("error by distance band", fontsize=9)
    files["Error by distance band"] = _save(fig, out / f"{slug}-bands.png")
    if timed:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for k, r in enumerate(timed):
            sizes = sorted(int(s) for s in r["timing"]["query"])
            ax.plot(sizes, [r["timing"]["query"][str(s)]["median_ms"] for s in sizes], marker="o", ms=3,
                    label=r["method"]["name"], color=plt.cm.tab20(k % 20))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("query points")
        ax.set_ylabel("query time (ms, log)")
        ax.legend(fontsize=5, ncol=3)
        ax.set_title("query time vs. query count", fontsize=9)
        files["Query time vs. query count"] = _save(fig, out / f"{slug}-timing.png")
    return files


def _save(fig, path: Path) -> str:
    return save_figure(fig, path).name
