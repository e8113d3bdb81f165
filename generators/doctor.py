"""``python cli.py doctor``: what this install can do, and what each missing piece would enable.

Every check imports or looks; none downloads, builds or writes anything. A *required* piece
missing means the suite cannot run (reinstall with the README's command); an *optional* one
only turns a feature off, and the report says which.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from core.errors import UserError
from generators.bodies.anny_body import DEFAULT_CACHE
from generators.bodies.smplh_body import model_files

INSTALL = "make install (pip install --require-hashes -r requirements.lock, then pip install --no-deps -e .)"


@dataclass(frozen=True)
class Check:
    """One piece of the install: ``ok``, what was found (``detail``), what it enables, and
    whether the suite needs it."""

    name: str
    ok: bool
    detail: str
    enables: str
    required: bool = False


def _package(module: str, dist: str | None = None) -> tuple[bool, str]:
    """(importable, version or the import error) of ``module``, whose distribution is ``dist``."""
    try:
        importlib.import_module(module)
    except Exception as exc:                     # noqa: BLE001 - any import failure is the finding
        return False, f"{type(exc).__name__}: {exc}".splitlines()[0][:100]
    try:
        return True, importlib.metadata.version(dist or module)
    except importlib.metadata.PackageNotFoundError:
        return True, "installed"


REQUIRED = (  # (module, distribution, what the suite does with it)
    ("numpy", None, "arrays everywhere"), ("scipy", None, "rotations, EDT voxels, statistics"),
    ("torch", None, "body models, PoseFiLM, SkelShell"), ("anny", None, "the open body model"),
    ("warp", "warp-lang", "Anny's skinning"), ("igl", "libigl", "exact ground truth (AABB tree, winding number)"),
    ("trimesh", None, "meshes, the trimesh-gt reference"), ("embreex", None, "depth-camera ray casting"),
    ("pykdtree", None, "nearest neighbours (SkelShell, nearest-point)"), ("pyarrow", None, "manifest.parquet"),
    ("pandas", None, "the manifest as a DataFrame (Python API)"), ("jsonschema", None, "schemas of every record"),
    ("matplotlib", None, "show, plots, the leaderboard's pictures"), ("smplx", None, "SMPL-H from your model files"),
    ("fsspec", None, "writing datasets to URLs"), ("tqdm", None, "progress bars"),
)
OPTIONAL = (
    ("ompl", "ompl", "plan: RRT-Connect / RRT motion planning (pip install '.[robot]')"),
    ("onnxruntime", "onnxruntime", "export --format onnx and its parity check (pip install '.[robot]')"),
    ("onnx", "onnx", "export --format onnx (pip install '.[robot]')"),
    ("distributed", "distributed", "generate --executor dask, bench generate's Dask run (pip install '.[dist]')"),
    ("pytest", "pytest", "the test suite (pip install '.[dev]')"),
)


def _anny_cache() -> Check:
    cache = Path(os.environ.get("ANNY_CACHE_DIR") or DEFAULT_CACHE)
    built = cache.is_dir() and any(cache.iterdir())
    detail = f"{cache} ({'built' if built else 'not built yet'})"
    return Check("Anny model cache", built, detail, "fast Anny loads; the first use builds it (~790 MB, 50-115 s)")


def _gpu() -> Check:
    import torch

    if torch.cuda.is_available():
        return Check("CUDA GPU", True, f"{torch.cuda.get_device_name(0)} (torch {torch.__version__})",
                     "--device cuda for evaluate and train, CUDA-event timing")
    build = "CPU build" if torch.version.cuda is None else f"CUDA {torch.version.cuda} build, no GPU visible"
    return Check("CUDA GPU", False, f"none (torch {torch.__version__}, {build})",
                 "--device cuda for evaluate and train, CUDA-event timing; everything runs on the CPU without it")


def _licensed(variable: str, what: str, enables: str) -> Check:
    value = os.environ.get(variable)
    found = bool(value) and Path(value).is_dir()
    detail = f"{variable}={value}" + ("" if found else " (not a directory)") if value else f"{variable} not set"
    return Check(what, found, detail, enables)


def _smplh() -> Check:
    check = _licensed("HSDF_SMPLH_DIR", "SMPL-H model files", "--body smplh (or pass --smplh-dir)")
    if not check.ok:
        return check
    try:
        files = model_files(Path(os.environ["HSDF_SMPLH_DIR"]))
    except UserError as exc:
        return Check(check.name, False, str(exc), check.enables)
    return Check(check.name, True, f"{', '.join(sorted(files))} in {os.environ['HSDF_SMPLH_DIR']}", check.enables)


def _checkpoints() -> Check:
    root = Path(__file__).resolve().parents[1] / "baselines"
    found = sorted(p.stem for p in root.glob("*/weights/*.pt"))
    return Check("shipped checkpoints", bool(found), ", ".join(found) or "none found",
                 "posefilm* and skelshell* methods", required=True)


def _chromium() -> Check:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    return Check("Chromium", browser is not None, browser or "not on PATH",
                 "the leaderboard page's headless-browser test (apt install chromium)")


def run_checks() -> list[Check]:
    """Every check, required pieces first."""
    checks = []
    for module, dist, use in REQUIRED:
        ok, detail = _package(module, dist)
        checks.append(Check(module, ok, detail, use, required=True))
    checks.append(_checkpoints())
    for module, dist, use in OPTIONAL:
        ok, detail = _package(module, dist)
        checks.append(Check(module, ok, detail, use))
    checks += [_anny_cache(), _gpu(), _smplh(), _chromium()]
    checks.append(_licensed("HSDF_AMASS_DIR", "AMASS motion", "generate --dataset cmu|grab|humaneva|hdm05 "
                                                              "(or pass --amass-dir)"))
    checks.append(_licensed("HSDF_MOCAP_DIR", "raw mocap files", "generate --dataset cmu-mocap|hdm05-mocap "
                                                                 "(or pass --mocap-dir)"))
    return checks


def report(checks: list[Check]) -> str:
    """One line per check: ``ok`` / ``MISSING`` (required) / ``--`` (optional, off), its name,
    what was found, and in brackets what it enables."""
    width = max(len(c.name) for c in checks)
    lines = []
    for c in checks:
        mark = "ok" if c.ok else ("MISSING" if c.required else "--")
        lines.append(f"{mark:<8}{c.name:<{width + 2}}{c.detail}  [{c.enables}]")
    missing = [c.name for c in checks if c.required and not c.ok]
    lines.append(f"required pieces missing: {', '.join(missing)}; reinstall: {INSTALL}" if missing
                 else "everything required is installed; '--' lines are optional, each says what it would enable")
    return "\n".join(lines)
