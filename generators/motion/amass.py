"""AMASS motion (SMPL+H G release) as a motion source: ``cmu``, ``grab``, ``humaneva``, ``hdm05``.

The user points ``--amass-dir`` (or ``HSDF_AMASS_DIR``) at their AMASS download, with the
subsets in the folders AMASS ships (``CMU/<subject>/<trial>_poses.npz``, ``HDM05/<actor>/...``).
AMASS poses are already the motion contract (:mod:`generators.motion.base`): ``poses``
(T, 156) = root 3 + body 63 + hands 90 axis-angle, ``trans`` (T, 3), z up.

Quirks of the real files: ``gender`` stored as str or bytes, ``mocap_framerate`` like
120.00004577636719, extra keys (``dmpls``, ``marker_data``, ``markers``, ``labels``),
per-subject ``shape.npz`` files that hold betas only (not motions: ignored), and clips
shorter than the frames asked (all their frames are taken).

The performer's standing pelvis height (which a body of another size scales ``trans`` by) is
estimated from the motion alone, with no body model: the 95th percentile over the clip of the
pelvis height ``trans_z + J0_z`` above AMASS's floor z = 0, J0 being SMPL-H's neutral rest
pelvis. It is low for a clip in which the performer never stands up.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from core.errors import UserError
from generators.motion.base import MotionSequence
from generators.motion.mocap_clip import MocapFileError
from generators.motion.skeleton import NUM_JOINTS

SMPLH_NEUTRAL_J0_Z = 0.028   # metres: world z of SMPL-H's neutral rest pelvis offset (docs/ARCHITECTURE.md, motion conventions)
SUBSETS = {"cmu": "CMU", "grab": "GRAB", "humaneva": "HumanEva", "hdm05": "HDM05"}
LICENCE = ("AMASS (non-commercial research licence, amass.is.tue.mpg.de; cite Mahmood et al., ICCV 2019) "
           "and the licence of its {subset} subset; no AMASS file is redistributed")


def subset_dir(dataset: str, amass_dir: Path) -> Path:
    """The folder of ``dataset``'s subset in the user's AMASS download, or a clear error."""
    root = Path(amass_dir)
    if not root.is_dir():
        raise UserError(f"--amass-dir {root} is not a directory; point it at your AMASS download "
                        "(the folder holding CMU/, GRAB/, HumanEva/, HDM05/)")
    folder = root / SUBSETS[dataset]
    if not folder.is_dir():
        present = sorted(p.name for p in root.iterdir() if p.is_dir())
        raise UserError(f"{root} has no {SUBSETS[dataset]}/ folder for --dataset {dataset} "
                        f"(it has: {', '.join(present) or 'nothing'}); download that AMASS subset (SMPL+H G) there")
    return folder


def amass_files(dataset: str, amass_dir: Path) -> list[Path]:
    """Every motion file of the subset, sorted by path (``shape.npz`` files are not motions)."""
    folder = subset_dir(dataset, amass_dir)
    files = sorted(p for p in folder.rglob("*.npz") if p.name != "shape.npz")
    if not files:
        raise UserError(f"{folder} holds no AMASS motion files (*_poses.npz)")
    return files


def _text(value: np.ndarray) -> str:
    item = value.item() if isinstance(value, np.ndarray) else value
    return item.decode("latin-1") if isinstance(item, bytes) else str(item)


def read_amass(path: Path, dataset: str, root: Path) -> MotionSequence:
    """One AMASS file as a :class:`MotionSequence` (ids from its path under the subset folder)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if "poses" not in z or "trans" not in z:
                raise MocapFileError(f"{path}: not an AMASS motion (keys {', '.join(sorted(z.files))}; "
                                     "needs poses and trans)")
            poses, trans = np.asarray(z["poses"], np.float64), np.asarray(z["trans"], np.float64)
            fps = float(z["mocap_framerate"]) if "mocap_framerate" in z else float("nan")
            gender = _text(z["gender"]) if "gender" in z else "neutral"
            betas = np.asarray(z["betas"], np.float64).ravel() if "betas" in z else None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise MocapFileError(f"{path}: unreadable npz ({type(exc).__name__}: {exc})") from None
    if poses.ndim != 2 or poses.shape[1] < 3 * NUM_JOINTS or trans.shape != (len(poses), 3) or len(poses) == 0:
        raise MocapFileError(f"{path}: poses {poses.shape} / trans {trans.shape}; expected (T, 156) and (T, 3)")
    if not (fps > 0):
        raise MocapFileError(f"{path}: no usable mocap_framerate")
    relative = path.relative_to(root).with_suffix("")
    subject = relative.parts[0] if len(relative.parts) > 1 else "unknown"
    label = relative.name.removesuffix("_poses")
    try:
        return MotionSequence(sequence_id=f"{dataset}-{'-'.join(relative.parts)}", subject_id=f"{dataset}-{subject}",
                              source=f"amass-{dataset}", label=label, fps=round(fps, 3),
                              poses=poses[:, :3 * NUM_JOINTS].reshape(len(poses), NUM_JOINTS, 3), trans=trans,
                              gender=gender.strip().lower(), betas=betas,
                              pelvis_height=float(np.percentile(trans[:, 2], 95)) + SMPLH_NEUTRAL_J0_Z)
    except ValueError as exc:
        raise MocapFileError(f"{path}: {exc}") from None
