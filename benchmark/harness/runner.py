"""Where a method runs: in a walled process of its own (``sandbox`` or ``landlock``), in a plain
process of its own, or (for debugging) inside the harness.

``sandbox`` (the default where bubblewrap works) starts the worker (:mod:`benchmark.harness.worker`)
under ``bwrap`` with no capability, a non-root uid and a file system made of an allow-list
(:mod:`benchmark.harness.sandbox`); the worker then restricts itself with Landlock too. ``landlock``
(the default where bubblewrap is missing) starts a plain process that restricts itself with
Landlock before it builds the method. With neither, :func:`default_isolation` refuses in one
line rather than step down. ``process`` starts the same worker without walls: the method still
cannot reach the harness's memory or another method's inputs, but it could read files the user
can; its records are never ranked. ``none`` builds the method in the harness's process; its
records say so and the leaderboard refuses them unless told ``--allow-unisolated``. Every
worker runs under :class:`benchmark.harness.sandbox.Limits`, and its whole process group is killed
when it closes.

The harness owns the clock: a :class:`WorkerMethod` call is timed from the harness's side of
the pipe, and :func:`channel_floor` times an empty method through the same channel so that the
record can give the floor beside the figures. While timed (:meth:`WorkerMethod.kept_awake`) a
worker polls its pipe between calls instead of sleeping. Each call has a deadline
(:attr:`Isolation.call_timeout_s`): a method that does not answer is stopped and the call fails
with the frame named. The worker's stdout and stderr go, through a pipe the harness reads, to
the method's log file (at most ``Limits.log_bytes`` of it); a reply larger than its answer
needs stops the worker.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.base import SDFMethod
from baselines.registry import BUILTIN, find_method, load_class, make_method
from benchmark.harness import kernel_cache
from benchmark.harness.channel import (ChannelClosed, ChannelTimeout, Reader, ReplyTooLarge, encode_observation,
                                       receive, send)
from benchmark.harness.sandbox import (LANDLOCK_MIN_ABI, RANKED_ISOLATIONS, REPO, SANDBOX_UID, WALL_ENV, Limits,
                                       apply_limits, bubblewrap, check_named_files, covered, install_hint, landlock_abi,
                                       sandbox_command, stated_reads, wall_rules)
from core.errors import UserError
from core.files import file_name
from core.types import Observation
from generators.executors import die_with_parent

ISOLATIONS = ("sandbox", "landlock", "process", "none")
CALL_TIMEOUT_S = 120.0
AWAKE_S = 0.05                   # a timed call's worker polls this long for the next call before it sleeps
PIPE_BYTES = 1 << 20              # each pipe's buffer (Linux's limit for a user, /proc/sys/fs/pipe-max-size)
BUILD_TIMEOUT_S = 600.0          # a build loads a checkpoint, and torch.compile compiles on the first calls
_ENVIRONMENT = ("PATH", "LANG", "LC_ALL", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "CUDA_VISIBLE_DEVICES", "TZ")


class MethodFailure(Exception):
    """A method raised, returned unusable output, or did not answer in time; the message says on which frame."""


def available_isolation() -> str | None:
    """The strongest wall this machine can build: ``sandbox`` (bubblewrap), ``landlock``, or ``None``."""
    if bubblewrap():
        return "sandbox"
    return "landlock" if landlock_abi() >= LANDLOCK_MIN_ABI else None


def default_isolation() -> str:
    """``sandbox`` where bubblewrap works, else ``landlock`` where the kernel has it; with neither,
    a :class:`UserError` that says how to get one (never a silent step down to a plain process)."""
    mode = available_isolation()
    if mode is None:
        raise UserError(f"no sandbox can be made here: {install_hint()}; or pass --isolation process to run methods "
                        "unsandboxed (such records are marked and never ranked)")
    return mode


@dataclass(frozen=True)
class Isolation:
    """How methods are run: ``mode`` (one of :data:`ISOLATIONS`), the seconds one call may take
    (``call_timeout_s``), the folders never shown to a worker besides everything off the
    allow-list (``hidden``: the dataset's and the results' folders, refused as parameters), where
    each method's log goes (``log_dir``; ``None``: a temporary folder) and the worker's
    :class:`benchmark.harness.sandbox.Limits`."""

    mode: str = "process"
    call_timeout_s: float = CALL_TIMEOUT_S
    hidden: tuple[Path, ...] = ()
    log_dir: Path | None = None
    limits: Limits = field(default_factory=Limits)

    def __post_init__(self) -> None:
        if self.mode not in ISOLATIONS:
            raise UserError(f"--isolation {self.mode}: choose one of {', '.join(ISOLATIONS)}")
        if not (self.call_timeout_s > 0):
            raise UserError(f"--call-timeout must be a positive number of seconds, got {self.call_timeout_s}")
        if self.mode == "sandbox" and bubblewrap() is None:
            raise UserError("--isolation sandbox needs bubblewrap (Debian: apt-get install bubblewrap) able to make "
                            "user namespaces here; use --isolation landlock where the kernel has Landlock")
        if self.mode == "landlock" and landlock_abi() < LANDLOCK_MIN_ABI:
            raise UserError(f"--isolation landlock needs Landlock ABI {LANDLOCK_MIN_ABI} (Linux 6.7+) and the landlock "
                            f"bindings; this machine offers ABI {landlock_abi()}: {install_hint()}")

    @property
    def walled(self) -> bool:
        """Whether the worker is sandboxed (its records can be ranked)."""
        return self.mode in RANKED_ISOLATIONS

    def describe(self, walls: list[str] | None = None) -> dict:
        """The record's ``isolation`` block; ``walls``: what the worker reported it stood behind."""
        sandboxed = self.mode == "sandbox"
        block = {"mode": self.mode, "tool": bubblewrap() if sandboxed else None,
                 "network": not self.walled, "call_timeout_s": self.call_timeout_s,
                 "hidden": ["everything off the allow-list", "dataset", "results"] if self.walled else [],
                 "limits": self.limits.to_dict() if self.mode != "none" else None}
        if self.walled:
            block.update(walls=list(walls or []), uid=SANDBOX_UID if sandboxed else None, capabilities="none",
                         reads=stated_reads())
        return block


def _keep_log(stream, path: Path, limit: int) -> None:
    """Copy what a worker prints into its log file, the first ``limit`` bytes of it; the rest is
    read and dropped (one line says so), so that a method printing without end fills no disk and
    never blocks on a full pipe."""
    kept, cut = 0, False
    with open(path, "ab") as log:
        while chunk := stream.read1(1 << 16):
            if kept < limit:
                log.write(chunk[:limit - kept])
                log.flush()
            elif not cut:
                log.write(f"\n[the log is cut here: at most {limit} bytes are kept]\n".encode())
                log.flush()
                cut = True
            kept += len(chunk)
    stream.close()


class WorkerMethod(SDFMethod):
    """A method built and run in a worker process (:mod:`benchmark.harness.worker`): the harness's
    stand-in for it, with the same interface. ``opened`` lists the files the worker reported
    opening (:mod:`benchmark.harness.provenance` hashes them); ``gradient_kind`` says whether the
    method's class has a gradient of its own."""

    inputs = frozenset()

    def __init__(self, name: str | None, params: dict[str, str] | None, device: str, isolation: Isolation) -> None:
        super().__init__(device)
        self.isolation = isolation
        self.opened: list[str] = []
        self.awake_s = 0.0
        self._stopped: str | None = None
        self._param_values = [str(v) for v in (params or {}).values()]
        log_dir = Path(isolation.log_dir) if isolation.log_dir else Path(tempfile.mkdtemp(prefix="humansdf-logs-"))
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / file_name(name or "channel-floor", ".log")
        self.kernels: dict[str, str | None] = {}    # module -> its file, of the kernels the method declares
        self._start()
        if self.isolation.walled and name in BUILTIN:    # the project's own method: its kernels before it builds
            self.kernels = {m: None for m in load_class(BUILTIN[name]).kernels}
            kernel_cache.seed(self._kernels, self.kernels, name)
        reply = self._call({"op": "build", "name": name, "params": params or {}, "device": device}, {},
                           BUILD_TIMEOUT_S, "building it", (0, 0))[0]
        block = reply["method"]
        # the name the user asked for, never the one the method's object gives (a property can say anything)
        self.name, self.version, self._params = name or "channel-floor", block["version"], block["params"]
        self.inputs, self.device, self.source = frozenset(block["inputs"]), block["device"], block["source"]
        self.requires = frozenset(block["requires"])
        self._parameter_count, self._training_data = block["parameter_count"], block["training_data"]
        self.gradient_kind = block["gradient"]       # "own" or "central differences", as the class has it
        self.walls = list(reply.get("walls") or [])   # what the worker stands behind, as it reported after restricting itself
        declared = {str(m): (str(f) if f else None) for m, f in (block.get("kernels") or {}).items()}
        if self.isolation.walled and set(declared) - set(self.kernels):   # a plugin's: before its first call
            kernel_cache.seed(self._kernels, {m: f for m, f in declared.items() if m not in self.kernels}, self.name)
        self.kernels = {**declared, **self.kernels}
        if self.isolation.mode == "sandbox":
            self.walls = [f"bubblewrap ({bubblewrap()})", *self.walls]

    def _start(self) -> None:
        worker_reads, harness_writes = os.pipe()
        harness_reads, worker_writes = os.pipe()
        for fd in (harness_writes, worker_writes):
            try:                             # a 20K-point message in one write (the default holds 64 KiB)
                fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
            except OSError:
                pass
        env = {k: os.environ[k] for k in _ENVIRONMENT if k in os.environ}
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        env["HOME"] = os.path.expanduser("~")
        command = [sys.executable, "-m", "benchmark.harness.worker", str(worker_reads), str(worker_writes)]
        self._scratch = None
        cover = covered(self.isolation.hidden)          # walked once per worker: the folders it may never read
        named = check_named_files(tuple(Path(v) for v in self._param_values if Path(v).is_file()), cover)
        if self.isolation.walled:
            self._kernels = Path(tempfile.mkdtemp(prefix="humansdf-kernels-"))   # filled by kernel_cache.seed
            self._scratch = Path(tempfile.mkdtemp(prefix="humansdf-scratch-"))
            writable = (self._kernels, self._scratch)
            env.update(NUMBA_CACHE_DIR=str(self._kernels), TMPDIR=str(self._scratch), HOME=str(self._scratch))
            env[WALL_ENV] = json.dumps({**wall_rules(cover, named, writable),
                                         "required": self.isolation.mode == "landlock"})
            if self.isolation.mode == "sandbox":
                command = sandbox_command(self.isolation.hidden, named, writable, cover) + command
        limits = self.isolation.limits

        def start_up(parent: int = os.getpid()) -> None:
            die_with_parent(parent)
            apply_limits(limits)

        self._process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                         stderr=subprocess.STDOUT, env=env, cwd=REPO,
                                         pass_fds=(worker_reads, worker_writes), start_new_session=True,
                                         preexec_fn=start_up)
        self._log = threading.Thread(target=_keep_log, args=(self._process.stdout, self.log_path, limits.log_bytes),
                                     daemon=True)
        self._log.start()
        os.close(worker_reads)
        os.close(worker_writes)
        self._out, self._in = harness_writes, harness_reads
        for fd in (self._out, self._in):
            os.set_blocking(fd, False)
        self._reader = Reader(self._in)

    def _call(self, header: dict, arrays: dict, timeout_s: float, what: str,
              reply: tuple[int, int] = (0, 0)) -> tuple[dict, dict]:
        """One call: ``reply`` is the most arrays and array bytes its answer may hold (a reply
        over them, plus the limits' slack, stops the worker: it fails the call)."""
        if self._stopped:
            raise MethodFailure(self._stopped)
        deadline = time.monotonic() + timeout_s
        if self.awake_s and header["op"] != "build":
            header = {**header, "awake_s": self.awake_s}
        try:
            send(self._out, header, arrays, deadline)
            reply, out = receive(self._reader, deadline, max_arrays=reply[0],
                                 max_bytes=reply[1] + self.isolation.limits.reply_slack_bytes)
        except ChannelTimeout:
            self.close()
            limit = "--call-timeout" if timeout_s == self.isolation.call_timeout_s else "the build limit"
            self._stopped = f"{what} did not return within {timeout_s:g} s ({limit}); the method's process was stopped"
            raise MethodFailure(self._stopped) from None
        except ChannelClosed as exc:
            self.close()
            self._stopped = f"the method's process ended during {what} ({exc}; its log: {self.log_path})"
            raise MethodFailure(self._stopped) from None
        except ReplyTooLarge as exc:
            self.close()
            self._stopped = f"{what} replied beyond its answer ({exc}); the method's process was stopped"
            raise MethodFailure(self._stopped) from None
        self.opened += [p for p in reply.get("opened", []) if isinstance(p, str)]
        if not reply.get("ok"):
            if reply.get("user_error") and header["op"] == "build":
                self.close()
                raise UserError(str(reply.get("error")))
            raise MethodFailure(str(reply.get("error")))
        return reply, out

    @contextmanager
    def kept_awake(self, seconds: float = AWAKE_S):
        """Within: after each answer the worker polls its pipe ``seconds`` for the next call
        before it sleeps, so that timed calls, which follow each other within milliseconds, time
        the method on a warm core rather than a process waking up (as a control loop runs it)."""
        self.awake_s = seconds
        try:
            yield self
        finally:
            self.awake_s = 0.0

    def close(self) -> None:
        """Stop the worker: asked first, then its whole process group killed (whatever it
        started in the background dies with it), its private folders removed."""
        process = getattr(self, "_process", None)
        if process is None or getattr(self, "_closed", False):
            return
        self._closed = True
        try:
            if process.poll() is None:
                send(self._out, {"op": "close"}, None, time.monotonic() + 1.0)
                process.wait(timeout=2.0)
        except (ChannelClosed, ChannelTimeout, subprocess.TimeoutExpired):
            pass
        finally:
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            if process.poll() is None:
                process.wait()
            self._log.join(timeout=5.0)
            for fd in (self._out, self._in):
                try:
                    os.close(fd)
                except OSError:
                    pass
            if getattr(self, "_kernels", None):
                kernel_cache.keep(self._kernels, self.kernels, getattr(self, "name", ""))   # a plugin's own kernels
            for folder in (getattr(self, "_kernels", None), getattr(self, "_scratch", None)):
                if folder:
                    shutil.rmtree(folder, ignore_errors=True)

    def __enter__(self) -> "WorkerMethod":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def get_params(self) -> dict:
        return dict(self._params)

    def parameter_count(self) -> int | None:
        return self._parameter_count

    def training_data(self) -> dict | None:
        """What the method says it was trained on (the harness decides from the training
        record bound to the checkpoint it loaded, :mod:`benchmark.harness.provenance`)."""
        return self._training_data

    def prepare(self, obs: Observation):
        header, arrays = encode_observation(obs)
        self._call({"op": "prepare", **header}, arrays, self.isolation.call_timeout_s, "prepare")
        return None

    def reset(self) -> None:
        self._call({"op": "reset"}, {}, self.isolation.call_timeout_s, "reset")

    def update(self, obs: Observation, t: float):
        header, arrays = encode_observation(obs)
        self._call({"op": "update", "t": float(t), **header}, arrays, self.isolation.call_timeout_s, "update")
        return None

    def _points_call(self, op: str, points: np.ndarray, what: str) -> dict:
        per_point = {"query": (1, 4), "query_uncertainty": (2, 8), "gradient": (1, 12)}[op]
        return self._call({"op": op}, {"points": np.asarray(points, np.float32)}, self.isolation.call_timeout_s, what,
                          (per_point[0], per_point[1] * len(points)))[1]

    def query(self, state, points: np.ndarray) -> np.ndarray:
        return self._points_call("query", points, "query")["values"]

    def query_with_uncertainty(self, state, points: np.ndarray):
        out = self._points_call("query_uncertainty", points, "query")
        return out["values"], out.get("spread")

    def uncertainty(self, state, points: np.ndarray):
        return self.query_with_uncertainty(state, points)[1]

    def gradient(self, state, points: np.ndarray) -> np.ndarray:
        return self._points_call("gradient", points, "gradient")["values"]


def open_method(name: str, params: dict[str, str] | None, device: str, isolation: Isolation) -> SDFMethod:
    """Method ``name`` built as ``isolation`` says: a :class:`WorkerMethod` (close it when done),
    or with ``none`` the method itself. A bad name or parameter is a :class:`UserError` either way."""
    if isolation.mode == "none":
        return make_method(name, params, device)
    find_method(name)                      # an unknown name is found here, no code imported
    return WorkerMethod(name, params, device, isolation)


def close_method(method: SDFMethod) -> None:
    """Stop a method's worker (nothing for one built in-process)."""
    if isinstance(method, WorkerMethod):
        method.close()
