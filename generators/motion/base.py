"""The motion contract shared by every motion source and every body model.

Motion uses the AMASS convention, so that procedural motion, AMASS files and raw mocap
all drive any body model through one path:

* ``poses`` ``(T, 52, 3)`` float64, axis-angle radians of the 52 SMPL-H joints
  (:data:`generators.motion.skeleton.SMPLH_JOINTS`), each relative to its parent, in the
  SMPL canonical rest frame (T-pose, y up, facing +z, the body's left = +x).
  Joint 0 (the root) maps that canonical frame into the world frame (z up), as in AMASS:
  a person standing upright has a root rotation of about R_x(+90 deg).
* ``trans`` ``(T, 3)`` float64 metres, world frame: the pelvis lies at ``trans + J0``,
  J0 being the body model's rest pelvis offset (not rotated by the root).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from generators.motion.skeleton import NUM_JOINTS


@dataclass(frozen=True)
class MotionSequence:
    """One motion clip of one subject.

    Attributes:
        sequence_id: unique id of the clip within its source (e.g. ``proc-s003-raise_arm-01``).
        subject_id: id of the performer; the body model draws its shape from it.
        source: name of the motion source (``procedural``).
        label: the kind of motion (``raise_arm``, ``squat``...).
        fps: frames per second.
        poses: ``(T, 52, 3)`` axis-angle, see the module docstring.
        trans: ``(T, 3)`` metres, world frame.
        gender: the performer's body-model gender where the source records one (AMASS).
        betas: the performer's SMPL-H shape where the source records one (AMASS, ``(16,)``).
        pelvis_height: the performer's standing pelvis height above the floor (metres) where the
            source knows it (raw mocap, AMASS); a body model of another size scales ``trans`` by
            its own pelvis height over this one. None for motion made for any body (procedural).
    """

    sequence_id: str
    subject_id: str
    source: str
    label: str
    fps: float
    poses: np.ndarray
    trans: np.ndarray
    gender: str | None = None
    betas: np.ndarray | None = None
    pelvis_height: float | None = None

    def __post_init__(self) -> None:
        if self.poses.ndim != 3 or self.poses.shape[1:] != (NUM_JOINTS, 3):
            raise ValueError(f"poses must be (T, {NUM_JOINTS}, 3), got {self.poses.shape}")
        if self.trans.shape != (self.poses.shape[0], 3):
            raise ValueError(f"trans must be ({self.poses.shape[0]}, 3), got {self.trans.shape}")
        if not (np.isfinite(self.poses).all() and np.isfinite(self.trans).all()):
            raise ValueError(f"motion {self.sequence_id} holds NaN or infinite values")

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    def select(self, frames: np.ndarray) -> "MotionSequence":
        """The same clip restricted to the given frame indices."""
        return dataclasses.replace(self, poses=self.poses[frames], trans=self.trans[frames])
