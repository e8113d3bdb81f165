"""Calling into a method: what it raises becomes a :class:`MethodFailure` naming the frame, and
what it returns is checked before any metric is taken."""

from __future__ import annotations

from typing import Callable

import numpy as np

from benchmark.runner import MethodFailure


def checked(output, count: int) -> np.ndarray:
    """``output`` as ``(count,)`` float32, or :class:`MethodFailure` saying what is wrong with it."""
    try:
        out = np.asarray(output, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise MethodFailure(f"query returned {type(output).__name__}, not an array of floats ({exc})") from None
    if out.shape != (count,):
        raise MethodFailure(f"query returned shape {out.shape} for {count} points, expected ({count},)")
    bad = ~np.isfinite(out)
    if bad.any():
        raise MethodFailure(f"query returned {int(bad.sum())} NaN/inf values of {count}")
    return out


def call_method(what: str, frame: str, fn: Callable):
    """``fn()``, a call into a method: whatever it raises becomes a :class:`MethodFailure` that
    names the frame, so that only the method's own errors are the method's (the harness's
    code runs outside such calls, and its errors stay errors of the run)."""
    try:
        return fn()
    except MethodFailure as exc:
        raise MethodFailure(f"frame {frame}: {exc}") from None
    except Exception as exc:  # a method's own bug: report it, keep the run going
        raise MethodFailure(f"frame {frame}: {what} raised {type(exc).__name__}: {exc}") from None
