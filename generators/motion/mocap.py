"""Raw motion capture (BVH, ASF/AMC) to the SMPL-H motion contract of :mod:`generators.motion.base`.

Each SMPL-H body joint takes the global rotation of the source segment that starts at the
same joint (:data:`CMU_BVH`, :data:`ACCLAIM`), mapped to the world frame and corrected for
the two skeletons' rest poses, so that the world direction of every *chord* of
:data:`REST_CHORDS` (a joint to the next mapped joint: upper arm, forearm, thigh, shin, the
three spine segments, the neck) is the performer's:

    G_smpl = W S G_src K,    W = R_x(+90 deg) (y up -> z up),    K t = r,    S G_src r = p

where ``t`` is the SMPL-H zero-pose direction of the chord (legs down and arms sideways: the
T-pose; spine and neck in the upright posture the body models rest in), ``r`` the source's
rest chord (the CMU skeleton stands with its legs 20 deg apart and its neck upright) and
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
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from generators.motion.base import MotionSequence
from generators.motion.mocap_clip import MocapClip, MocapFileError
from generators.motion.skeleton import JOINT_INDEX, NUM_JOINTS, SMPLH_JOINTS, SMPLH_PARENTS, align_directions

W = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # R_x(+90 deg)

# SMPL-H joint -> the source segment starting there. CMU's BVH conversion ("MotionBuilder-friendly").
CMU_BVH = {
    "pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
    **{f"{side}_{joint}": f"{Side}{segment}" for side, Side in (("left", "Left"), ("right", "Right"))
       for joint, segment in (("hip", "UpLeg"), ("knee", "Leg"), ("ankle", "Foot"), ("foot", "ToeBase"),
                              ("collar", "Shoulder"), ("shoulder", "Arm"), ("elbow", "ForeArm"), ("wrist", "Hand"))},
}
# Acclaim ASF/AMC names (CMU and HDM05 originals).
ACCLAIM = {
    "pelvis": "root", "spine1": "lowerback", "spine2": "upperback", "spine3": "thorax", "neck": "lowerneck",
    "head": "head",
    **{f"{side}_{joint}": f"{s}{segment}" for side, s in (("left", "l"), ("right", "r"))
       for joint, segment in (("hip", "femur"), ("knee", "tibia"), ("ankle", "foot"), ("foot", "toes"),
                              ("collar", "clavicle"), ("shoulder", "humerus"), ("elbow", "radius"), ("wrist", "wrist"))},
}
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


def joint_map(clip: MocapClip) -> dict[str, str]:
    """The map whose names the clip uses (BVH or Acclaim); an error names what is missing."""
    for table in (CMU_BVH, ACCLAIM):
        if set(table.values()) <= set(clip.names):
            return table
    missing = min((sorted(set(t.values()) - set(clip.names)) for t in (CMU_BVH, ACCLAIM)), key=len)
    raise MocapFileError(f"skeleton lacks the segments {missing[:6]} of the CMU/HDM05 skeletons "
                         f"(it has {', '.join(clip.names[:8])}...)")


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
    table = joint_map(clip)
    segment_of = {JOINT_INDEX[joint]: clip.index(name) for joint, name in table.items()}
    rest = rest_positions(clip)
    out = np.empty((clip.num_frames, NUM_JOINTS, 3, 3))
    for j, parent in enumerate(SMPLH_PARENTS):
        if j not in segment_of:
            out[:, j] = out[:, parent]
            continue
        segment, g = segment_of[j], clip.rotations[:, segment_of[j]]
        end, direction = REST_CHORDS.get(SMPLH_JOINTS[j], (None, None))
        chord = clip.rest_directions[segment] if end is None else rest[segment_of[JOINT_INDEX[end]]] - rest[segment]
        if direction is not None and np.linalg.norm(chord) > 1e-9:
            chord = chord / np.linalg.norm(chord)
            if end is not None:
                posed = clip.positions[:, segment_of[JOINT_INDEX[end]]] - clip.positions[:, segment]
                g = align_directions(g @ chord, posed) @ g
            g = g @ align_directions(np.array(direction)[None], chord[None])[0]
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
    root = clip.index(joint_map(clip)["pelvis"])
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
    """``(T, 22, 3)`` world (z up) positions of the SMPL-H body joints on the source skeleton."""
    table = joint_map(clip)
    out = np.zeros((clip.num_frames, 22, 3))
    for joint, segment in table.items():
        out[:, JOINT_INDEX[joint]] = clip.positions[:, clip.index(segment)] @ W.T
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
