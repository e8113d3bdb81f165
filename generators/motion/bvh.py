"""BVH reader (CMU's MotionBuilder, 3dsMax and Daz conversions, and any other BVH).

Channel orders are read from the file; the rotation of a joint is the product of its
rotation channels in the order listed (``Zrotation Yrotation Xrotation`` -> Rz Ry Rx), its
global rotation G_j = G_parent R_j, and it starts at p_parent + G_parent offset_j.
CRLF or LF line endings, tabs or spaces. The CMU conversion's first frame is a T-pose that
is not part of the take: ``drop_first`` removes it.

A BVH file does not say its length unit, and the conversions differ (CMU's MotionBuilder and
3dsMax files keep the Acclaim unit of 0.45 in, the Daz files are in centimetres). Unless told,
the reader takes the unit of :data:`LENGTH_UNITS` that makes the rest skeleton's height (the
spread of its joints and end sites along y) closest to an adult's 1.7 m: the units are at
least 2.2x apart, so any stature from 1.1 m to 2.6 m picks the right one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generators.motion.mocap_clip import METRES_PER_UNIT, MocapClip, MocapFileError, euler_matrices

_AXES = {"Xrotation": "x", "Yrotation": "y", "Zrotation": "z"}
LENGTH_UNITS = {"acclaim (0.45 in)": METRES_PER_UNIT, "inch": 0.0254, "cm": 0.01, "mm": 0.001, "m": 1.0}
STATURE_M = 1.7
_POSITIONS = ("Xposition", "Yposition", "Zposition")


class _Tokens:
    def __init__(self, words: list[str], path: Path) -> None:
        self.words, self.i, self.path = words, 0, path

    def next(self, expected: str | None = None) -> str:
        if self.i >= len(self.words):
            raise MocapFileError(f"{self.path}: ends inside the hierarchy (truncated?)")
        word = self.words[self.i]
        self.i += 1
        if expected is not None and word != expected:
            raise MocapFileError(f"{self.path}: expected {expected!r}, found {word!r}")
        return word

    def floats(self, n: int) -> list[float]:
        try:
            return [float(self.next()) for _ in range(n)]
        except ValueError as exc:
            raise MocapFileError(f"{self.path}: bad number in the hierarchy ({exc})") from None


def _rest_direction(joint: int, kids: dict[int, list[tuple[int | None, list[float]]]]) -> np.ndarray:
    """Unit direction from ``joint`` to its first child or end site (file order) that lies
    elsewhere, breadth-first through children of no length (CMU's hands start a finger base
    where they start); zero if none does. ``kids[j]``: (child joint, or ``None`` for an end
    site, its offset) in file order."""
    queue = [(child, np.asarray(offset, float)) for child, offset in kids.get(joint, [])]
    while queue:
        child, relative = queue.pop(0)
        norm = np.linalg.norm(relative)
        if norm > 0:
            return relative / norm
        if child is not None:
            queue += [(c, relative + offset) for c, offset in kids.get(child, [])]
    return np.zeros(3)


def length_unit(rest_height: float) -> float:
    """Metres per file unit: the :data:`LENGTH_UNITS` entry that puts a rest skeleton
    ``rest_height`` units tall closest (in ratio) to :data:`STATURE_M`."""
    if not rest_height > 0:
        raise MocapFileError("the skeleton has no height at rest (every offset is zero along y)")
    return min(LENGTH_UNITS.values(), key=lambda unit: abs(np.log(rest_height * unit / STATURE_M)))


def read_bvh(path: Path, drop_first: bool = False, units: float | None = None) -> MocapClip:
    """Read ``path``; lengths times ``units`` are metres (``None``: inferred by :func:`length_unit`).
    End sites give the rest direction of their joint (:func:`_rest_direction`) and are not
    segments themselves."""
    path = Path(path)
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise MocapFileError(f"{path}: cannot be read ({exc.strerror})") from None
    head, sep, motion = text.partition("MOTION")
    if not sep:
        raise MocapFileError(f"{path}: no MOTION section (not a BVH file, or truncated)")
    tokens = _Tokens(head.split(), path)
    tokens.next("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    kids: dict[int, list[tuple[int | None, list[float]]]] = {}   # (child joint or None for an end site, offset)

    def joint(parent: int) -> None:
        index = len(names)
        names.append(tokens.next())
        parents.append(parent)
        tokens.next("{")
        tokens.next("OFFSET")
        offsets.append(tokens.floats(3))
        tokens.next("CHANNELS")
        try:
            count = int(tokens.next())
        except ValueError:
            raise MocapFileError(f"{path}: bad channel count for joint {names[-1]}") from None
        chans = [tokens.next() for _ in range(count)]
        unknown = [c for c in chans if c not in _AXES and c not in _POSITIONS]
        if unknown:
            raise MocapFileError(f"{path}: joint {names[-1]} has unknown channels {unknown}")
        channels.append(chans)
        while True:
            word = tokens.next()
            if word == "}":
                return
            if word == "JOINT":
                child = len(names)
                joint(index)
                kids.setdefault(index, []).append((child, offsets[child]))
            elif word == "End":
                tokens.next("Site")
                tokens.next("{")
                tokens.next("OFFSET")
                kids.setdefault(index, []).append((None, tokens.floats(3)))
                tokens.next("}")
            else:
                raise MocapFileError(f"{path}: unexpected {word!r} in joint {names[index]}")

    tokens.next("ROOT")
    joint(-1)
    lines = motion.split()
    try:
        if lines[0] != "Frames:" or lines[2:4] != ["Frame", "Time:"]:
            raise ValueError("header")
        frames, frame_time = int(lines[1]), float(lines[4])
        values = np.array(lines[5:], dtype=np.float64)
    except (IndexError, ValueError):
        raise MocapFileError(f"{path}: bad MOTION header or values") from None
    width = sum(len(c) for c in channels)
    if frames < 1 or values.size != frames * width:
        raise MocapFileError(f"{path}: {values.size} motion values, expected {frames} frames x {width} channels "
                             "(truncated?)")
    values = values.reshape(frames, width)
    if drop_first:
        values = values[1:]
    if len(values) == 0 or frame_time <= 0:
        raise MocapFileError(f"{path}: no frames of motion (or a frame time of {frame_time})")
    if units is None:
        at_rest = np.zeros((len(names), 3))
        for j, p in enumerate(parents):
            at_rest[j] = offsets[j] if p < 0 else at_rest[p] + offsets[j]
        tips = np.array([at_rest[j] + off for j, items in kids.items() for c, off in items if c is None]).reshape(-1, 3)
        heights = np.concatenate([at_rest[:, 1], tips[:, 1]])
        units = length_unit(float(heights.max() - heights.min()))
    offsets_m = np.array(offsets) * units
    rest = np.array([_rest_direction(j, kids) for j in range(len(names))])
    rotations = np.empty((len(values), len(names), 3, 3))
    positions = np.empty((len(values), len(names), 3))
    column = 0
    for j, chans in enumerate(channels):
        block = values[:, column:column + len(chans)]
        column += len(chans)
        rot_cols = [k for k, c in enumerate(chans) if c in _AXES]
        local = euler_matrices(block[:, rot_cols], "".join(_AXES[chans[k]] for k in rot_cols))
        translation = np.zeros((len(values), 3))
        for k, c in enumerate(chans):
            if c in _POSITIONS:
                translation[:, _POSITIONS.index(c)] = block[:, k] * units
        p = parents[j]
        if p < 0:
            rotations[:, j] = local
            positions[:, j] = offsets_m[j] + translation
        else:
            rotations[:, j] = rotations[:, p] @ local
            positions[:, j] = positions[:, p] + rotations[:, p] @ offsets_m[j] + translation
    return MocapClip(names=tuple(names), parents=np.array(parents), rest_directions=rest, rotations=rotations,
                     positions=positions, fps=1.0 / frame_time)
