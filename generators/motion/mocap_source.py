"""Raw motion-capture datasets: ``cmu-mocap`` (CMU BVH or ASF/AMC) and ``hdm05-mocap`` (HDM05 ASF/AMC).

The user points ``--mocap-dir`` at their copy; the clips are the files found under it
(recursively), sorted by path. A trial present both as BVH and as ASF/AMC is taken once,
from the AMC (the original). An AMC's skeleton is the ASF beside it: ``<subject>.asf`` for
CMU (``01_01.amc`` -> ``01.asf``), ``HDM_<actor>.asf`` for HDM05. CMU's BVH conversion
starts with a T-pose frame that is not part of the take; it is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from core.errors import UserError
from generators.motion.asf_amc import read_amc, read_asf
from generators.motion.base import MotionSequence
from generators.motion.bvh import read_bvh
from generators.motion.mocap import clip_ids, to_motion
from generators.motion.mocap_clip import MocapFileError

MOCAP_LICENCES = {
    "cmu-mocap": "CMU Graphics Lab Motion Capture Database: free to use, not to resell. The data used in this "
                 "project was obtained from mocap.cs.cmu.edu. The database was created with funding from NSF "
                 "EIA-0196217.",
    "hdm05-mocap": "HDM05, CC BY-SA 3.0: M. Mueller, T. Roeder, M. Clausen, B. Eberhardt, B. Krueger, A. Weber, "
                   "Documentation Mocap Database HDM05, Technical report CG-2007-2, Universitaet Bonn, 2007.",
}
FORMATS = {"cmu-mocap": (".bvh", ".amc"), "hdm05-mocap": (".amc",)}


@dataclass(frozen=True)
class ClipFile:
    """One take: its motion file and, for AMC, the skeleton file it needs."""

    path: Path
    skeleton: Path | None

    @property
    def name(self) -> str:
        return self.path.name


def _skeleton_of(amc: Path, dataset: str) -> Path:
    stem = amc.stem
    name = f"HDM_{stem.split('_')[1]}.asf" if dataset == "hdm05-mocap" and stem.startswith("HDM_") \
        else f"{stem.split('_')[0]}.asf"
    return amc.with_name(name)


def clip_files(dataset: str, mocap_dir: Path) -> list[ClipFile]:
    """Every take under ``mocap_dir`` for ``dataset``, sorted by path (no file is read)."""
    root = Path(mocap_dir)
    if not root.is_dir():
        raise UserError(f"--mocap-dir {root} is not a directory; point it at your "
                        f"{'CMU BVH or ASF/AMC' if dataset == 'cmu-mocap' else 'HDM05 ASF/AMC'} files")
    found = sorted(p for p in root.rglob("*") if p.suffix.lower() in FORMATS[dataset] and p.is_file())
    by_take: dict[tuple[Path, str], Path] = {}
    for p in found:
        key = (p.parent, p.stem)
        if key not in by_take or p.suffix.lower() == ".amc":
            by_take[key] = p
    clips = [ClipFile(p, _skeleton_of(p, dataset) if p.suffix.lower() == ".amc" else None)
             for p in sorted(by_take.values())]
    if not clips:
        raise UserError(f"--mocap-dir {root} holds no {' or '.join(FORMATS[dataset])} files for {dataset}")
    return clips


def read_clip(clip: ClipFile, dataset: str) -> MotionSequence:
    """The take as a :class:`MotionSequence`; :class:`MocapFileError` names the file when it is bad."""
    try:
        if clip.skeleton is None:
            raw = read_bvh(clip.path, drop_first=True)
        else:
            if not clip.skeleton.exists():
                raise MocapFileError(f"{clip.path}: its skeleton {clip.skeleton.name} is not beside it")
            raw = read_amc(clip.path, read_asf(clip.skeleton))
        sequence_id, subject, label = clip_ids(clip.path)
        return to_motion(raw, sequence_id, subject, dataset, label)
    except MocapFileError as exc:
        message = str(exc)
        raise MocapFileError(message if str(clip.path) in message else f"{clip.path}: {message}") from None
