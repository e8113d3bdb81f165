"""The walls around a method's worker: what it may read and write, its privileges and its limits.

Two walls, each enough alone against a method that reads the answer from disk:

- **bubblewrap** (``sandbox`` isolation): new user, PID, IPC, UTS, cgroup and network
  namespaces, every capability dropped (``--cap-drop ALL``: no ``umount``, no remount, even when
  the harness runs as root), a non-root uid inside (:data:`SANDBOX_UID`), a private ``/dev`` and
  ``/tmp``, and a file system built from an allow-list (:func:`readable_roots`): the system's
  libraries, the Python installation, the import path and the repository's code, read-only. The
  repository's results, data and scratch folders (:func:`hidden_in_repo`) are covered by empty
  tmpfs; nothing else of the machine (home, other checkouts, datasets, results) exists inside.
- **Landlock** (``landlock`` isolation, and inside bubblewrap as a second wall): before it
  builds the method the worker restricts itself (:func:`restrict_self`) to reading the same
  allow-list and writing only its own folders, with TCP bind and connect, abstract Unix sockets
  and signals outside its domain denied. Landlock needs no package from the system: a plain
  ``pip install`` brings it (the ``landlock`` bindings), on Linux 5.13 and newer.

Both come with :class:`Limits` (address space, CPU seconds, the size of any file it writes),
set on the worker's process before it starts (:func:`apply_limits`); the harness bounds its log
and each reply's size itself (:mod:`benchmark.harness.runner`, :mod:`benchmark.harness.channel`).
"""

from __future__ import annotations

import ctypes
import functools
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from core.errors import UserError

REPO = Path(__file__).resolve().parents[2]
SANDBOX_UID = 65534          # nobody / nogroup: the uid and gid a sandboxed worker has inside its namespace
SYSTEM_ROOTS = ("/usr", "/bin", "/lib", "/lib64", "/sbin")
# Of /etc, only what the dynamic loader and the C library read (no /etc/shadow, no keys).
SYSTEM_FILES = ("/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/localtime", "/etc/passwd",
                "/etc/group", "/etc/nsswitch.conf", "/etc/alternatives")
# Repository folders a method never reads: result records, predictions, datasets, rendered boards,
# the real takes the test suite reads, scratch output (relative to the repository).
REPO_HIDDEN = ("data", "results", "site", "leaderboard/results", "leaderboard/streaming", "leaderboard/bench",
               "docs/results", "tests/data", ".pytest_cache")
_WALK_SKIPPED = {".git", ".venv", ".cache", "__pycache__", "node_modules"}
RANKED_ISOLATIONS = ("sandbox", "landlock")        # the modes whose records a leaderboard ranks
WALL_ENV = "HUMANSDF_WALL"   # the worker's Landlock rules, JSON: {"read": [...], "write": [...]}


@dataclass(frozen=True)
class Limits:
    """What one worker may use: ``memory_bytes`` of address space (``RLIMIT_AS``, for each of its
    processes), ``cpu_s`` seconds of CPU (``RLIMIT_CPU``), ``file_bytes`` for any one file it
    writes in its scratch folder (``RLIMIT_FSIZE``; torch.compile's headers take hundreds of MB),
    ``log_bytes`` of what it prints (the harness keeps that much of its log and drops the rest),
    and ``reply_slack_bytes`` over what a reply must hold (the channel refuses a reply larger
    than the answer asked for plus this)."""

    memory_bytes: int = 12 << 30        # trimesh-gt's 20K-point query alone peaks at 7 GB of address space
    cpu_s: int = 4 * 3600
    file_bytes: int = 1 << 30
    log_bytes: int = 4 << 20
    reply_slack_bytes: int = 1 << 20

    def __post_init__(self) -> None:
        if min(self.memory_bytes, self.cpu_s, self.file_bytes, self.log_bytes) <= 0:
            raise UserError("the worker's limits (memory, CPU seconds, file and log size) must be positive")

    def to_dict(self) -> dict:
        return {"memory_bytes": self.memory_bytes, "cpu_s": self.cpu_s, "file_bytes": self.file_bytes,
                "log_bytes": self.log_bytes, "reply_slack_bytes": self.reply_slack_bytes}


def apply_limits(limits: Limits) -> None:
    """Set ``limits`` on this process (a worker's, between fork and exec), and no core dumps."""
    for which, value in ((resource.RLIMIT_AS, limits.memory_bytes), (resource.RLIMIT_CPU, limits.cpu_s),
                         (resource.RLIMIT_FSIZE, limits.file_bytes), (resource.RLIMIT_CORE, 0)):
        resource.setrlimit(which, (value, value))


@functools.lru_cache(maxsize=1)
def bubblewrap() -> str | None:
    """``"bwrap X.Y.Z"`` when bubblewrap is installed and can make a sandbox here (capabilities
    dropped, a non-root uid), else ``None``."""
    bwrap = shutil.which("bwrap")
    if bwrap is None:
        return None
    try:
        subprocess.run([bwrap, "--ro-bind", "/", "/", "--unshare-all", "--unshare-user", "--cap-drop", "ALL",
                        "--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID), "true"],
                       check=True, capture_output=True, timeout=20)
        version = subprocess.run([bwrap, "--version"], capture_output=True, text=True, timeout=20).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return None
    return " ".join(version[:2]) or "bubblewrap"


def landlock_abi() -> int:
    """The Landlock ABI this kernel offers (0: none, or the bindings are missing)."""
    try:
        import landlock
    except ImportError:
        return 0
    try:
        return int(landlock.landlock_abi_version())
    except Exception:  # the bindings raise their own errors where the kernel has no Landlock
        return 0


LANDLOCK_MIN_ABI = 4        # TCP rules (Linux 6.7); scoped sockets and signals need ABI 6 (Linux 6.12)


def install_hint() -> str:
    return ("install bubblewrap (Debian: apt-get install bubblewrap) or run on Linux 6.7+ with the landlock "
            "bindings (pip install landlock==1.0.0.dev5, in the project's lock file)")


def _exists(paths) -> list[Path]:
    return [Path(p) for p in paths if os.path.lexists(p)]


def python_roots() -> list[Path]:
    """The Python installation, the virtual environment and every import-path folder (real paths)."""
    roots = [Path(sys.prefix), Path(sys.base_prefix), Path(sys.exec_prefix), Path(sys.executable).parent,
             Path(os.path.realpath(sys.executable)).parent.parent, *(Path(p) for p in sys.path if p and Path(p).is_dir())]
    return sorted({Path(os.path.realpath(p)) for p in roots})


def hidden_in_repo() -> list[Path]:
    """The repository's folders no worker sees: :data:`REPO_HIDDEN`, and any other folder in it
    named ``results`` or holding a dataset (a ``dataset.json``)."""
    hidden = {REPO / h for h in REPO_HIDDEN if (REPO / h).is_dir()}
    for folder, dirs, files in os.walk(REPO):
        here = Path(folder)
        if here != REPO and (here.name == "results" or "dataset.json" in files):
            hidden.add(here)
            dirs[:] = []
            continue
        dirs[:] = [d for d in dirs if d not in _WALK_SKIPPED and not (here / d) in hidden]
    return sorted(hidden)


def covered(hidden: tuple[Path, ...] = ()) -> list[Path]:
    """Every folder a worker must not read although it lies beneath an allowed root: the
    repository's (:func:`hidden_in_repo`) and ``hidden`` (the run's dataset and results folders,
    where they lie beneath the import path, say)."""
    return sorted(set(hidden_in_repo()) | {Path(h).resolve() for h in hidden if Path(h).exists()})


def readable_roots(files: tuple[Path, ...] = ()) -> list[Path]:
    """The allow-list a worker reads from: the system's libraries, the Python installation and
    import path, the repository (less :func:`hidden_in_repo`), and ``files`` (single files a
    method's parameters name, each alone)."""
    roots = {Path(os.path.realpath(p)) for p in _exists(SYSTEM_ROOTS + SYSTEM_FILES)}
    roots |= set(python_roots()) | {REPO} | {Path(os.path.realpath(f)) for f in files}
    return [r for r in sorted(roots) if not any(o in r.parents for o in roots)]      # each once, outermost


def check_named_files(files: tuple[Path, ...], cover: list[Path]) -> tuple[Path, ...]:
    """The files a method's parameters name, refused in one line where one lies in a folder of
    ``cover`` (:func:`covered`: a dataset, a results folder) or beside a dataset."""
    out = []
    for f in files:
        real = Path(os.path.realpath(f))
        inside = [h for h in cover if real == h or h in real.parents]
        near_data = any((p / "dataset.json").exists() for p in real.parents)
        if inside or near_data:
            raise UserError(f"a method parameter names {f}, which lies in a dataset or results folder the method may "
                            "not read: give it a file of its own (a checkpoint outside the data)")
        out.append(real)
    return tuple(out)


def sandbox_command(hidden: tuple[Path, ...], files: tuple[Path, ...] = (), writable: tuple[Path, ...] = (),
                    cover: list[Path] | None = None) -> list[str]:
    """The ``bwrap`` prefix of a sandboxed worker: every namespace new, every capability dropped,
    uid and gid :data:`SANDBOX_UID`, a private ``/dev``, ``/proc`` and ``/tmp``, the allow-list
    (:func:`readable_roots`) bound read-only, the repository's hidden folders covered by empty
    tmpfs, and ``writable`` (the worker's own folders, made for it) bound read-write. ``hidden``
    (the dataset's and the results' folders) is never bound; it may not hold the code. ``cover``:
    :func:`covered` of ``hidden``, where the caller has it already."""
    for h in sorted({Path(h).resolve() for h in hidden if Path(h).exists()}):
        if any(h == n or h in n.parents for n in (REPO, Path(sys.prefix).resolve())):
            raise UserError(f"{h} holds the code the methods run, so the sandbox cannot hide it: give the dataset "
                            "and the results folders of their own (e.g. --out results/NAME.json)")
    command = ["bwrap", "--die-with-parent", "--unshare-all", "--unshare-user", "--new-session", "--cap-drop", "ALL",
               "--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID), "--dev", "/dev", "--proc", "/proc",
               "--tmpfs", "/tmp"]
    for link in SYSTEM_ROOTS:                # /bin -> usr/bin where /usr is merged: the loader's path must exist
        if os.path.islink(link):
            command += ["--symlink", os.readlink(link), link]
    roots = readable_roots(files)
    for p in roots:
        command += ["--ro-bind", str(p), str(p)]
    for h in covered(hidden) if cover is None else cover:
        if any(r == h or r in h.parents for r in roots):
            command += ["--tmpfs", str(h)]
    for w in writable:
        command += ["--bind", str(w), str(w)]
    return command + ["--chdir", str(REPO)]


def wall_rules(cover: list[Path], files: tuple[Path, ...], writable: tuple[Path, ...]) -> dict:
    """The worker's Landlock rules (:data:`WALL_ENV`): the folders and files it may read, those
    beneath them it may not (``cover``, :func:`covered`), and those it may write."""
    return {"read": [str(p) for p in readable_roots(files)] + ["/proc", "/sys", "/dev/urandom", "/dev/random"],
            "write": [str(p) for p in writable] + ["/dev/null"],
            "hidden": [str(p) for p in cover]}


def stated_reads(files: tuple[Path, ...] = ()) -> list[str]:
    """The allow-list as a record states it: the repository as ``<repo>``, the Python
    installation as ``<python>``, hidden repository folders prefixed ``-``."""
    python = python_roots()

    def named(p: Path) -> str:
        if p == REPO or REPO in p.parents:
            return "<repo>" + str(p)[len(str(REPO)):]
        for root in python:
            if p == root:
                return "<python>"
        return str(p)

    reads = sorted({named(p) for p in readable_roots(files)})
    return reads + [f"-{named(p)}" for p in hidden_in_repo()]


# --- Landlock, applied by the worker to itself ------------------------------------------------

_NR = {"x86_64": (444, 445, 446), "aarch64": (444, 445, 446)}      # create_ruleset, add_rule, restrict_self
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1
_SCOPE_ABSTRACT_UNIX_SOCKET, _SCOPE_SIGNAL = 1 << 0, 1 << 1


class _NetRuleset(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64), ("handled_access_net", ctypes.c_uint64),
                ("scoped", ctypes.c_uint64)]


def _restrict_network(abi: int) -> None:
    """A second Landlock layer: TCP bind and connect denied everywhere (ABI 4), and from ABI 6
    abstract Unix sockets and signals to processes outside the worker's domain."""
    numbers = _NR.get(platform.machine())
    if numbers is None:
        raise OSError(f"Landlock's system call numbers are not known on {platform.machine()}")
    libc = ctypes.CDLL(None, use_errno=True)
    attr = _NetRuleset(0, _NET_BIND_TCP | _NET_CONNECT_TCP,
                       (_SCOPE_ABSTRACT_UNIX_SOCKET | _SCOPE_SIGNAL) if abi >= 6 else 0)
    size = ctypes.sizeof(_NetRuleset) if abi >= 6 else 16
    fd = libc.syscall(numbers[0], ctypes.byref(attr), ctypes.c_size_t(size), ctypes.c_uint32(0))
    if fd < 0:
        raise OSError(ctypes.get_errno(), "landlock_create_ruleset (network) failed")
    try:
        if libc.syscall(numbers[2], ctypes.c_int(fd), ctypes.c_uint32(0)) != 0:
            raise OSError(ctypes.get_errno(), "landlock_restrict_self (network) failed")
    finally:
        os.close(fd)


def restrict_self(rules: dict) -> int:
    """Restrict this process (and what it starts) to ``rules`` (:func:`wall_rules`): read and
    execute beneath ``read``, everything beneath ``write``, nothing else of the file system; no
    TCP; the hidden repository folders, beneath an allowed root, stay unreadable because only
    the repository's other entries are allowed. Returns the Landlock ABI used."""
    from landlock import FSAccess, Ruleset

    abi = landlock_abi()
    if abi < LANDLOCK_MIN_ABI:
        raise OSError(f"Landlock ABI {abi} here, {LANDLOCK_MIN_ABI} needed")
    read = FSAccess.EXECUTE | FSAccess.READ_FILE | FSAccess.READ_DIR
    hidden = {Path(h) for h in rules.get("hidden", [])}
    ruleset = Ruleset()
    for p in map(Path, rules["read"]):
        if not os.path.exists(p):
            continue
        if p.is_dir() and any(p in h.parents for h in hidden):
            _allow_around(ruleset, p, hidden, read)
            continue
        ruleset.allow(str(p), rules=read if p.is_dir() else FSAccess.READ_FILE | FSAccess.EXECUTE)
    for p in map(Path, rules["write"]):
        if os.path.exists(p):
            ruleset.allow(str(p), rules=FSAccess.all() if p.is_dir() else FSAccess.all_file())
    ruleset.apply()
    _restrict_network(abi)
    return abi


def _allow_around(ruleset, root: Path, hidden: set[Path], rights) -> None:
    """Allow ``rights`` beneath ``root`` except beneath ``hidden``: each entry of ``root`` on the
    way to a hidden folder is allowed alone (its siblings whole), the hidden folder never (its
    files cannot be opened; Landlock's right to list a folder is inherited, so the names of
    its entries can be listed, as the import system needs of the repository's root)."""
    from landlock import FSAccess

    file_rights = FSAccess.READ_FILE | FSAccess.EXECUTE
    for entry in os.scandir(root):
        path = Path(entry.path)
        if path in hidden:
            continue
        if any(path in h.parents for h in hidden) and entry.is_dir(follow_symlinks=False):
            _allow_around(ruleset, path, hidden, rights)
        else:
            ruleset.allow(str(path), rules=rights if entry.is_dir() else file_rights)
    ruleset.allow(str(root), rules=FSAccess.READ_DIR)


def rules_from_env() -> dict | None:
    """The rules the harness gave this worker (``None``: none asked)."""
    text = os.environ.get(WALL_ENV)
    return json.loads(text) if text else None
