"""Acclaim ASF (skeleton) and AMC (motion) reader: the CMU and HDM05 originals.

ASF: ``:units`` (``length`` scales lengths: metres = value x 0.0254 / length; ``angle deg``
or ``rad``), ``:root`` (``order`` of the root's channels, ``axis``, ``position``,
``orientation``), ``:bonedata`` (per bone: ``direction``, ``length``, ``axis ax ay az XYZ``,
``dof``), ``:hierarchy``. AMC: a frame number, then one line per bone with one value per
dof (``:FULLY-SPECIFIED``, ``:DEGREES``). No frame rate is stored (CMU and HDM05: 120 fps).

Forward kinematics (docs/ARCHITECTURE.md, motion conventions; checked against the CMU BVH conversion): C = Rz Ry Rx of
the bone's axis, M = Rz Ry Rx of its dof values, G_j = G_parent C M C^T, the root's G the
rotation of its channels; a bone starts at its parent's end and ends at start + G_j
direction length. Text is latin-1 (an HDM05 header has a 'u-umlaut'), CRLF or LF, ``#`` comments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from generators.motion.mocap_clip import MocapClip, MocapFileError, euler_matrices

_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")


@dataclass
class _Bone:
    name: str
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dofs: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Skeleton:
    """An ASF skeleton: bones in parent-first order (the root first), lengths in metres."""

    names: tuple[str, ...]
    parents: np.ndarray
    directions: np.ndarray      # (J, 3) unit, rest pose
    lengths: np.ndarray         # (J,) metres
    axes: np.ndarray            # (J, 3, 3) C of each bone
    dofs: tuple[tuple[str, ...], ...]
    root_order: tuple[str, ...]
    degrees: bool
    metres_per_unit: float


def _lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise MocapFileError(f"{path}: cannot be read ({exc.strerror})") from None
    return [line.split("#", 1)[0].strip() for line in text.splitlines()]


def _floats(words: list[str], path: Path, what: str) -> np.ndarray:
    try:
        return np.array([float(w) for w in words])
    except ValueError:
        raise MocapFileError(f"{path}: bad number in {what}: {' '.join(words)}") from None


def read_asf(path: Path) -> Skeleton:
    """Read an ASF skeleton."""
    path = Path(path)
    lines = _lines(path)
    section, bones, current = "", {"root": _Bone("root")}, None
    length_scale, degrees, root_order, hierarchy = 1.0, True, ["TX", "TY", "TZ", "RX", "RY", "RZ"], []
    for line in lines:
        if not line:
            continue
        words = line.split()
        if words[0].startswith(":"):
            section = words[0][1:]
            continue
        if section == "units":
            if words[0] == "length":
                length_scale = float(words[1])
            elif words[0] == "angle":
                degrees = words[1].lower().startswith("deg")
        elif section == "root":
            if words[0] == "order":
                root_order = [w.upper() for w in words[1:]]
        elif section == "bonedata":
            if words[0] == "begin":
                current = None
            elif words[0] == "name":
                current = _Bone(words[1])
                bones[current.name] = current
            elif current is None:       # "id" and "end" lines
                continue
            elif words[0] == "direction":
                current.direction = _floats(words[1:4], path, f"bone {current.name}")
            elif words[0] == "length":
                current.length = float(_floats(words[1:2], path, f"bone {current.name}")[0])
            elif words[0] == "axis":
                current.axis = _floats(words[1:4], path, f"bone {current.name}")
                if len(words) > 4 and words[4].upper() != "XYZ":
                    raise MocapFileError(f"{path}: bone {current.name} axis order {words[4]} is not supported (XYZ)")
            elif words[0] == "dof":
                current.dofs = [w.lower() for w in words[1:]]
                bad = [d for d in current.dofs if d not in _DOFS]
                if bad:
                    raise MocapFileError(f"{path}: bone {current.name} has unknown dofs {bad}")
        elif section == "hierarchy" and words[0] not in ("begin", "end"):
            hierarchy.append(words)
    if len(bones) < 2 or not hierarchy:
        raise MocapFileError(f"{path}: no bones or no hierarchy (not an ASF file, or truncated)")
    parent_of: dict[str, str] = {}
    for words in hierarchy:
        for child in words[1:]:
            if words[0] not in bones or child not in bones:
                raise MocapFileError(f"{path}: hierarchy names an unknown bone ({words[0]} -> {child})")
            parent_of[child] = words[0]
    order = ["root"]
    for name in order:                      # breadth first: parents before children
        order += [c for words in hierarchy if words[0] == name for c in words[1:]]
    index = {n: i for i, n in enumerate(order)}
    unit = 0.0254 / length_scale
    directions = np.array([bones[n].direction for n in order], dtype=np.float64)
    norms = np.linalg.norm(directions, axis=1, keepdims=True)
    directions = np.divide(directions, norms, out=np.zeros_like(directions), where=norms > 0)
    axes = euler_matrices(np.array([bones[n].axis[::-1] for n in order]) * (1 if degrees else 180 / np.pi), "zyx")
    return Skeleton(names=tuple(order), parents=np.array([index[parent_of[n]] if n != "root" else -1 for n in order]),
                    directions=directions, lengths=np.array([bones[n].length for n in order]) * unit, axes=axes,
                    dofs=tuple(tuple(bones[n].dofs) for n in order), root_order=tuple(root_order),
                    degrees=degrees, metres_per_unit=unit)


def read_amc(path: Path, skeleton: Skeleton, fps: float = 120.0) -> MocapClip:
    """Read an AMC motion of ``skeleton``."""
    path = Path(path)
    frames: list[dict[str, list[str]]] = []
    for line in _lines(path):
        if not line or line.startswith(":"):
            continue
        words = line.split()
        if len(words) == 1 and words[0].isdigit():
            frames.append({})
        elif frames:
            frames[-1][words[0]] = words[1:]
    if not frames:
        raise MocapFileError(f"{path}: no frames (not an AMC file, or truncated)")
    known = set(skeleton.names)
    unknown = sorted({name for f in frames for name in f} - known)
    if unknown:
        raise MocapFileError(f"{path}: bones {unknown[:5]} are not in the skeleton ({len(skeleton.names)} bones)")
    channels = {n: (skeleton.root_order if n == "root" else skeleton.dofs[i]) for i, n in enumerate(skeleton.names)}
    values = {}
    for n, chans in channels.items():
        if not chans:
            continue
        rows = [f.get(n) for f in frames]
        if any(r is None or len(r) != len(chans) for r in rows):
            bad = next(k for k, r in enumerate(rows) if r is None or len(r) != len(chans))
            raise MocapFileError(f"{path}: frame {bad + 1} lacks the {len(chans)} values of bone {n} (truncated?)")
        values[n] = _floats([w for r in rows for w in r], path, f"bone {n}").reshape(len(frames), len(chans))
    scale = 1.0 if skeleton.degrees else 180 / np.pi
    count, bones = len(frames), len(skeleton.names)
    rotations = np.empty((count, bones, 3, 3))
    positions = np.empty((count, bones, 3))
    ends = np.empty((count, bones, 3))
    for j, name in enumerate(skeleton.names):
        chans = [c.lower() for c in channels[name]]
        v = values.get(name, np.zeros((count, 0)))
        rot = [k for k, c in enumerate(chans) if c.startswith("r")]
        # M = Rz Ry Rx whatever order the dofs are listed in (docs/ARCHITECTURE.md, motion conventions)
        angles = np.zeros((count, 3))
        for k in rot:
            angles[:, "xyz".index(chans[k][1])] = v[:, k] * scale
        m = euler_matrices(angles[:, ::-1], "zyx")
        c = skeleton.axes[j]
        if skeleton.parents[j] < 0:
            rotations[:, j] = c @ m @ c.T
            start = np.zeros((count, 3))
            for k, ch in enumerate(chans):
                if ch.startswith("t"):
                    start[:, "xyz".index(ch[1])] = v[:, k] * skeleton.metres_per_unit
        else:
            rotations[:, j] = rotations[:, skeleton.parents[j]] @ c @ m @ c.T
            start = ends[:, skeleton.parents[j]]
        positions[:, j] = start
        ends[:, j] = start + rotations[:, j] @ (skeleton.directions[j] * skeleton.lengths[j])
    return MocapClip(names=skeleton.names, parents=skeleton.parents, rest_directions=skeleton.directions,
                     rotations=rotations, positions=positions, fps=fps)
