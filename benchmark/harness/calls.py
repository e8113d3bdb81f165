"""Calling into a method: what it raises becomes a :class:`MethodFailure` naming the frame, and
what it returns is checked before any metric is taken; and its answers on every frame of a set
(:func:`predict`), as every track asks them."""

from __future__ import annotations

from typing import Callable

import numpy as np

from baselines.base import SDFMethod
from benchmark.harness.runner import MethodFailure
from dataset.frames import EvalSet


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


def predict(method: SDFMethod, data: EvalSet, progress: bool = False, uncertainty: bool = False):
    """``(F, q)`` float32 predictions of ``method`` on every frame's queries; with
    ``uncertainty``, the pair ``(predictions, spread)``, ``spread (F, q)`` the method's
    :meth:`SDFMethod.uncertainty` (``None`` when it gives none; then it is asked on frame 0 only)."""
    from tqdm import tqdm

    out = np.empty(data.sdf.shape, np.float32)
    spread = np.empty(data.sdf.shape, np.float32) if uncertainty else None
    frames = tqdm(data.sample_ids, desc=method.name, unit="frame", leave=False, disable=not progress)
    for i, sid in enumerate(frames):
        obs = data.observation(i, method.inputs)
        state = call_method("prepare", sid, lambda: method.prepare(obs))
        points = data.query_points[i]
        if spread is None:
            out[i] = call_method("query", sid, lambda: checked(method.query(state, points), len(points)))
            continue
        pred, given = call_method("query", sid, lambda: method.query_with_uncertainty(state, points))
        out[i] = call_method("query", sid, lambda: checked(pred, len(points)))
        if given is None:
            spread = None
            continue
        spread[i] = call_method("uncertainty", sid, lambda: checked(given, len(points)))
        if (spread[i] <= 0).any():
            raise MethodFailure(f"frame {sid}: uncertainty returned values <= 0 (a spread must be positive)")
    return (out, spread) if uncertainty else out
