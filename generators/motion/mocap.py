"""Raw motion capture (BVH, ASF/AMC) to the SMPL-H motion contract of :mod:`generators.motion.base`.

Each SMPL-H body joint takes the global rotation of the source segment that starts at the
same joint, found by the segment names of the file's family (:data:`NAMINGS`: CMU's
MotionBuilder, 3dsMax and Daz BVH conversions, Acclaim ASF/AMC), mapped to the world frame and corrected for
the two skeletons' rest poses, so that the world direction of every *chord* of
:data:`REST_CHORDS` (a joint to the next mapped joint: upper arm, forearm, thigh, shin, the
three spine segments, the neck) is the performer's:

    G_smpl = W S G_src K,    W = R_x(+90 deg) (y up -> z up),    K t = r,    S G_src r = p

where ``t`` is the SMPL-H zero-pose direction of the chord (legs down and arms sideways: the
T-pose; spine and neck in the upright posture the body models rest in), ``r`` the source's
rest chord (the CMU skeleton stands with its legs 20 deg apart and its neck upright; CMU's
3dsMax conversion rests with its arms hanging down) and
``p`` its posed chord. ``S`` is the smallest rotation that closes the gap where a chord spans
more than one source segment (the neck: lower and upper neck); it is the identity elsewhere.
Other joints keep K = I (both skeletons rest upright, facing +z, left = +x); unmapped SMPL-H
joints (fingers) follow their parent. Local rotations are G_parent^T G.

The root: ``trans`` is the source pelvis (world, metres) minus its rest height above the
lowest rest joint, so a body model that adds its own rest pelvis (J0) stands on the floor
when the performer does; that rest height is the sequence's ``pelvis_height``, against which
a body of another size scales the displacements.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from generators.motion.base import MotionSequence
from generators.motion.mocap_clip import MocapClip, MocapFileError
from generators.motion.skeleton import JOINT_INDEX, NUM_JOINTS, SMPLH_JOINTS, SMPLH_PARENTS, align_directions

W = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # R_x(+90 deg)

@dataclass(frozen=True)
class SkeletonNaming:
    """How one family of files names its segments: SMPL-H body joint -> the source segment that
    starts at that joint. A joint left out (``spine2`` where the source has two spine segments,
    the feet where it has no toes) follows its parent rigidly; the chords of :data:`REST_CHORDS`
    then run to the next joint the naming maps."""

    name: str
    segments: dict[str, str]


def _sides(left: str, right: str, segments: dict[str, str]) -> dict[str, str]:
    """``{joint: segment}`` for both sides: ``left`` / ``right`` prefix the segment names."""
    return {f"{side}_{joint}": f"{prefix}{segment}" for side, prefix in (("left", left), ("right", right))
            for joint, segment in segments.items()}


# CMU's three public BVH conversions (cgspeed) and the Acclaim originals (CMU and HDM05).
NAMINGS = (
    SkeletonNaming("MotionBuilder", {
        "pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
        **_sides("Left", "Right", {"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "foot": "ToeBase",
                                   "collar": "Shoulder", "shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand"})}),
    SkeletonNaming("3dsMax", {
        "pelvis": "Hips", "spine1": "lowerback", "spine2": "Chest", "spine3": "Chest2", "neck": "lowerneck",
        "head": "Head",
        **_sides("Left", "Right", {"hip": "Hip", "knee": "Knee", "ankle": "Ankle", "foot": "Toe",
                                   "collar": "Collar", "shoulder": "Shoulder", "elbow": "Elbow", "wrist": "Wrist"})}),
    SkeletonNaming("Daz", {
        "pelvis": "hip", "spine1": "abdomen", "spine3": "chest", "neck": "neck", "head": "head",
        **_sides("l", "r", {"hip": "Thigh", "knee": "Shin", "ankle": "Foot",
                            "collar": "Collar", "shoulder": "Shldr", "elbow": "ForeArm", "wrist": "Hand"})}),
    SkeletonNaming("Acclaim", {
        "pelvis": "root", "spine1": "lowerback", "spine2": "upperback", "spine3": "thorax", "neck": "lowerneck",
        "head": "head",
        **_sides("l", "r", {"hip": "femur", "knee": "tibia", "ankle": "foot", "foot": "toes",
                            "collar": "clavicle", "shoulder": "humerus", "elbow": "radius", "wrist": "wrist"})}),
)

# SMPL-H zero-pose directions (canonical frame: y up, facing +z, left = +x) of the chords from a
# joint to the next mapped joint (None: along the joint's own segment). Limbs: the T-pose. Spine
# and neck: Anny's rest chords at its mean phenotype (spine05-spine03, spine03-spine02,
# spine02-neck01, neck01-head; other adult phenotypes are within 3 deg, the neck within 2 deg):
# the spine stands upright, the neck leans 19.5 deg forward.
REST_CHORDS: dict[str, tuple[str | None, tuple[float, float, float]]] = {
    "spine1": ("spine2", (0.0, 0.9886, -0.1504)), "spine2": ("spine3", (0.0, 0.9996, 0.0293)),
    "spine3": ("neck", (0.0, 0.9987, 0.0507)), "neck": ("head", (0.0, 0.9426, 0.3338)),
    **{f"{side}_{j}": (end, (0.0, -1.0, 0.0)) for side in ("left", "right")
       for j, end in (("hip", f"{side}_knee"), ("knee", f"{side}_ankle"))},
    **{f"{side}_{j}": (end, (x, 0.0, 0.0)) for side, x in (("left", 1.0), ("right", -1.0))
       for j, end in (("shoulder", f"{side}_elbow"), ("elbow", f"{side}_wrist"), ("wrist", None))},
}
# Segments whose direction the retargeting preserves (start joint, end joint), for checks.
LIMBS = {"left_upper_arm": ("left_shoulder", "left_elbow"), "left_forearm": ("left_elbow", "left_wrist"),
         "right_upper_arm": ("right_shoulder", "right_elbow"), "right_forearm": ("right_elbow", "right_wrist"),
         "left_thigh": ("left_hip", "left_knee"), "left_shin": ("left_knee", "left_ankle"),
         "right_thigh": ("right_hip", "right_knee"), "right_shin": ("right_knee", "right_ankle"),
         "spine": ("pelvis", "neck"), "neck": ("neck", "head")}


def naming_of(clip: MocapClip) -> SkeletonNaming:
    """The naming (:data:`NAMINGS`) whose segments the clip has; an error names the closest one
    and what it lacks."""
    names = set(clip.names)
    for naming in NAMINGS:
        if set(naming.segments.values()) <= names:
            return naming
    closest = min(NAMINGS, key=lambda n: len(set(n.segments.values()) - names))
    missing = sorted(set(closest.segments.values()) - names)
    raise MocapFileError(f"skeleton matches none of the namings {', '.join(n.name for n in NAMINGS)}: closest is "
                         f"{closest.name}, which needs the segments {missing[:6]} (it has {', '.join(clip.names[:8])}...)")


def rest_chord(joint: str, mapped: set[str]) -> tuple[str | None, np.ndarray | None]:
    """The chord of ``joint`` (:data:`REST_CHORDS`) where only the joints ``mapped`` exist: its end
    joint (``None``: the joint's own segment) and SMPL-H zero-pose direction (``None``: no chord;
    not normalised: :func:`align_directions` takes any length). A chord whose end is not mapped
    runs on to the next mapped joint, its direction the sum of the unit chords it spans (the
    spine chords are within 10 deg of each other)."""
    if joint not in REST_CHORDS:
        return None, None
    end, direction = REST_CHORDS[joint]
    total = np.array(direction)
    while end is not None and end not in mapped:
        end, more = REST_CHORDS[end]
        total = total + more
    return end, total


def rest_positions(clip: MocapClip) -> np.ndarray:
    """``(J, 3)`` segment starts in the rest pose, relative to the root (source frame, metres):
    frame 0's skeleton with every rotation undone."""
    p = np.zeros((len(clip.names), 3))
    for j, parent in enumerate(clip.parents):
        if parent >= 0:
            bone = clip.rotations[0, parent].T @ (clip.positions[0, j] - clip.positions[0, parent])
            p[j] = p[parent] + bone
    return p


def global_rotations_from(clip: MocapClip) -> np.ndarray:
    """``(T, 52, 3, 3)`` SMPL-H global rotations (world, z up) that pose the clip's skeleton."""
    table = naming_of(clip).segments
    segment_of = {JOINT_INDEX[joint]: clip.index(name) for joint, name in table.items()}
    rest = rest_positions(clip)
    out = np.empty((clip.num_frames, NUM_JOINTS, 3, 3))
    for j, parent in enumerate(SMPLH_PARENTS):
        if j not in segment_of:
            out[:, j] = out[:, parent]
            continue
        segment, g = segment_of[j], clip.rotations[:, segment_of[j]]
        end, direction = rest_chord(SMPLH_JOINTS[j], set(table))
        chord = clip.rest_directions[segment] if end is None else rest[segment_of[JOINT_INDEX[end]]] - rest[segment]
        if direction is not None and np.linalg.norm(chord) > 1e-9:
            chord = chord / np.linalg.norm(chord)
            if end is not None:
                posed = clip.positions[:, segment_of[JOINT_INDEX[end]]] - clip.positions[:, segment]
                g = align_directions(g @ chord, posed) @ g
            g = g @ align_directions(direction[None], chord[None])[0]
        out[:, j] = W @ g
    return out


def to_motion(clip: MocapClip, sequence_id: str, subject_id: str, source: str, label: str) -> MotionSequence:
    """The clip as a :class:`MotionSequence` (poses relative to the SMPL-H parents, trans)."""
    g = global_rotations_from(clip)
    local = np.empty_like(g)
    local[:, 0] = g[:, 0]
    for j, parent in enumerate(SMPLH_PARENTS[1:], start=1):
        local[:, j] = np.swapaxes(g[:, parent], 1, 2) @ g[:, j]
    poses = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(clip.num_frames, NUM_JOINTS, 3)
    rest = rest_positions(clip)
    root = clip.index(naming_of(clip).segments["pelvis"])
    height = rest[root, 1] - rest[:, 1].min()
    trans = clip.positions[:, root] @ W.T - np.array([0.0, 0.0, height])
    return MotionSequence(sequence_id, subject_id, source, label, float(clip.fps), poses, trans,
                          pelvis_height=float(height))


def limb_directions(points: np.ndarray) -> dict[str, np.ndarray]:
    """Unit directions ``(T, 3)`` of :data:`LIMBS` from SMPL-H-ordered joint positions ``(T, >=22, 3)``."""
    out = {}
    for name, (a, b) in LIMBS.items():
        d = points[:, JOINT_INDEX[b]] - points[:, JOINT_INDEX[a]]
        out[name] = d / np.linalg.norm(d, axis=1, keepdims=True)
    return out


def source_joint_positions(clip: MocapClip) -> np.ndarray:
    """``(T, 22, 3)`` world (z up) positions of the SMPL-H body joints on the source skeleton (a
    joint its naming leaves out sits on its parent)."""
    table = naming_of(clip).segments
    out = np.zeros((clip.num_frames, 22, 3))
    for j, joint in enumerate(SMPLH_JOINTS[:22]):
        out[:, j] = clip.positions[:, clip.index(table[joint])] @ W.T if joint in table else out[:, SMPLH_PARENTS[j]]
    return out


_HDM05 = re.compile(r"HDM_(?P<actor>[a-z]+)_(?P<take>[\w-]+?)(?:_(?P<fps>\d+))?$")


def clip_ids(path: Path) -> tuple[str, str, str]:
    """(sequence id, subject id, label) from a CMU (``01_01``) or HDM05 (``HDM_dg_06-03_03_120``) file name."""
    stem = Path(path).stem
    m = _HDM05.match(stem)
    if m:
        return stem, f"hdm05-{m['actor']}", m["take"].split("_")[0]
    subject = stem.split("_")[0]
    return stem, f"cmu-{subject}", "cmu"
