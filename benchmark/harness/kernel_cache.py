"""The compiled kernels a walled worker starts with: a private copy of numba's cache of each
module its method declares (:attr:`baselines.base.SDFMethod.kernels`).

A worker sees the repository read-only, so numba could not keep what it compiles there and
would compile every kernel again (seconds to tens of seconds) at every start. The harness
therefore fills the worker's private ``NUMBA_CACHE_DIR`` before its first call:

- a module of the project (``generators.mesh_bvh``, ``baselines.skelshell.kernels``, ...) is
  compiled here first (its ``warm()``), and its cache beside it is copied;
- a plugin's module is never imported here: what an earlier worker of the same method compiled
  of it was kept (:func:`keep`) in a folder of that method's own under the user's cache
  (``~/.cache/humansdf-bench/kernels/<method>/``), which no other method's worker and never the
  harness loads, and is copied from there.

The copy is the worker's alone, so nothing it writes there reaches the harness or another method.
"""

from __future__ import annotations

import importlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from core.files import file_name

PROJECT_PACKAGES = frozenset({"baselines", "benchmark", "commands", "core", "dataset", "generators", "leaderboard",
                              "pictures", "runtime", "schemas"})
KEPT_BYTES = 64 << 20            # the most of a plugin's compiled kernels kept per module
NUMBA_SUFFIXES = (".nbi", ".nbc")
_STEM = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def is_project_module(name: str) -> bool:
    """Whether the module named ``name`` is the project's own code (not a plugin's)."""
    return name.split(".")[0] in PROJECT_PACKAGES


def kept_folder(owner: str) -> Path:
    """Where the compiled kernels of method ``owner``'s own (plugin) modules are kept between its workers."""
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return home / "humansdf-bench" / "kernels" / file_name(owner, "")


def _subpath(source: str) -> str:
    """numba's folder for the kernels of the module in file ``source`` inside ``NUMBA_CACHE_DIR``."""
    from numba.core.caching import UserProvidedCacheLocator

    return UserProvidedCacheLocator.get_suitable_cache_subpath(source)


def _compiled(folder: Path, stem: str) -> list[Path]:
    """numba's cache files of the module ``stem`` in ``folder``: ``<stem>.<function>-<line>.py311.nbi|nbc``."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob(f"{stem}.*") if p.suffix in NUMBA_SUFFIXES and p.is_file())


def project_files(name: str) -> tuple[str, list[Path]]:
    """``(source file, compiled cache files)`` of the project's module ``name``, compiled here first."""
    module = importlib.import_module(name)
    if hasattr(module, "warm"):
        module.warm()
    source = os.path.abspath(module.__file__)
    return source, _compiled(Path(source).parent / "__pycache__", Path(source).stem)


def seed(folder: Path, kernels: dict[str, str | None], owner: str) -> None:
    """Copy into a worker's private numba cache ``folder`` the compiled kernels of ``kernels``
    (module name -> its source file as the worker imported it; ignored for the project's own
    modules, whose file the harness knows) for method ``owner`` (see the module)."""
    for name, source in kernels.items():
        if is_project_module(name):
            source, files = project_files(name)
        elif source and _STEM.match(Path(source).stem):
            files = _compiled(kept_folder(owner) / _subpath(source), Path(source).stem)
        else:
            continue
        target = Path(folder) / _subpath(source)
        target.mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copy2(f, target / f.name)


def keep(folder: Path, kernels: dict[str, str | None], owner: str) -> None:
    """After a worker of method ``owner`` has closed: keep what it compiled of its own (plugin)
    modules in :func:`kept_folder`, for its next workers (at most :data:`KEPT_BYTES` a module;
    each file written atomically)."""
    for name, source in kernels.items():
        if is_project_module(name) or not source or not _STEM.match(Path(source).stem):
            continue
        files = _compiled(Path(folder) / _subpath(source), Path(source).stem)
        if not files or sum(f.stat().st_size for f in files) > KEPT_BYTES:
            continue
        target = kept_folder(owner) / _subpath(source)
        target.mkdir(parents=True, exist_ok=True)
        for f in files:
            fd, tmp = tempfile.mkstemp(dir=target, prefix=f".{f.name}.")
            os.close(fd)
            shutil.copyfile(f, tmp)
            os.replace(tmp, target / f.name)
