"""The leaderboard's plots of one board table: error against query time (a Pareto front per
track), error per distance band, query time against query count. A method keeps one colour on
every page (:func:`method_colour`), labels never print over each other (:func:`place_labels`)
and legends stand beside the axes, off the data."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from baselines.registry import BUILTIN
from benchmark.harness.timing import unsteady
from core.metrics import APPROACH_SPEEDS_M_S, BANDS
from pictures.samples import save_figure

TRACK_MARKERS = {"sensor": "o", "oracle": "s"}
TRACK_FRONTS = {"sensor": "-", "oracle": "--"}
LABEL_OFFSETS = [(dx, dy) for r in (4, 9, 15, 22) for dx, dy in ((r, r), (r, -r), (-r, r), (-r, -r), (r, 0), (-r, 0),
                                                                  (0, r), (0, -r))]


def method_colour(name: str):
    """The colour of method ``name`` on every plot: a built-in's by its place in the registry,
    another's by a hash of its name, both in the 40 colours of tab20 and tab20b."""
    import matplotlib.pyplot as plt

    palette = [plt.cm.tab20(k) for k in range(20)] + [plt.cm.tab20b(k) for k in range(20)]
    names = list(BUILTIN)
    k = names.index(name) if name in names else len(names) + zlib.crc32(name.encode()) % (len(palette) - len(names))
    return palette[k % len(palette)]


def place_labels(ax, points: list[tuple[float, float]], texts: list[str], fontsize: float = 6) -> list:
    """Write ``texts`` beside their data ``points``, each at the first of :data:`LABEL_OFFSETS`
    (points) where it overlaps no label placed before it and no point's marker; returns the text
    artists."""
    from matplotlib.transforms import Bbox

    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    markers = [Bbox.from_extents(u - 4, v - 4, u + 4, v + 4) for u, v in ax.transData.transform(np.asarray(points))]
    placed, artists = list(markers), []
    for (x, y), text in zip(points, texts):
        for dx, dy in LABEL_OFFSETS:
            artist = ax.annotate(text, (x, y), fontsize=fontsize, xytext=(dx, dy), textcoords="offset points",
                                 ha="left" if dx >= 0 else "right", va="bottom" if dy >= 0 else "top")
            box = artist.get_window_extent(renderer).expanded(1.05, 1.1)
            if not any(box.overlaps(other) for other in placed):
                break
            artist.remove()
        else:                                   # no free spot: the last one, with a leader line to its point
            artist = ax.annotate(text, (x, y), fontsize=fontsize, xytext=LABEL_OFFSETS[-1], textcoords="offset points",
                                 arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.5"})
            box = artist.get_window_extent(renderer)
        placed.append(box)
        artists.append(artist)
    return artists


def _legend_outside(ax, **kwargs) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False, **kwargs)


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other point beats in both (time, error), by increasing time."""
    front, best = [], np.inf
    for x, y in sorted(points):
        if y < best:
            front.append((x, y))
            best = y
    return front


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
        fig, ax = plt.subplots(figsize=(8.5, 4.8))
        pts = sorted((r["timing"]["query"][size]["median_ms"], r["metrics"]["overall"]["mae"], r["method"]["name"],
                      r["method"]["track"], unsteady(r["timing"]["query"][size])) for r in timed)
        for x, y, name, track, shaky in pts:
            colour = method_colour(name)
            ax.scatter(x, y, s=28, marker=TRACK_MARKERS[track], c="none" if shaky else [colour], edgecolors=[colour])
        for track in TRACK_MARKERS:
            front = pareto_front([(x, y) for x, y, _, t, _ in pts if t == track])
            if front:
                ax.step(*zip(*front), where="post", c="0.5", lw=0.8, ls=TRACK_FRONTS[track],
                        label=f"Pareto front, {track} track")
                ax.scatter([], [], marker=TRACK_MARKERS[track], c="0.4", label=f"{track} track")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(bottom=0.0)                  # MAE >= 0: no negative half of the symlog axis
        ax.set_xlabel(f"query time for {int(size):,} points (ms, log)")
        ax.set_ylabel("MAE (m)")
        if any(p[4] for p in pts):
            ax.scatter([], [], c="none", edgecolors="0.3", label="unsteady timing (!)")
        _legend_outside(ax, fontsize=7)
        ax.set_title("error vs. query time", fontsize=9)
        fig.tight_layout()                       # first: the labels are placed where they are drawn
        place_labels(ax, [(x, y) for x, y, *_ in pts], [name + ("!" if shaky else "") for _, _, name, _, shaky in pts])
        files["Error vs. query time"] = save_figure(fig, out / f"{slug}-pareto.png", layout=False).name
    fig, ax = plt.subplots(figsize=(8.5, 4.5))
    width = 0.8 / max(1, len(records))
    for k, r in enumerate(records):
        values = [r["metrics"]["per_band"][b]["mae"] or 0.0 for b, _, _ in BANDS]
        ax.bar(np.arange(len(BANDS)) + k * width, values, width, label=r["method"]["name"],
               color=method_colour(r["method"]["name"]))
    ax.set_xticks(np.arange(len(BANDS)) + 0.4 - width / 2, ["|d| < 1 cm", "1-5 cm", "5-25 cm", ">= 25 cm"])
    ax.set_yscale("log")
    ax.set_ylabel("MAE (m, log)")
    _legend_outside(ax, fontsize=6, ncol=1 if len(records) <= 16 else 2)
    ax.set_title("error by distance band", fontsize=9)
    files["Error by distance band"] = _save(fig, out / f"{slug}-bands.png")
    if timed:
        fig, ax = plt.subplots(figsize=(8.5, 4.5))
        for r in timed:
            sizes = sorted(int(s) for s in r["timing"]["query"])
            ax.plot(sizes, [r["timing"]["query"][str(s)]["median_ms"] for s in sizes], marker="o", ms=3,
                    label=r["method"]["name"], color=method_colour(r["method"]["name"]))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("query points")
        ax.set_ylabel("query time (ms, log)")
        _legend_outside(ax, fontsize=6, ncol=1 if len(timed) <= 16 else 2)
        ax.set_title("query time vs. query count", fontsize=9)
        files["Query time vs. query count"] = _save(fig, out / f"{slug}-timing.png")
    return files


def margin_latency_plot(points: list[tuple[str, float, float]], path: Path, speed: float = APPROACH_SPEEDS_M_S[0],
                        latency: str = "prepare + query of 1,000 points") -> str:
    """Calibrated margin (m) against answer time (ms) of ``points`` (name, latency ms, margin m),
    with lines of equal separation cost (:func:`core.metrics.separation_cost` at ``speed`` m/s):
    a method left of and below another costs a robot less; ``latency`` says what the time is.
    Writes ``path``; returns its name."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 4.8))
    times = np.array([p[1] for p in points])
    margin = np.array([p[2] for p in points])
    for name, x, y in points:
        ax.scatter(x, y, s=28, c=[method_colour(name)])
    ax.set_xscale("log")
    x_lo, x_hi = times.min() / 2, times.max() * 2
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(0.0, max(margin.max() * 1.15, 0.01))
    xs = np.geomspace(x_lo, x_hi, 200)
    for cost in (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0):
        ys = cost - speed * xs / 1000.0
        if (ys > 0).any() and cost - speed * x_lo / 1000 <= ax.get_ylim()[1] * 3:
            ax.plot(xs[ys > 0], ys[ys > 0], c="0.75", lw=0.7, ls=":")
            ax.annotate(f"{100 * cost:g} cm", (xs[ys > 0][0], min(ys[ys > 0][0], ax.get_ylim()[1])), fontsize=6,
                        color="0.5", xytext=(2, -8), textcoords="offset points")
    ax.set_xlabel(f"answer time for a frame: {latency} (ms, log)")
    ax.set_ylabel("calibrated margin at alpha = 1 % (m)")
    ax.set_title(f"margin against latency: dotted lines of equal separation cost at {speed:g} m/s "
                 "(margin + speed x time)", fontsize=9)
    fig.tight_layout()
    place_labels(ax, [(x, y) for _, x, y in points], [name for name, _, _ in points])
    return save_figure(fig, path, layout=False).name


def _save(fig, path: Path) -> str:
    return save_figure(fig, path).name
