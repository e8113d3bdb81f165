"""Checks of the sensor model against its specification, as figures: the tests assert them and
``python cli.py bench sensors`` prints them.

* :func:`plane_axial_std`: the measured axial noise of a camera on a plane facing it;
* :func:`seen_fraction`: the share of a body's surface some camera has in view;
* :func:`keypoint_mpjpe`: the mean per-joint position error of an estimator.
"""

from __future__ import annotations

import numpy as np

from core.seeds import rng_for
from core.types import CameraModel
from generators.sampling import sample_surface
from generators.sensors.depth import RayCaster, depth_view, project
from generators.sensors.keypoints import ar1_state, estimate_keypoints
from generators.sensors.profiles import JOINT_SIGMA_MULTIPLIER, KeypointModel

CENTRAL_PX = 120        # the plane check reads pixels within 120 px of the image centre (incidence < 14 deg)


def plane(distance: float, half: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(4, 3)`` and faces ``(2, 3)`` of a square ``2 half`` m wide at ``distance`` m
    in front of a camera at the origin looking along +z, facing it."""
    v = np.array([[-half, -half, distance], [half, -half, distance], [half, half, distance], [-half, half, distance]])
    return v, np.array([[0, 2, 1], [0, 3, 2]])


def plane_axial_std(camera: CameraModel, distance: float, seed: int = 0) -> tuple[float, int]:
    """Standard deviation (m) of the measured depth of the central pixels of a plane at
    ``distance`` m (no systematic offset), and how many pixels it is measured on."""
    vertices, faces = plane(distance)
    view = depth_view(RayCaster(vertices, faces), camera, np.eye(4), rng_for(seed, "plane", camera.name, int(distance * 1000)))
    u, v, z = project(view.points, np.eye(4), camera)
    central = (np.abs(u - camera.cx) < CENTRAL_PX) & (np.abs(v - camera.cy) < CENTRAL_PX)
    return float(np.std(z[central] - distance)), int(central.sum())


def seen_fraction(vertices: np.ndarray, faces: np.ndarray, poses: list[np.ndarray], camera: CameraModel,
                  samples: int = 20_000, seed: int = 0) -> float:
    """Share of the surface area (``samples`` area-weighted points) that at least one camera at
    ``poses`` (world-from-camera) has in its image, in range and unoccluded."""
    points = sample_surface(vertices, faces, samples, np.random.default_rng(seed)).points
    caster = RayCaster(vertices, faces)
    seen = np.zeros(len(points), bool)
    for pose in poses:
        u, v, z = project(points, pose, camera)
        inside = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height) & (z >= camera.z_min) & (z <= camera.z_max)
        offset = points - pose[:3, 3]
        distance = np.linalg.norm(offset, axis=1)
        _, t = caster.first_hit(pose[:3, 3], offset / distance[:, None])
        seen |= inside & (t >= distance - 2e-3)
    return float(seen.mean())


def keypoint_mpjpe(model: KeypointModel, frames: int = 400, root_relative: bool = False, seed: int = 1) -> float:
    """Mean per-joint 3-D error (m) of ``model`` over ``frames`` independent frames, every joint
    seen; ``root_relative`` removes the pelvis error first (as root-relative MPJPE does)."""
    truth = np.zeros((32, 3))
    errors = []
    for f in range(frames):
        temporal = ar1_state(rng_for(seed, "mpjpe-temporal", f), 0, 30.0, model.rho, (33, 3))
        estimate, _ = estimate_keypoints(truth, model, temporal, np.zeros(32, bool), rng_for(seed, "mpjpe-draws", f))
        error = estimate - truth
        if root_relative:
            error = error - error[0]
        errors.append(np.linalg.norm(error, axis=1).mean())
    return float(np.mean(errors))


def expected_mpjpe(model: KeypointModel) -> float:
    """The MPJPE (m) the model's constants imply: E|N(0, s^2 I3)| = s sqrt(8 / pi) per joint for
    the Gaussian part, the outliers' mean length for their share."""
    s = np.sqrt((model.k * JOINT_SIGMA_MULTIPLIER) ** 2 + model.offset_sigma ** 2)
    return float((1 - model.outlier_rate) * np.sqrt(8 / np.pi) * s.mean() + model.outlier_rate * model.outlier_max / 2)
