"""The observation profiles: which cameras see the person and how good the keypoints are.

Constants come from ``docs/SENSORS.md`` (public specifications and papers, each cited where
it is used); values marked *(choice)* are our design choices. The profile names are part of
the protocol: results under one name compare across releases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.errors import UserError
from core.types import IDEAL, CameraModel

# Azure Kinect DK, NFOV unbinned: 640 x 576, 75 x 65 deg, 0.5-3.86 m (Microsoft hardware specification).
AZURE_NFOV = CameraModel("azure-kinect-nfov", "tof", 640, 576, 504.0, 504.0, 320.0, 288.0, 0.5, 3.86)
# RealSense D435, 848 x 480, HFOV 87 deg: f = 424 / tan(43.5 deg) = 447 px; baseline 50 mm; min range 0.28 m.
REALSENSE_D435 = CameraModel("realsense-d435", "stereo", 848, 480, 447.0, 447.0, 424.0, 240.0, 0.28, 6.0, 0.050)


@dataclass(frozen=True)
class KeypointModel:
    """A 3-D pose estimator's error: per-axis sigma ``k * multiplier`` metres per joint, plus a
    per-frame offset of the whole skeleton (``offset_sigma`` per axis), AR(1) correlated in time
    (``rho`` per 1/30 s), ``outlier_rate`` joints replaced by an error of uniform length up to
    ``outlier_max`` m; a joint with no visible surface within ``occluded_radius`` m gets
    confidence ``LOW_CONFIDENCE``, ``occluded_sigma_scale`` x sigma, and is missing with
    probability ``occluded_missing``. ``k = 0`` is exact keypoints."""

    name: str
    k: float
    offset_sigma: float = 0.0
    rho: float = 0.9
    outlier_rate: float = 0.02
    outlier_max: float = 0.3
    occluded_radius: float = 0.05
    occluded_sigma_scale: float = 2.0
    occluded_missing: float = 0.3

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("name", "k", "offset_sigma", "rho", "outlier_rate", "outlier_max",
                                               "occluded_radius", "occluded_sigma_scale", "occluded_missing")}


EXACT = KeypointModel("exact", 0.0, outlier_rate=0.0, occluded_missing=0.0)
# k = 20 mm gives ~35-40 mm MPJPE, an RGB-D body tracker (Azure Kinect Body Tracking class).
RGBD = KeypointModel("rgbd", 0.020)
# Monocular-grade: k = 35 mm plus a 30 mm per-frame offset (MeTRAbs, 3DPW: 61.9 mm root-relative MPJPE).
MONO = KeypointModel("mono", 0.035, offset_sigma=0.030)

HIGH_CONFIDENCE, LOW_CONFIDENCE, MISSING_CONFIDENCE = 1.0, 0.3, 0.0   # Azure Body Tracking: MEDIUM / LOW / NONE

# Per-joint sigma multipliers over the 32 keypoints (docs/ARCHITECTURE.md): torso, hips and clavicles
# 0.6; head and shoulders 0.8; elbows and knees 1.0; wrists and ankles 1.4; feet and hand landmarks 1.8.
_MULTIPLIER_OF = {0: 0.6, 1: 0.6, 2: 0.6, 3: 0.6, 6: 0.6, 9: 0.6, 12: 0.6, 13: 0.6, 14: 0.6,
                  15: 0.8, 16: 0.8, 17: 0.8, 4: 1.0, 5: 1.0, 18: 1.0, 19: 1.0,
                  7: 1.4, 8: 1.4, 20: 1.4, 21: 1.4}
JOINT_SIGMA_MULTIPLIER = np.array([_MULTIPLIER_OF.get(j, 1.8) for j in range(32)])


@dataclass(frozen=True)
class Profile:
    """An observation profile: the rig cameras used (``(role, model)``, roles ``"A"``, ``"B"`` of
    :mod:`generators.sensors.rig`) and the keypoint estimator. No cameras: the idealised
    observation (area-weighted points over the whole surface)."""

    name: str
    cameras: tuple[tuple[str, CameraModel], ...]
    keypoints: KeypointModel

    def to_dict(self) -> dict:
        return {"cameras": [{"role": role, **model.to_dict()} for role, model in self.cameras],
                "keypoints": self.keypoints.to_dict()}


PROFILES: dict[str, Profile] = {p.name: p for p in (
    Profile("ideal", (), EXACT),
    Profile("tof-1", (("A", AZURE_NFOV),), RGBD),
    Profile("tof-2", (("A", AZURE_NFOV), ("B", AZURE_NFOV)), RGBD),
    Profile("stereo-1", (("A", REALSENSE_D435),), RGBD),
    Profile("tof-1-mono", (("A", AZURE_NFOV),), MONO),
)}


def tof_sigma_z(z: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Axial depth noise sigma (m) at depth ``z`` (m) and incidence ``theta`` (rad), Nguyen, Izadi and
    Lovell 2012 (3DIMPVT): 0.0012 + 0.0019 (z - 0.4)^2 + 0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2."""
    theta = np.minimum(theta, math.radians(89.0))
    return 0.0012 + 0.0019 * (z - 0.4) ** 2 + 0.0001 / np.sqrt(z) * theta ** 2 / (math.pi / 2 - theta) ** 2


def lateral_sigma_px(theta: np.ndarray) -> np.ndarray:
    """Lateral noise sigma (pixels) at incidence ``theta`` (rad), Nguyen et al. 2012: 0.8 + 0.035 theta / (pi/2 - theta)."""
    theta = np.minimum(theta, math.radians(89.0))
    return 0.8 + 0.035 * theta / (math.pi / 2 - theta)


STEREO_SUBPIXEL = 0.08      # Intel, "Tuning depth cameras for best performance": RMS = z^2 s / (f B)


def stereo_sigma_z(z: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Active-stereo depth RMS (m): z^2 * s / (f * B), s = 0.08 px subpixel."""
    return z ** 2 * STEREO_SUBPIXEL / (camera.fx * camera.baseline)


TOF_OFFSET_BASE_M, TOF_OFFSET_PER_M = 0.011, 0.001   # Azure spec: systematic error < 11 mm + 0.1 % of z
DROPOUT_START, DROPOUT_END = math.radians(60.0), math.radians(85.0)   # (choice) incidence dropout ramp
EDGE_JUMP_M = 0.03              # (choice) a depth jump past 3 cm makes the pixels next to it invalid
FLYING_FRACTION = 0.1           # (choice) of those, 10 % become flying points between the two surfaces
DEPTH_STEP_M = 0.001            # depth is reported in millimetres
POINTS_PER_OBSERVATION = 2048


def dropout_probability(theta: np.ndarray) -> np.ndarray:
    """Probability that a pixel at incidence ``theta`` (rad) returns no depth: 0 below 60 deg,
    rising linearly to 1 at 85 deg."""
    return np.clip((theta - DROPOUT_START) / (DROPOUT_END - DROPOUT_START), 0.0, 1.0)


def parse_profiles(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Profile names from ``"ideal,tof-1"`` (or a list), validated, in :data:`PROFILES` order, ``ideal`` always first."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text) if n.strip()]
    unknown = [n for n in names if n not in PROFILES]
    if unknown:
        raise UserError(f"unknown observation profile {unknown[0]!r}; choose from: {', '.join(PROFILES)}")
    wanted = set(names) | {IDEAL}
    return tuple(n for n in PROFILES if n in wanted)
