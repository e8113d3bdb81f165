"""CMU's other BVH conversions, written by tests from the real MotionBuilder-named take in
tests/data/mocap/cmu (no file of those conversions is shipped).

:func:`write_conversion` re-expresses a clip under another skeleton: the segment names and
hierarchy of the 3dsMax conversion (``LHipJoint``/``LeftHip``..., ``lowerback``, ``Chest``,
``Chest2``, ``lowerneck``, arms that rest hanging down, ``Zrotation Xrotation Yrotation``
arms) or of the Daz one (``hip``, ``abdomen``, ``chest``, ``lButtock``/``lThigh``..., two spine
segments, no toes, centimetres). Every segment keeps the world rotation of the source segment
it stands for, times a fixed rest correction where its rest direction differs (the hanging
arms), so a reader that gets the conversions right finds the same limb rotations in all three.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from generators.motion.mocap import rest_positions
from generators.motion.mocap_clip import MocapClip
from generators.motion.skeleton import align_directions


@dataclass(frozen=True)
class Segment:
    name: str
    parent: str | None
    source: str            # the MotionBuilder segment it stands for
    order: str = "ZYX"     # rotation channel order, as written


def _chain(names: list[str], sources: list[str], parent: str, order: str = "ZYX") -> list[Segment]:
    out = []
    for name, source in zip(names, sources):
        out.append(Segment(name, parent, source, order))
        parent = name
    return out


def _max_side(side: str, s: str) -> list[Segment]:
    leg = _chain([f"{s}HipJoint", f"{side}Hip", f"{side}Knee", f"{side}Ankle", f"{side}Toe"],
                 [f"{s}HipJoint", f"{side}UpLeg", f"{side}Leg", f"{side}Foot", f"{side}ToeBase"], "Hips")
    arm = _chain([f"{side}Collar"], [f"{side}Shoulder"], "Chest2") + \
        _chain([f"{side}Shoulder", f"{side}Elbow", f"{side}Wrist"], [f"{side}Arm", f"{side}ForeArm", f"{side}Hand"],
               f"{side}Collar", "ZXY")
    return leg + arm


MAX3DS = [Segment("Hips", None, "Hips")] + _chain(["lowerback", "Chest", "Chest2", "lowerneck", "Neck", "Head"],
                                                   ["LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head"], "Hips") \
    + _max_side("Left", "L") + _max_side("Right", "R")
DAZ = [Segment("hip", None, "Hips", "ZXY")] + _chain(["abdomen", "chest", "neck", "head"],
                                                     ["LowerBack", "Spine1", "Neck1", "Head"], "hip", "ZXY") + [
    seg for side, s in (("Left", "l"), ("Right", "r")) for seg in
    _chain([f"{s}Buttock", f"{s}Thigh", f"{s}Shin", f"{s}Foot"],
           [f"{side[0]}HipJoint", f"{side}UpLeg", f"{side}Leg", f"{side}Foot"], "hip", "ZXY")
    + _chain([f"{s}Collar", f"{s}Shldr", f"{s}ForeArm", f"{s}Hand"],
             [f"{side}Shoulder", f"{side}Arm", f"{side}ForeArm", f"{side}Hand"], "chest", "ZXY")]
# 3dsMax's arms rest hanging down: each of these segments turns by the rotation that takes the
# upper arm's rest direction down.
HANGING = {f"{side}{joint}": f"{side}Arm" for side in ("Left", "Right") for joint in ("Shoulder", "Elbow", "Wrist")}


def write_conversion(clip: MocapClip, skeleton: list[Segment], path: Path, metres_per_unit: float,
                     hanging: dict[str, str] | None = None) -> Path:
    """``clip`` (MotionBuilder-named, metres) as a BVH of ``skeleton`` in ``metres_per_unit``;
    each segment of ``hanging`` rests turned by the rotation that takes the rest direction of
    the source segment named beside it down (-y)."""
    hanging = hanging or {}
    src = {name: i for i, name in enumerate(clip.names)}
    rest = rest_positions(clip)
    by_name = {seg.name: seg for seg in skeleton}
    down = np.array([[0.0, -1.0, 0.0]])
    correction = {seg.name: align_directions(down, clip.rest_directions[src[hanging[seg.name]]][None])[0]
                  if seg.name in hanging else np.eye(3) for seg in skeleton}
    world = {seg.name: clip.rotations[:, src[seg.source]] @ correction[seg.name] for seg in skeleton}

    def offset(seg: Segment) -> np.ndarray:
        if seg.parent is None:
            return np.zeros(3)
        parent = by_name[seg.parent]
        return correction[parent.name].T @ (rest[src[seg.source]] - rest[src[parent.source]]) / metres_per_unit

    children: dict[str | None, list[Segment]] = {}
    for seg in skeleton:
        children.setdefault(seg.parent, []).append(seg)
    lines, columns = ["HIERARCHY"], []

    def emit(seg: Segment, depth: int) -> None:
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if seg.parent is None else 'JOINT'} {seg.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(f'{v:.6f}' for v in offset(seg))}")
        rotation = " ".join(f"{axis.upper()}rotation" for axis in seg.order.lower())
        lines.append(f"{pad}\tCHANNELS {'6 Xposition Yposition Zposition ' if seg.parent is None else '3 '}{rotation}")
        parent_world = world[seg.parent] if seg.parent else np.tile(np.eye(3), (clip.num_frames, 1, 1))
        local = np.swapaxes(parent_world, 1, 2) @ world[seg.name]
        if seg.parent is None:
            columns.append(clip.positions[:, src[seg.source]] / metres_per_unit)
        columns.append(Rotation.from_matrix(local).as_euler(seg.order.upper(), degrees=True))
        for child in children.get(seg.name, []):
            emit(child, depth + 1)
        if seg.name not in children:
            tip = correction[seg.name].T @ clip.rest_directions[src[seg.source]] * 0.05 / metres_per_unit
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {' '.join(f'{v:.6f}' for v in tip)}",
                          f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    emit(children[None][0], 0)
    motion = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {clip.num_frames}", f"Frame Time: {1.0 / clip.fps:.7f}"]
    lines += [" ".join(f"{v:.5f}" for v in row) for row in motion]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
