"""The ABB IRB120 from its public kinematics, batched forward kinematics and a sphere model.

Frames (metres, radians): the base frame has z up and x pointing forward (where the arm
reaches at zero configuration). Joint j turns link j about its axis:

    T1 = Rz(q1)                               column, about the vertical
    T2 = T1 Tz(0.290) Ry(q2)                  upper arm, shoulder 0.290 m above the base
    T3 = T2 Tz(0.270) Ry(q3)                  elbow, 0.270 m up the upper arm
    T4 = T3 Tz(0.070) Rx(q4)                  forearm, its axis 0.070 m above the elbow
    T5 = T4 Tx(0.302) Ry(q5)                  wrist centre, 0.302 m along the forearm
    T6 = T5 Tx(0.072) Rx(q6)                  flange, 0.072 m past the wrist centre

At zero the upper arm stands vertical and the forearm points along +x: the flange is at
(0.374, 0, 0.630), as in ABB's product specification. Positive q2 and q3 tip the arm
forward and down.

The collision model (as cuRobo's): each link is a capsule (segment and radius, sized from the
IRB120's housings), covered by spheres on its axis spaced ``s`` <= radius apart with radius
sqrt(r^2 + (s/2)^2), so that every point of the capsule lies in some sphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BASE_HEIGHT, UPPER_ARM, FOREARM_OFFSET, FOREARM, WRIST_FLANGE = 0.290, 0.270, 0.070, 0.302, 0.072
JOINT_LIMITS = np.radians([[-165.0, 165.0], [-110.0, 110.0], [-110.0, 70.0],
                           [-160.0, 160.0], [-120.0, 120.0], [-400.0, 400.0]])
# (link frame index 1-5, segment start, segment end, radius): column, upper arm, elbow housing,
# forearm (with the motor housing behind the elbow), wrist to flange.
LINK_CAPSULES = (
    (1, (0.0, 0.0, 0.05), (0.0, 0.0, BASE_HEIGHT), 0.085),
    (2, (0.0, 0.0, 0.0), (0.0, 0.0, UPPER_ARM), 0.07),
    (3, (0.0, 0.0, 0.0), (0.0, 0.0, FOREARM_OFFSET), 0.065),
    (4, (-0.06, 0.0, 0.0), (FOREARM, 0.0, 0.0), 0.055),
    (5, (0.0, 0.0, 0.0), (WRIST_FLANGE, 0.0, 0.0), 0.045),
)


def _rotations(angle: np.ndarray, axis: str) -> np.ndarray:
    """``(N, 4, 4)`` homogeneous rotations by ``angle (N,)`` about ``axis``."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    out = np.tile(np.eye(4), (len(angle), 1, 1))
    out[:, i, i], out[:, i, j], out[:, j, i], out[:, j, j] = c, -s, s, c
    return out


def _translation(x: float, y: float, z: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = (x, y, z)
    return out


_OFFSETS = (_translation(0, 0, 0), _translation(0, 0, BASE_HEIGHT), _translation(0, 0, UPPER_ARM),
            _translation(0, 0, FOREARM_OFFSET), _translation(FOREARM, 0, 0), _translation(WRIST_FLANGE, 0, 0))
_AXES = "zyyxyx"


def forward_kinematics(q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """Link frames of configurations ``q`` ``(N, 6)`` radians: ``(N, 7, 4, 4)``, frame 0 the base
    (``base`` ``(4, 4)``, world from base; identity if None), frame j the link turned by joint j."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    frames = np.empty((len(q), 7, 4, 4))
    frames[:, 0] = np.eye(4) if base is None else base
    for j in range(6):
        frames[:, j + 1] = frames[:, j] @ _OFFSETS[j] @ _rotations(q[:, j], _AXES[j])
    return frames


@dataclass(frozen=True)
class SphereModel:
    """Spheres fixed in link frames: ``link (S,)`` frame index, ``centre (S, 3)`` metres in that
    frame, ``radius (S,)`` metres."""

    link: np.ndarray
    centre: np.ndarray
    radius: np.ndarray

    @classmethod
    def covering(cls, capsules=LINK_CAPSULES) -> "SphereModel":
        """Spheres that cover every capsule ``(link, start, end, radius)``."""
        links, centres, radii = [], [], []
        for link, start, end, r in capsules:
            start, end = np.asarray(start), np.asarray(end)
            count = int(np.ceil(np.linalg.norm(end - start) / r)) + 1
            spacing = np.linalg.norm(end - start) / (count - 1)
            for t in np.linspace(0.0, 1.0, count):
                links.append(link)
                centres.append(start + t * (end - start))
                radii.append(np.hypot(r, spacing / 2))
        return cls(np.array(links), np.array(centres), np.array(radii))

    def centres(self, q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """World sphere centres ``(N, S, 3)`` of configurations ``q`` ``(N, 6)``."""
        frames = forward_kinematics(q, base)[:, self.link]                     # (N, S, 4, 4)
        return np.einsum("nsij,sj->nsi", frames[..., :3, :3], self.centre) + frames[..., :3, 3]


def flange_positions(q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """World flange positions ``(N, 3)`` of configurations ``q`` ``(N, 6)``."""
    return forward_kinematics(q, base)[:, 6, :3, 3]
