"""The sensor model on a body: what one camera sees of it, the rig, the keypoint estimators'
error, and the observation arrays a dataset stores (the physics against the published figures:
``test_sensor_physics.py``)."""

from __future__ import annotations

import json
from dataclasses import replace

import numba as nb
import numpy as np
import pytest

from baselines.geometry import fill_missing_keypoints
from core.seeds import rng_for
from generators.mesh_bvh import TriangleBVH, _ray_triangle
from generators.sensors.checks import expected_mpjpe, keypoint_mpjpe, plane, seen_fraction
from generators.sensors.depth import RayCaster, depth_view
from generators.sensors.keypoints import estimate_keypoints, nearest_distance
from generators.sensors.observe import SampleKey, observe
from generators.sensors.profiles import AZURE_NFOV, MONO, PROFILES, RGBD
from generators.sensors.rig import camera_poses, rig_draw


def test_depth_is_rounded_to_millimetres_and_range_limited():
    vertices, faces = plane(4.5)                     # past the Azure's 3.86 m
    view = depth_view(RayCaster(vertices, faces), AZURE_NFOV, np.eye(4), rng_for(0, "far"))
    assert view.hit_pixels > 0 and view.valid_pixels == 0
    vertices, faces = plane(1.5)
    view = depth_view(RayCaster(vertices, faces), AZURE_NFOV, np.eye(4), rng_for(0, "near"))
    z = view.points[:, 2]
    assert np.allclose(z * 1000, np.round(z * 1000), atol=1e-6)


@pytest.fixture(scope="module")
def posed(anny_body):
    from generators.motion import procedural_sequence

    motion = procedural_sequence(0, 4, 0)
    batch = anny_body.pose(motion.poses[:1], motion.trans[:1], np.zeros((1, len(anny_body.shape_labels))),
                           np.array([np.nan]))
    v, k = batch.vertices[0].astype(np.float64), batch.keypoints[0].astype(np.float64)
    v[:, 2] -= v[:, 2].min()
    k[:, 2] -= batch.vertices[0][:, 2].min()
    return v, anny_body.faces, k


def test_one_view_sees_one_side_of_the_body_and_two_see_more(posed):
    vertices, faces, keypoints = posed
    poses = camera_poses(keypoints, rig_draw(0, "seq"))
    one = seen_fraction(vertices, faces, [poses["A"]], AZURE_NFOV)
    two = seen_fraction(vertices, faces, [poses["A"], poses["B"]], AZURE_NFOV)
    assert 0.25 < one < 0.5, one           # one side, less what the limbs hide
    assert one + 0.1 < two < 0.85, two


def test_rig_places_the_person_as_the_spec_does(posed):
    _, _, keypoints = posed
    for s in range(20):
        draw = rig_draw(s, "seq")
        poses = camera_poses(keypoints, draw)
        a, b = poses["A"][:3, 3], poses["B"][:3, 3]
        pelvis = keypoints[0]
        assert 0.8 <= draw.base_distance <= 1.6 and abs(draw.bearing) <= np.radians(45)
        assert 1.8 <= a[2] <= 2.2 and 2.0 <= b[2] <= 2.4
        assert 1.4 < np.linalg.norm((a - pelvis)[:2]) < 3.0
        assert 1.5 < np.linalg.norm((b - pelvis)[:2]) < 2.5
        down = np.degrees(np.arcsin(-poses["A"][2, 2]))          # the optical axis below the horizon
        assert 5 < down < 45, down                                 # ~25 deg, by distance and jitter


def test_keypoint_error_matches_its_model_and_lands_where_the_spec_puts_it():
    rgbd, mono = keypoint_mpjpe(RGBD), keypoint_mpjpe(MONO)
    assert abs(rgbd - expected_mpjpe(RGBD)) / expected_mpjpe(RGBD) < 0.05
    assert abs(mono - expected_mpjpe(MONO)) / expected_mpjpe(MONO) < 0.05
    assert 0.030 < rgbd < 0.050, rgbd               # RGB-D body tracking: ~35-40 mm
    assert 0.050 < keypoint_mpjpe(MONO, root_relative=True) < 0.100    # MeTRAbs on 3DPW: 61.9 mm root-relative
    assert mono > 1.5 * rgbd


def test_occluded_joints_get_low_confidence_and_missing_ones_are_nan():
    truth = np.zeros((32, 3))
    occluded = np.zeros(32, bool)
    occluded[:16] = True
    confidences, nan_rows = [], []
    for f in range(200):
        est, conf = estimate_keypoints(truth, RGBD, np.zeros((33, 3)), occluded, rng_for(2, f))
        confidences.append(conf)
        nan_rows.append(np.isnan(est).any(axis=1))
    conf, nan = np.array(confidences), np.array(nan_rows)
    assert np.array_equal(nan, conf == 0)
    assert (conf[:, 16:] == 1).all()
    assert 0.25 < (conf[:, :16] == 0).mean() < 0.35 and set(np.unique(conf[:, :16])) == {0.0, 0.3}


def test_observe_is_deterministic_and_shares_camera_a_across_tof_profiles(posed):
    vertices, faces, keypoints = posed
    key = SampleKey(0, "seq", 0, 12, 30.0, "seq-f0012-v0")
    first = observe(tuple(PROFILES), vertices, faces, keypoints, key)
    again = observe(tuple(PROFILES), vertices, faces, keypoints, key)
    assert set(first) == {"tof-1", "tof-2", "stereo-1", "tof-1-mono"}
    for name in first:
        for k in first[name]:
            assert np.array_equal(first[name][k], again[name][k], equal_nan=True)
    assert first["tof-1"]["valid_pixels"][0] == first["tof-2"]["valid_pixels"][0] == first["tof-1-mono"]["valid_pixels"][0]
    assert first["tof-2"]["camera_poses"].shape == (2, 4, 4)
    other = observe(("tof-1",), vertices, faces, keypoints, replace(key, sample_id="seq-f0012-v1"))
    assert not np.array_equal(other["tof-1"]["surface_points"], first["tof-1"]["surface_points"])
    cloud = first["tof-1"]["surface_points"]
    assert cloud.shape == (2048, 3) and np.isfinite(cloud).all()
    # the points lie on the side camera A faces: nearer to it than the body's centre
    a = first["tof-1"]["camera_poses"][0, :3, 3]
    assert np.median(np.linalg.norm(cloud - a, axis=1)) < np.linalg.norm(vertices.mean(axis=0) - a)


def test_fill_missing_keypoints_uses_the_nearest_present_ancestor(posed):
    _, _, keypoints = posed
    kp = keypoints.copy()
    kp[[20, 22, 0]] = np.nan                        # left wrist, a left-hand landmark, the pelvis
    filled = fill_missing_keypoints(kp)
    assert np.array_equal(filled[20], kp[18]) and np.array_equal(filled[22], kp[18])
    assert np.isfinite(filled).all()
    with pytest.raises(ValueError):
        fill_missing_keypoints(np.full((32, 3), np.nan))


def test_a_dataset_stores_every_profile_and_validate_checks_them(small_dataset, tmp_path):
    import shutil

    from core.files import file_sha256, npz_bytes
    from dataset.validate import validate_dataset

    card = json.loads((small_dataset / "dataset.json").read_text())
    assert card["config"]["observations"] == list(PROFILES)
    assert set(card["observations"]) == set(PROFILES)
    shard = next(iter(card["shards"]))
    with np.load(small_dataset / shard) as z:
        names = set(z.files)
        conf, kp = z["tof-1/keypoint_confidence"], z["tof-1/keypoints"]
    for profile in ("tof-1", "tof-2", "stereo-1", "tof-1-mono"):
        assert {f"{profile}/{a}" for a in ("surface_points", "keypoints", "keypoint_confidence", "camera_poses",
                                            "valid_pixels")} <= names
    assert np.array_equal(np.isnan(kp).any(axis=-1), conf == 0)
    broken = tmp_path / "ds"
    shutil.copytree(small_dataset, broken)
    with np.load(broken / shard) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["tof-2/surface_points"][0, 0, 0] = np.nan
    arrays["stereo-1/keypoint_confidence"] = arrays["stereo-1/keypoint_confidence"][:, :31]
    (broken / shard).write_bytes(npz_bytes(arrays))
    card["shards"][shard] = file_sha256(broken / shard)
    from generators.identity import content_hash
    card["content_hash"] = content_hash(card)
    (broken / "dataset.json").write_text(json.dumps(card))
    problems = validate_dataset(broken)
    assert any("tof-2/surface_points holds 1 NaN" in p for p in problems), problems
    assert any("stereo-1/keypoint_confidence has shape" in p for p in problems), problems


@nb.njit(cache=False)
def _blocked_by_any_triangle(origin, targets, clearance, tri):
    """The definition: some triangle meets the segment short of ``clearance`` (every pair tested)."""
    out = np.zeros(len(targets), np.bool_)
    for i in range(len(targets)):
        dx, dy, dz = targets[i, 0] - origin[0], targets[i, 1] - origin[1], targets[i, 2] - origin[2]
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        dx, dy, dz = dx / length, dy / length, dz / length
        for t in range(len(tri)):
            at = _ray_triangle(origin[0], origin[1], origin[2], dx, dy, dz, tri[t, 0], tri[t, 1], tri[t, 2])
            if 0.0 < at < length - clearance:
                out[i] = True
                break
    return out


def test_the_stereo_line_of_sight_is_the_test_of_every_triangle(posed):
    """The projected grid of ``TriangleBVH.blocked`` skips only pairs that cannot meet: the same
    answer as testing every triangle, from a camera's second origin, and from a point beside
    the body, where triangles and targets lie behind the origin."""
    vertices, faces, keypoints = posed
    tri = vertices[faces]
    bvh = TriangleBVH(tri)
    g = np.random.default_rng(3)
    targets = np.concatenate([vertices[g.choice(len(vertices), 1500, replace=False)],
                              keypoints + g.normal(0, 0.3, keypoints.shape), g.uniform(-1, 2, (300, 3))])
    pose = camera_poses(keypoints, rig_draw(0, "seq"))["A"]
    beside = vertices[np.argmax(vertices[:, 0])] + [0.02, 0.0, 0.0]
    for origin in (pose[:3, 3] + 0.05 * pose[:3, 0], beside):
        got = bvh.blocked(origin, targets, 0.002)
        want = _blocked_by_any_triangle(origin, targets, 0.002, bvh.tri)
        assert np.array_equal(got, want) and 0.05 < want.mean() < 0.95, want.mean()


def test_nearest_distance_is_the_k_d_trees_to_the_bit(posed):
    from scipy.spatial import cKDTree

    vertices, _, keypoints = posed
    assert np.array_equal(nearest_distance(keypoints, vertices), cKDTree(vertices).query(keypoints, k=1)[0])
    assert np.isinf(nearest_distance(keypoints, np.zeros((0, 3)))).all()


def test_the_sensor_bench_measures_each_camera_profile_on_a_posed_body():
    from benchmark.profilers.sensors import run_sensor_bench

    bench = run_sensor_bench(bodies=1)
    cameras = [name for name, profile in PROFILES.items() if profile.cameras]
    assert set(bench["seen_fraction"]) == set(cameras) and all(0 < f["mean"] < 1 for f in bench["seen_fraction"].values())
    assert all(0.5 < p["ratio"] < 2 for p in bench["planes"])             # the simulated noise follows its formula
    assert bench["observe_ms_per_sample"]["median"] > 0
