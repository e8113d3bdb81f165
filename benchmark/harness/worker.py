"""A method's own process: ``python -m benchmark.harness.worker IN_FD OUT_FD``, started by
:class:`benchmark.harness.runner.WorkerMethod`, never by hand.

It builds one method (the first message names it and its parameters), then answers the harness's
calls (``prepare``, ``query``, ``query_uncertainty``, ``gradient``) over the pipe
(:mod:`benchmark.harness.channel`) until ``close`` or the pipe ends. After a call whose header carries
``awake_s`` (a timed call) it polls the pipe that long for the next one before it sleeps. It has
no path to the dataset: the frames arrive as messages, and only the inputs the method declared
are in them. Its stdout and stderr are the method's log file. A Python audit hook notes every
file opened from the build on (outside the Python installation), which each answer reports so
that the harness can hash them (:mod:`benchmark.harness.provenance`).

A build message without a method name builds :class:`Empty`, whose answers cost nothing: the
harness times it for the channel's own round trip.
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import os
import sys
import traceback

import numpy as np

from baselines.base import SDFMethod
from baselines.registry import make_method
from benchmark.harness.channel import ChannelClosed, Reader, decode_observation, receive, send
from benchmark.harness.sandbox import WALL_ENV, landlock_abi, restrict_self, rules_from_env
from core.errors import UserError

SENSOR_INPUTS = frozenset({"keypoints", "surface_points", "cameras"})
# Not the method's files: the Python installation, the system, and the private copy of the
# compiled kernels the harness gives a sandboxed worker (``NUMBA_CACHE_DIR``, benchmark.harness.runner).
# Nor what the method writes itself into the scratch folder a walled worker gets (``TMPDIR``).
_SKIPPED_ROOTS = tuple(os.path.realpath(p) + os.sep for p in {sys.prefix, sys.base_prefix, sys.exec_prefix}) + (
    "/proc/", "/dev/", "/sys/", "/etc/", "/usr/share/") + tuple(
    os.path.realpath(os.environ[k]) + os.sep for k in ("NUMBA_CACHE_DIR", "TMPDIR") if os.environ.get(k)
    and WALL_ENV in os.environ)
NUMBA_CACHE_SUFFIXES = (".nbi", ".nbc")


class Empty(SDFMethod):
    """Zeros for every point after receiving the whole sensor-track observation: the channel's floor."""

    name = "channel-floor"
    inputs = SENSOR_INPUTS

    def prepare(self, obs):
        return None

    def query(self, state, points):
        return np.zeros(len(points), np.float32)


class OpenedFiles:
    """The files opened in this process since :meth:`start` (absolute, outside the Python
    installation); :meth:`take` hands over those not yet reported."""

    def __init__(self) -> None:
        self.seen: set[str] = set()
        self.new: list[str] = []
        self.on = False

    def start(self) -> None:
        self.on = True
        sys.addaudithook(self._hook)

    def _hook(self, event: str, args: tuple) -> None:
        if not self.on or event != "open" or not args or not isinstance(args[0], (str, bytes, os.PathLike)):
            return
        path = os.path.realpath(os.fsdecode(args[0]))
        if f"{os.sep}__pycache__{os.sep}" in path:              # the code, not its compiled cache
            if path.endswith(".pyc"):
                path = importlib.util.source_from_cache(path)
            elif path.endswith(NUMBA_CACHE_SUFFIXES):              # numba: <module>.<function>-<line>.<python>.nbi
                path = os.path.join(os.path.dirname(os.path.dirname(path)), os.path.basename(path).split(".")[0] + ".py")
        if path not in self.seen and not path.startswith(_SKIPPED_ROOTS) and os.path.isfile(path):
            self.seen.add(path)
            self.new.append(path)

    def take(self) -> list[str]:
        out, self.new = self.new, []
        return out


class BadOutput(Exception):
    """A call returned something that is not an array of floats."""


def _floats(value, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise BadOutput(f"{what} returned {type(value).__name__}, not an array of floats ({exc})") from None


def _synchronise(method: SDFMethod) -> None:
    if method.device == "cuda":
        import torch

        torch.cuda.synchronize()


def _build(header: dict, opened: OpenedFiles) -> SDFMethod:
    opened.start()
    if not header.get("name"):
        return Empty()
    return make_method(header["name"], header.get("params") or {}, header.get("device", "cpu"))


def _describe(method: SDFMethod) -> dict:
    try:
        source = inspect.getsourcefile(type(method))
    except TypeError:
        source = None
    block = {"name": method.name, "version": str(method.version), "params": method.get_params(),
             "track": method.track, "inputs": sorted(method.inputs),
             "requires": sorted(getattr(method, "requires", ())), "parameter_count": method.parameter_count(),
             "device": method.device, "training_data": method.training_data(),
             "source": os.path.realpath(source) if source else None,
             "gradient": "central differences" if type(method).gradient is SDFMethod.gradient else "own",
             "kernels": _kernel_files(method)}
    return json.loads(json.dumps(block, default=str))


def _kernel_files(method: SDFMethod) -> dict[str, str | None]:
    """The modules whose kernels the method declares, with each one's file as imported here (the
    harness copies their compiled cache in before the first call: benchmark.harness.kernel_cache)."""
    out = {}
    for name in getattr(method, "kernels", ()):
        try:
            out[str(name)] = os.path.abspath(importlib.import_module(name).__file__)
        except (ImportError, TypeError, AttributeError):
            out[str(name)] = None
    return out


def _answer(method: SDFMethod, op: str, header: dict, arrays: dict, state):
    """``(reply header, reply arrays, new state)`` for one call."""
    if op == "prepare":
        state = method.prepare(decode_observation(header, arrays))
        _synchronise(method)
        return {}, {}, state
    if op == "update":
        state = method.update(decode_observation(header, arrays), float(header["t"]))
        _synchronise(method)
        return {}, {}, state
    if op == "reset":
        method.reset()
        return {}, {}, None
    points = arrays["points"]
    points.setflags(write=False)
    if op == "query":
        values = _floats(method.query(state, points), "query")
        _synchronise(method)
        return {}, {"values": values}, state
    if op == "query_uncertainty":
        pred, spread = method.query_with_uncertainty(state, points)
        _synchronise(method)
        out = {"values": _floats(pred, "query")}
        if spread is not None:
            out["spread"] = _floats(spread, "uncertainty")
        return {}, out, state
    if op == "gradient":
        values = _floats(method.gradient(state, points), "gradient")
        _synchronise(method)
        return {}, {"values": values}, state
    raise ValueError(f"unknown call {op!r}")


def _wall() -> list[str]:
    """Restrict this process with Landlock as the harness asked (:data:`benchmark.harness.sandbox.WALL_ENV`),
    before any of the method's code is imported: the walls it now stands behind. Where the
    harness requires it (``landlock`` isolation) and the kernel cannot, the worker stops."""
    rules = rules_from_env()
    if rules is None:
        return []
    try:
        return [f"landlock (ABI {restrict_self(rules)})"]
    except (OSError, ImportError) as exc:
        if rules.get("required"):
            raise SystemExit(f"the worker could not restrict itself with Landlock ({exc})")
        return [f"no landlock (ABI {landlock_abi()}: {exc})"]


def serve(fd_in: int, fd_out: int) -> None:
    """Restrict itself, build the method the first message names, then answer calls until ``close``."""
    opened = OpenedFiles()
    os.set_blocking(fd_in, False)
    walls = _wall()
    reader = Reader(fd_in)
    header, _ = receive(reader)
    try:
        method = _build(header, opened)
    except UserError as exc:   # a bad name or parameter: the user's error, as in-process
        send(fd_out, {"ok": False, "user_error": True, "error": str(exc), "opened": opened.take()})
        return
    except Exception as exc:  # the method's constructor failed: a failed record
        traceback.print_exc()
        send(fd_out, {"ok": False, "error": f"building it raised {type(exc).__name__}: {exc}", "opened": opened.take()})
        return
    send(fd_out, {"ok": True, "method": _describe(method), "walls": walls, "opened": opened.take()})
    state, awake_s = None, 0.0
    while True:
        try:
            header, arrays = receive(reader, awake_s=awake_s)
        except ChannelClosed:
            return
        awake_s = float(header.get("awake_s") or 0.0)
        op = header.get("op")
        if op == "close":
            return
        try:
            reply, out, state = _answer(method, op, header, arrays, state)
        except BadOutput as exc:
            send(fd_out, {"ok": False, "error": str(exc), "opened": opened.take()})
            continue
        except Exception as exc:  # a method's own bug: the harness names the frame
            traceback.print_exc()
            send(fd_out, {"ok": False, "error": f"{op} raised {type(exc).__name__}: {exc}", "opened": opened.take()})
            continue
        send(fd_out, {"ok": True, **reply, "opened": opened.take()}, out)


if __name__ == "__main__":
    serve(int(sys.argv[1]), int(sys.argv[2]))
