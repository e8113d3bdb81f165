"""The depth cameras and the pose estimator against the published figures (``docs/SENSORS.md``),
with expectations worked out here in closed form, not taken from the model's own functions.

Every scene is a plane or a step edge in front of a camera at the origin looking along +z
(the camera frame is the world frame), so each pixel's true depth, incidence and shadow are
known exactly: the ray through pixel (r, c) is ((c + 0.5 - cx) / fx, (r + 0.5 - cy) / fy, 1).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from core.seeds import rng_for
from generators.sensors.depth import RayCaster, depth_view
from generators.sensors.keypoints import estimate_keypoints
from generators.sensors.observe import SampleKey, keypoint_error_state, tof_offset_draw
from generators.sensors.profiles import AZURE_NFOV, MONO, REALSENSE_D435, RGBD

# Published figures (docs/SENSORS.md).
KINECT_AXIAL_M = {1.0: 0.0019, 2.0: 0.0061, 3.0: 0.014}     # Nguyen et al. 2012, sigma_z at 0 deg incidence
D435_RMS_M = {1.0: 0.0036, 2.0: 0.014}                        # Intel: z^2 s / (f B), s = 0.08 px
LATERAL_PX_AT_NORMAL = 0.8                                     # Nguyen et al. 2012, sigma_L at 0 deg
MM = 0.001


def nguyen_axial(z, theta):
    return 0.0012 + 0.0019 * (z - 0.4) ** 2 + 0.0001 / np.sqrt(z) * theta ** 2 / (math.pi / 2 - theta) ** 2


def nguyen_lateral(theta):
    return 0.8 + 0.035 * theta / (math.pi / 2 - theta)


def grid_plane(point, normal, half: float = 6.0, n: int = 24):
    """A square ``2 half`` m wide through ``point`` with unit ``normal``, cut into ``2 n^2`` triangles."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(normal, [0.0, 1.0, 0.0] if abs(normal[1]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    s = np.linspace(-half, half, n + 1)
    uu, vv = np.meshgrid(s, s, indexing="ij")
    vertices = np.asarray(point, float) + uu.reshape(-1, 1) * a + vv.reshape(-1, 1) * b
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    k = (i * (n + 1) + j).ravel()
    faces = np.concatenate([np.stack([k, k + n + 1, k + 1], 1), np.stack([k + 1, k + n + 1, k + n + 2], 1)])
    return vertices, faces


def pixel_rays(camera, pixels):
    """Unit ray directions ``(M, 3)`` through the centres of ``pixels (M, 2)`` (row, column)."""
    d = np.stack([(pixels[:, 1] + 0.5 - camera.cx) / camera.fx, (pixels[:, 0] + 0.5 - camera.cy) / camera.fy,
                  np.ones(len(pixels))], axis=1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def plane_truth(camera, pixels, point, normal):
    """True depth z (m) and incidence (rad) of ``pixels`` on the plane through ``point`` with ``normal``."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    d = pixel_rays(camera, pixels)
    t = (normal @ np.asarray(point, float)) / (d @ normal)
    return t * d[:, 2], np.arccos(np.abs(d @ normal))


def all_pixels(camera):
    r, c = np.mgrid[0:camera.height, 0:camera.width]
    return np.stack([r.ravel(), c.ravel()], axis=1)


def view_of(vertices, faces, camera, seed, offset_draw=0.0):
    return depth_view(RayCaster(vertices, faces), camera, np.eye(4), rng_for(seed, "physics", camera.name), offset_draw)


def central(camera, pixels, px=120):
    return (np.abs(pixels[:, 1] + 0.5 - camera.cx) < px) & (np.abs(pixels[:, 0] + 0.5 - camera.cy) < px)


@pytest.mark.parametrize("distance", sorted(KINECT_AXIAL_M))
def test_tof_axial_noise_is_the_published_sigma(distance):
    view = view_of(*grid_plane([0, 0, distance], [0, 0, -1]), AZURE_NFOV, int(distance))
    keep = central(AZURE_NFOV, view.pixels)
    z_true, _ = plane_truth(AZURE_NFOV, view.pixels[keep], [0, 0, distance], [0, 0, -1])
    residual = view.points[keep, 2] - z_true
    assert keep.sum() > 50_000
    assert abs(residual.mean()) < 0.2 * MM                       # no offset drawn: unbiased
    # 1 mm quantisation adds a uniform error of std 0.29 mm in quadrature
    expected = math.hypot(KINECT_AXIAL_M[distance], MM / math.sqrt(12))
    assert residual.std() == pytest.approx(expected, rel=0.06)


@pytest.mark.parametrize("distance", sorted(D435_RMS_M))
def test_stereo_depth_rms_is_intels_figure(distance):
    view = view_of(*grid_plane([0, 0, distance], [0, 0, -1]), REALSENSE_D435, 10 + int(distance))
    keep = central(REALSENSE_D435, view.pixels)
    residual = view.points[keep, 2] - distance
    assert residual.std() == pytest.approx(math.hypot(D435_RMS_M[distance], MM / math.sqrt(12)), rel=0.06)


def tilted_view(tilt_deg: float, distance: float = 1.2, seed: int = 0):
    """The Azure's view of a plane through (0, 0, distance) turned ``tilt_deg`` about the camera's
    y axis: each returned pixel with its true depth and incidence, and every pixel the plane covers."""
    tilt = math.radians(tilt_deg)
    normal = [math.sin(tilt), 0.0, -math.cos(tilt)]
    point = [0.0, 0.0, distance]
    vertices, faces = grid_plane(point, normal, half=2.5, n=60)
    view = view_of(vertices, faces, AZURE_NFOV, seed)
    pixels = all_pixels(AZURE_NFOV)
    z, theta = plane_truth(AZURE_NFOV, pixels, point, normal)
    return view, pixels, z, theta, (point, normal)


def test_incidence_dropout_ramps_from_60_to_85_degrees():
    view, pixels, z, theta, _ = tilted_view(70.0)
    returned = np.zeros((AZURE_NFOV.height, AZURE_NFOV.width), bool)
    returned[view.pixels[:, 0], view.pixels[:, 1]] = True
    returned = returned.ravel()
    usable = (z > 0.7) & (z < 3.0) & np.isfinite(z)              # in range, away from the plane's far border
    degrees = np.degrees(theta)
    for lo, hi in ((45, 58), (62, 66), (68, 72), (74, 78), (78, 82)):
        band = usable & (degrees >= lo) & (degrees < hi)
        assert band.sum() > 2000, (lo, hi, band.sum())
        expected = np.clip(1.0 - (degrees[band] - 60.0) / 25.0, 0.0, 1.0).mean()
        assert returned[band].mean() == pytest.approx(expected, abs=0.03), (lo, hi)


def test_axial_noise_grows_with_incidence_as_published():
    view, pixels, z, theta, (point, normal) = tilted_view(70.0, seed=1)
    z_true, th = plane_truth(AZURE_NFOV, view.pixels, point, normal)
    keep = (z_true > 0.8) & (z_true < 2.5) & (np.degrees(th) > 60)
    residual = (view.points[keep, 2] - z_true[keep])
    sigma = np.hypot(nguyen_axial(z_true[keep], th[keep]), MM / math.sqrt(12))
    assert keep.sum() > 5000
    assert np.std(residual / sigma) == pytest.approx(1.0, abs=0.05)
    steep = np.degrees(th[keep]) > 75
    assert sigma[steep].mean() > 1.3 * nguyen_axial(z_true[keep][steep], 0.0).mean()   # the incidence term shows


def test_lateral_noise_is_the_published_pixel_sigma():
    view = view_of(*grid_plane([0, 0, 1.0], [0, 0, -1]), AZURE_NFOV, 5)
    keep = central(AZURE_NFOV, view.pixels)
    p = view.points[keep]
    u = AZURE_NFOV.fx * p[:, 0] / p[:, 2] + AZURE_NFOV.cx - (view.pixels[keep, 1] + 0.5)
    v = AZURE_NFOV.fy * p[:, 1] / p[:, 2] + AZURE_NFOV.cy - (view.pixels[keep, 0] + 0.5)
    assert u.std() == pytest.approx(LATERAL_PX_AT_NORMAL, rel=0.03)
    assert v.std() == pytest.approx(LATERAL_PX_AT_NORMAL, rel=0.03)
    assert abs(np.corrcoef(u, v)[0, 1]) < 0.02
    tilted, _, _, _, (point, normal) = tilted_view(70.0, seed=2)
    _, th = plane_truth(AZURE_NFOV, tilted.pixels, point, normal)
    q = tilted.points
    dv = AZURE_NFOV.fy * q[:, 1] / q[:, 2] + AZURE_NFOV.cy - (tilted.pixels[:, 0] + 0.5)
    steep = np.degrees(th) > 70
    assert np.std(dv[steep] / nguyen_lateral(th[steep])) == pytest.approx(1.0, abs=0.04)


def step_edge(camera, seed, near=1.5, far=2.5):
    """Two fronto-parallel planes: the far one everywhere, the near one right of the optical axis (x > 0)."""
    v1, f1 = grid_plane([0, 0, far], [0, 0, -1])
    v2, f2 = grid_plane([3.0, 0, near], [0, 0, -1], half=3.0)
    return view_of(np.concatenate([v1, v2]), np.concatenate([f1, f2 + len(v1)]), camera, seed)


def test_pixels_at_a_depth_jump_are_invalid_and_a_tenth_fly_between_the_surfaces():
    cam = AZURE_NFOV
    view = step_edge(cam, 7)
    rows = (view.pixels[:, 0] > 20) & (view.pixels[:, 0] < cam.height - 20)
    cols = view.pixels[:, 1]
    edge_near, edge_far = int(cam.cx), int(cam.cx) - 1            # the columns either side of x = 0
    n_rows = cam.height - 41
    for c in (edge_near, edge_far):
        assert ((cols == c) & rows).sum() / n_rows == pytest.approx(0.10, abs=0.03)
    for c in (edge_far - 5, edge_far - 2, edge_near + 2, edge_near + 5):
        assert ((cols == c) & rows).sum() == n_rows                 # a pixel further from the jump is kept
    flying = view.points[(cols == edge_near) & rows, 2]
    assert (flying > 1.5 - 0.01).all() and (flying < 2.5 + 0.01).all()
    assert flying.mean() == pytest.approx(2.0, abs=0.1)              # uniform between the two surfaces
    stereo = step_edge(REALSENSE_D435, 8)
    assert not np.isin(stereo.pixels[:, 1], [int(REALSENSE_D435.cx) - 1, int(REALSENSE_D435.cx)]).any()


def test_stereo_loses_the_far_surface_the_second_origin_cannot_see():
    cam = REALSENSE_D435
    near, far = 1.0, 2.0
    view = step_edge(cam, 9, near, far)
    # From the second origin (baseline B along +x) the near plane's edge at x = 0 hides the far
    # plane over x in (B (1 - far / near), 0): that is B (far / near - 1) far * f / far px left of cx.
    shadow_px = cam.baseline * (far / near - 1) * cam.fx / far
    on_far = view.points[:, 2] > (near + far) / 2
    cols, rows = view.pixels[:, 1] + 0.5, view.pixels[:, 0]
    rows_ok = (rows > 20) & (rows < cam.height - 20)
    inside = on_far & rows_ok & (cols > cam.cx - shadow_px + 1.5) & (cols < cam.cx)
    assert inside.sum() == 0
    lit_cols = (cols > cam.cx - shadow_px - 12) & (cols < cam.cx - shadow_px - 2)
    lit = (on_far & rows_ok & lit_cols).sum()
    assert lit / ((cam.height - 41) * 10) > 0.97


def test_the_tof_offset_is_one_draw_per_camera_and_sequence_within_the_spec():
    draws = np.array([tof_offset_draw(0, "A", AZURE_NFOV.name, f"seq-{i}") for i in range(2000)])
    assert draws.min() < -0.99 and draws.max() > 0.99 and abs(draws.mean()) < 0.04
    assert tof_offset_draw(0, "A", AZURE_NFOV.name, "s") == tof_offset_draw(0, "A", AZURE_NFOV.name, "s")
    assert tof_offset_draw(0, "A", AZURE_NFOV.name, "s") != tof_offset_draw(0, "B", AZURE_NFOV.name, "s")
    for draw in (-1.0, 0.5, 1.0):
        view = view_of(*grid_plane([0, 0, 2.0], [0, 0, -1]), AZURE_NFOV, 3, offset_draw=draw)
        keep = central(AZURE_NFOV, view.pixels)
        bias = (view.points[keep, 2] - 2.0).mean()
        assert bias == pytest.approx(draw * (0.011 + 0.001 * 2.0), abs=0.1 * MM)   # < 11 mm + 0.1 % z


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_keypoint_errors_follow_an_ar1_across_consecutive_frames(fps):
    errors = []
    for frame in (40, 41):
        per_sequence = []
        for s in range(300):
            key = SampleKey(0, f"seq-{s}", 0, frame, fps, f"seq-{s}-f{frame}")
            truth = np.zeros((32, 3))
            est, _ = estimate_keypoints(truth, replace(RGBD, outlier_rate=0.0),
                                        keypoint_error_state(key, RGBD), np.zeros(32, bool), rng_for(0, "d", s, frame))
            per_sequence.append(est)
        errors.append(np.array(per_sequence))
    a, b = errors
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] == pytest.approx(0.9 ** (30.0 / fps), abs=0.015)
    # per-axis sigma = k x multiplier: pelvis 0.6, wrist 1.4 (k = 20 mm)
    assert a[:, 0].std() == pytest.approx(0.020 * 0.6, rel=0.08)
    assert a[:, 20].std() == pytest.approx(0.020 * 1.4, rel=0.08)


def test_a_monocular_estimate_moves_the_whole_skeleton_together():
    frames = []
    for s in range(400):
        key = SampleKey(0, f"seq-{s}", 0, 3, 30.0, f"seq-{s}")
        est, _ = estimate_keypoints(np.zeros((32, 3)), replace(MONO, outlier_rate=0.0),
                                    keypoint_error_state(key, MONO), np.zeros(32, bool), rng_for(1, s))
        frames.append(est)
    e = np.array(frames)
    # two joints share the 30 mm offset: correlation 30^2 / (30^2 + (35 x 0.6)^2) for the pelvis and a hip
    expected = 0.030 ** 2 / (0.030 ** 2 + (0.035 * 0.6) ** 2)
    assert np.corrcoef(e[:, 0].ravel(), e[:, 1].ravel())[0, 1] == pytest.approx(expected, abs=0.06)
