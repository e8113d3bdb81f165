"""What a raw motion-capture file holds once read: a skeleton's segments posed per frame.

Both readers (:mod:`generators.motion.bvh`, :mod:`generators.motion.asf_amc`) return a
:class:`MocapClip` in the file's own world frame (CMU and HDM05: y up, the subject facing +z
at rest, their left = +x) and in metres. A *segment* starts at a joint; its global rotation
is the identity in the rest pose, and ``rest_directions`` gives its direction there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import UserError

INCHES_PER_UNIT = 1 / 0.45          # CMU / HDM05: ``:units length 0.45`` (BVH conversions use the same units)
METRES_PER_UNIT = 0.0254 * INCHES_PER_UNIT


class MocapFileError(UserError):
    """A motion-capture file that cannot be read (truncated, corrupt, unknown joint...)."""


@dataclass(frozen=True)
class MocapClip:
    """A posed skeleton.

    Attributes:
        names: ``J`` segment names as the file spells them.
        parents: ``(J,)`` index of each segment's parent, -1 for the root.
        rest_directions: ``(J, 3)`` unit direction of each segment at rest, towards its first child
            that lies elsewhere (zero where none does).
        rotations: ``(T, J, 3, 3)`` global rotation of each segment (identity at rest).
        positions: ``(T, J, 3)`` metres, where each segment starts.
        fps: frames per second.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest_directions: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rotations).all() and np.isfinite(self.positions).all()):
            raise MocapFileError("the motion holds NaN or infinite values")

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)


def axis_rotations(angles_deg: np.ndarray, axis: str) -> np.ndarray:
    """``(T, 3, 3)`` rotations by ``angles_deg (T,)`` about the ``x``, ``y`` or ``z`` axis."""
    t = np.radians(angles_deg)
    c, s = np.cos(t), np.sin(t)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    out = np.tile(np.eye(3), (len(t), 1, 1))
    out[:, i, i], out[:, i, j], out[:, j, i], out[:, j, j] = c, -s, s, c
    return out


def euler_matrices(angles_deg: np.ndarray, axes: str) -> np.ndarray:
    """``(T, 3, 3)`` rotation R = R_a1(t1) R_a2(t2) ... for ``angles_deg (T, len(axes))`` about the
    named axes (``"zyx"``...), in the order given: the BVH and Acclaim convention."""
    out = np.tile(np.eye(3), (len(angles_deg), 1, 1))
    for k, axis in enumerate(axes):
        out = out @ axis_rotations(angles_deg[:, k], axis)
    return out
