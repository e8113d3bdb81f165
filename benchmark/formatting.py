"""How every table writes a figure: a missing value, an interval, an unsteady time. One place,
so that the terminal tables, LEADERBOARD.md, the page and the streaming page agree."""

from __future__ import annotations

from benchmark.harness.timing import unsteady


def number(value, fmt: str, scale: float = 1.0) -> str:
    """``value x scale`` as ``fmt``, or ``-`` where there is none."""
    return "-" if value is None else format(value * scale, fmt)


def interval(ci, fmt: str, scale: float = 1.0) -> str:
    """``[lo, hi]`` of a 95 % interval ``ci`` (a pair), or ``-`` where there is none."""
    return "-" if ci is None else f"[{ci[0] * scale:{fmt}}, {ci[1] * scale:{fmt}}]"


def after(ci, fmt: str, scale: float = 1.0) -> str:
    """`` [lo, hi]`` to write after a figure, or nothing where it has no interval."""
    return "" if not ci else " " + interval(ci, fmt, scale)


def ci_text(block: dict, key: str, fmt: str, scale: float = 1.0) -> str:
    """:func:`interval` of the figure ``key`` of a metrics ``block`` (its ``ci95``)."""
    return interval((block.get("ci95") or {}).get(key), fmt, scale)


def timed_text(stats: dict | None, fmt: str) -> str:
    """A figure's median as ``fmt``, with ``!`` after it when it is :func:`benchmark.harness.timing.unsteady` (``-``: none)."""
    if stats is None:
        return "-"
    return format(stats["median_ms"], fmt) + ("!" if unsteady(stats) else "")
