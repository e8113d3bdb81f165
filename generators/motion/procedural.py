"""The built-in procedural motion library: HRC-relevant movements as smooth parametric clips.

Each motion is a function of time with randomised amplitude, timing, side and subject,
authored in the SMPL-H convention of :mod:`generators.motion.base` (canonical axes: x the
body's left, y up, z forward; rotations relative to the parent joint). Angles are kept
inside human joint ranges by construction (the ranges are in the code, in degrees).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from generators.motion.base import MotionSequence
from generators.motion.skeleton import JOINT_INDEX, NUM_JOINTS

FPS = 30.0
_UPRIGHT = Rotation.from_euler("x", 90, degrees=True)  # canonical y-up -> world z-up


def _axis(axis: str, angle: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotations about a canonical axis by ``angle`` (T,) radians."""
    return Rotation.from_euler(axis, np.asarray(angle, dtype=float).reshape(-1, 1)).as_matrix()


def _swing(rest: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` smallest rotations taking the unit vector ``rest`` (3,) onto ``target`` (T, 3)."""
    target = target / np.linalg.norm(target, axis=-1, keepdims=True)
    axis = np.cross(np.broadcast_to(rest, target.shape), target)
    sin = np.linalg.norm(axis, axis=-1)
    cos = target @ rest
    angle = np.arctan2(sin, cos)
    safe = np.where(sin[:, None] > 1e-12, axis / np.maximum(sin, 1e-12)[:, None], np.array([0.0, 0.0, 1.0]))
    return Rotation.from_rotvec(safe * angle[:, None]).as_matrix()


def _ramp(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Smooth 0 -> 1 between ``start`` and ``end`` (seconds), C1-continuous."""
    x = np.clip((t - start) / max(end - start, 1e-6), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _go_hold_return(t: np.ndarray, duration: float, rng: np.random.Generator) -> np.ndarray:
    """Envelope that rises, holds and falls back over the clip, with random timing."""
    up = rng.uniform(0.30, 0.45) * duration
    down = rng.uniform(0.60, 0.75) * duration
    return _ramp(t, 0.05 * duration, up) * (1.0 - _ramp(t, down, 0.97 * duration))


class _Pose:
    """Per-frame local rotations of the 52 joints, built up joint by joint."""

    def __init__(self, frames: int) -> None:
        self.local = np.tile(np.eye(3), (frames, NUM_JOINTS, 1, 1))

    def apply(self, joint: str, rotation: np.ndarray) -> None:
        """Compose ``rotation`` (T, 3, 3), expressed in the parent's frame, onto a joint."""
        j = JOINT_INDEX[joint]
        self.local[:, j] = rotation @ self.local[:, j]

    def arm(self, side: str, elevation: np.ndarray, azimuth: np.ndarray, elbow: np.ndarray) -> None:
        """Place an arm by the direction of its upper arm and the elbow flexion (radians).

        ``elevation`` 0 hangs the arm down, pi/2 is horizontal, pi straight up; ``azimuth``
        0 is in the body's side plane, pi/2 forward. ``elbow`` flexes the forearm.
        """
        sign = 1.0 if side == "left" else -1.0
        direction = np.stack(
            [sign * np.sin(elevation) * np.cos(azimuth), -np.cos(elevation), np.sin(elevation) * np.sin(azimuth)],
            axis=-1,
        )
        self.apply(f"{side}_shoulder", _swing(np.array([sign, 0.0, 0.0]), direction))
        self.apply(f"{side}_elbow", _axis("y", -sign * elbow))

    def leg(self, side: str, hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray) -> None:
        """Sagittal leg angles (radians): hip flexion (thigh forward), knee flexion, ankle dorsiflexion."""
        self.apply(f"{side}_hip", _axis("x", -hip))
        self.apply(f"{side}_knee", _axis("x", knee))
        self.apply(f"{side}_ankle", _axis("x", -ankle))

    def spine(self, flexion: np.ndarray, twist: np.ndarray, lateral: np.ndarray) -> None:
        """Torso flexion (forward), twist (to the left) and lateral bend (to the left), radians,
        spread over spine1-3."""
        for joint, share in (("spine1", 0.3), ("spine2", 0.35), ("spine3", 0.35)):
            self.apply(joint, _axis("x", share * flexion) @ _axis("y", share * twist) @ _axis("z", -share * lateral))


@dataclass(frozen=True)
class _Clip:
    pose: _Pose
    trans: np.ndarray       # (T, 3) world metres
    root: np.ndarray        # (T, 3, 3) body rotation in canonical axes, before heading/upright


def _neutral(t: np.ndarray, rng: np.random.Generator) -> tuple[_Pose, dict]:
    """A relaxed standing pose with the arms hanging slightly away from the body."""
    pose = _Pose(len(t))
    rest = {
        side: dict(
            elevation=np.radians(rng.uniform(12, 18)),
            azimuth=np.radians(rng.uniform(10, 30)),
            elbow=np.radians(rng.uniform(10, 25)),
        )
        for side in ("left", "right")
    }
    return pose, rest


def _const(t: np.ndarray, value: float) -> np.ndarray:
    return np.full(len(t), value)


def _identity(t: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` identity rotations: the root stays upright."""
    return np.tile(np.eye(3), (len(t), 1, 1))


def _arms(pose: _Pose, t: np.ndarray, rest: dict, override: dict | None = None) -> None:
    """Pose both arms: the rest values, except the sides given in ``override``."""
    override = override or {}
    for side in ("left", "right"):
        values = {k: _const(t, v) for k, v in rest[side].items()}
        values.update(override.get(side, {}))
        pose.arm(side, values["elevation"], values["azimuth"], values["elbow"])


def _blend(rest: float, target: float, env: np.ndarray) -> np.ndarray:
    return rest + (target - rest) * env


def _idle(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    f = rng.uniform(0.2, 0.5)
    phase = rng.uniform(0, 2 * np.pi)
    sway = rng.uniform(0.01, 0.03) * np.sin(2 * np.pi * f * t + phase)
    pose.spine(_const(t, np.radians(rng.uniform(-3, 3))), np.radians(rng.uniform(2, 6)) * np.sin(2 * np.pi * f * t), _const(t, 0.0))
    pose.apply("head", _axis("y", np.radians(rng.uniform(5, 20)) * np.sin(2 * np.pi * 0.5 * f * t + phase)))
    _arms(pose, t, rest)
    roll = _axis("z", -sway * 2.0)
    for s in ("left", "right"):
        pose.leg(s, _const(t, 0.0), _const(t, np.radians(rng.uniform(0, 6))), _const(t, 0.0))
    trans = np.stack([sway, _const(t, 0.0), _const(t, 0.0)], -1)
    return _Clip(pose, trans, roll)


def _reach(t, d, rng, side, elevation, azimuth, flexion, lateral=0.0):
    pose, rest = _neutral(t, rng)
    env = _go_hold_return(t, d, rng)
    r = rest[side]
    arm = dict(
        elevation=_blend(r["elevation"], np.radians(rng.uniform(*elevation)), env),
        azimuth=_blend(r["azimuth"], np.radians(rng.uniform(*azimuth)), env),
        elbow=_blend(r["elbow"], np.radians(rng.uniform(0, 15)), env),
    )
    sign = 1.0 if side == "left" else -1.0
    pose.spine(np.radians(rng.uniform(*flexion)) * env, -sign * np.radians(rng.uniform(0, 10)) * env,
               sign * np.radians(lateral) * env)
    _arms(pose, t, rest, {side: arm})
    return _Clip(pose, np.zeros((len(t), 3)), _identity(t))


def _reach_forward(t, d, rng, side):
    return _reach(t, d, rng, side, elevation=(55, 90), azimuth=(75, 100), flexion=(5, 20))


def _reach_sideways(t, d, rng, side):
    return _reach(t, d, rng, side, elevation=(70, 95), azimuth=(-10, 20), flexion=(0, 5),
                  lateral=-rng.uniform(3, 10))


def _raise_arm(t, d, rng, side):
    return _reach(t, d, rng, side, elevation=(140, 170), azimuth=(30, 70), flexion=(-5, 3))


def _wave(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    env = _go_hold_return(t, d, rng)
    r = rest[side]
    hz = rng.uniform(1.5, 2.5)
    elbow = np.radians(rng.uniform(45, 70)) + np.radians(rng.uniform(15, 25)) * np.sin(2 * np.pi * hz * t)
    arm = dict(
        elevation=_blend(r["elevation"], np.radians(rng.uniform(100, 130)), env),
        azimuth=_blend(r["azimuth"], np.radians(rng.uniform(20, 45)), env),
        elbow=r["elbow"] + (elbow - r["elbow"]) * env,
    )
    _arms(pose, t, rest, {side: arm})
    return _Clip(pose, np.zeros((len(t), 3)), _identity(t))


def _bend_pick(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    env = _go_hold_return(t, d, rng)
    pitch = np.radians(rng.uniform(35, 70)) * env
    spine = np.radians(rng.uniform(10, 25)) * env
    knee = np.radians(rng.uniform(10, 35)) * env
    for s in ("left", "right"):
        # The hips flex by the pelvis pitch, so the thighs stay near vertical.
        pose.leg(s, pitch + 0.5 * knee, knee, 0.5 * knee)
    pose.spine(spine, _const(t, 0.0), _const(t, 0.0))
    down = dict(elevation=_blend(rest[side]["elevation"], 0.0, env) + (pitch + spine) * 0.9,
                azimuth=_blend(rest[side]["azimuth"], np.pi / 2, env), elbow=_const(t, np.radians(10)))
    _arms(pose, t, rest, {side: down})
    return _Clip(pose, np.zeros((len(t), 3)), _axis("x", pitch))


def _squat(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    env = _go_hold_return(t, d, rng)
    hip = np.radians(rng.uniform(60, 100)) * env
    shin = np.radians(rng.uniform(20, 35)) * env
    lean = np.radians(rng.uniform(15, 30)) * env
    for s in ("left", "right"):
        pose.leg(s, hip + lean, hip + shin, shin)  # hip angle relative to the leaning pelvis
    arms = {s: dict(elevation=_blend(rest[s]["elevation"], np.radians(rng.uniform(40, 80)), env),
                    azimuth=_blend(rest[s]["azimuth"], np.radians(85), env),
                    elbow=_const(t, rest[s]["elbow"])) for s in ("left", "right")}
    _arms(pose, t, rest, arms)
    return _Clip(pose, np.zeros((len(t), 3)), _axis("x", lean))


def _twist(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    env = _go_hold_return(t, d, rng)
    sign = 1.0 if side == "left" else -1.0
    twist = sign * np.radians(rng.uniform(30, 60)) * env
    pose.spine(_const(t, 0.0), twist, _const(t, 0.0))
    pose.apply("head", _axis("y", 0.4 * twist))
    _arms(pose, t, rest)
    return _Clip(pose, np.zeros((len(t), 3)), _identity(t))


def _step_in_place(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    period = rng.uniform(0.8, 1.2)
    lift = np.radians(rng.uniform(20, 45))
    start = 0.0 if side == "left" else 0.5
    swings = {}
    for s, offset in (("left", start), ("right", 0.5 - start)):
        phase = np.sin(2 * np.pi * (t / period + offset))
        h = lift * np.clip(phase, 0.0, None) * _ramp(t, 0.0, 0.3)
        pose.leg(s, h, 2.0 * h, 0.8 * h)
        swings[s] = h
    arms = {s: dict(elevation=_const(t, rest[s]["elevation"]),
                    azimuth=rest[s]["azimuth"] + 0.8 * swings["right" if s == "left" else "left"],
                    elbow=_const(t, rest[s]["elbow"])) for s in ("left", "right")}
    _arms(pose, t, rest, arms)
    return _Clip(pose, np.zeros((len(t), 3)), _identity(t))


def _handover(t, d, rng, side):
    pose, rest = _neutral(t, rng)
    env = _go_hold_return(t, d, rng)
    r = rest[side]
    arm = dict(
        elevation=_blend(r["elevation"], np.radians(rng.uniform(55, 80)), env),
        azimuth=_blend(r["azimuth"], np.radians(rng.uniform(80, 100)), env),
        elbow=_blend(r["elbow"], np.radians(rng.uniform(5, 25)), env) + np.radians(40) * env * (1 - env) * 4,
    )
    pose.spine(np.radians(rng.uniform(3, 12)) * env, _const(t, 0.0), _const(t, 0.0))
    _arms(pose, t, rest, {side: arm})
    return _Clip(pose, np.zeros((len(t), 3)), _identity(t))


MOTIONS: dict[str, Callable[..., _Clip]] = {
    "idle": _idle,
    "reach_forward": _reach_forward,
    "reach_sideways": _reach_sideways,
    "raise_arm": _raise_arm,
    "wave": _wave,
    "bend_pick": _bend_pick,
    "squat": _squat,
    "twist": _twist,
    "step_in_place": _step_in_place,
    "handover": _handover,
}
MOTION_TYPES: tuple[str, ...] = tuple(MOTIONS)


def make_sequence(label: str, sequence_id: str, subject_id: str, rng: np.random.Generator,
                  side: str | None = None) -> MotionSequence:
    """One procedural clip of the given motion type (2-4 s at 30 fps), facing a random heading."""
    duration = rng.uniform(2.0, 4.0)
    t = np.arange(int(round(duration * FPS))) / FPS
    side = side or ("left" if rng.random() < 0.5 else "right")
    clip = MOTIONS[label](t, duration, rng, side)
    heading = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
    root = heading * _UPRIGHT * Rotation.from_matrix(clip.root)
    local = clip.pose.local.copy()
    local[:, 0] = root.as_matrix()
    poses = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(len(t), NUM_JOINTS, 3)
    trans = heading.apply(clip.trans)
    return MotionSequence(sequence_id, subject_id, "procedural", label, FPS, poses, trans)


def procedural_sequence(index: int, count: int, seed: int, subjects: int | None = None) -> MotionSequence:
    """Clip ``index`` of a set of ``count`` clips by ``subjects`` performers (default count/4).

    Subject and motion type are independent: the clips are dealt to the subjects in contiguous,
    balanced blocks, and subject k's j-th clip takes the j-th type of a seeded permutation of
    the 10 types drawn for that subject. So every subject performs several distinct types and
    every type is performed by several subjects (about count/10 of them), and a split by
    subject leaves no (subject, motion) pair on both sides. It depends only on (index, count,
    seed, subjects).
    """
    if not 0 <= index < count:
        raise ValueError(f"clip index {index} is outside 0..{count - 1}")
    subjects = min(count, subjects or max(1, -(-count // 4)))
    subject = index * subjects // count
    first = -(-subject * count // subjects)                 # the subject's first clip
    types = np.random.default_rng([seed, subject, 0x6D6F74]).permutation(len(MOTION_TYPES))
    label = MOTION_TYPES[types[(index - first) % len(MOTION_TYPES)]]
    rng = np.random.default_rng([seed, index])
    subject_id = f"proc-s{subject:03d}"
    return make_sequence(label, f"{subject_id}-{label}-{index:05d}", subject_id, rng)


def procedural_sequences(count: int, seed: int, subjects: int | None = None) -> list[MotionSequence]:
    """All ``count`` clips of :func:`procedural_sequence`."""
    return [procedural_sequence(i, count, seed, subjects) for i in range(count)]
