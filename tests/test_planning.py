"""Motion planning: IRB120 kinematics and sphere model, OMPL planning through SDF methods,
replanning around a person who raises an arm, per-scene failures, the ``plan`` command."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from baselines.base import SDFMethod
from baselines.mesh_gt import ExactGT
from benchmark.planning.clearance import FieldClearance
from benchmark.planning.execute import run_scene
from benchmark.planning.planner import interpolate, plan
from benchmark.planning.robot import LINK_CAPSULES, SphereModel, flange_positions, forward_kinematics
from benchmark.planning.scene import make_scene
from generators import protocol_version

pytest.importorskip("ompl", reason="planning needs the robot extra (pip install '.[robot]')")


@pytest.mark.parametrize("q, flange", [
    ([0, 0, 0, 0, 0, 0], (0.374, 0.0, 0.630)),                       # ABB's zero: 302 + 72 mm out, 630 mm up
    ([np.pi / 2, 0, 0, 0, 0, 0], (0.0, 0.374, 0.630)),               # J1 turns the arm to +y
    ([0, np.pi / 2, 0, 0, 0, 0], (0.340, 0.0, -0.084)),              # upper arm forward, forearm down
    ([0, 0, -np.pi / 2, 0, 0, 0], (-0.070, 0.0, 0.934)),             # forearm straight up
    ([0, 0, 0, 0, np.pi / 2, 0], (0.302, 0.0, 0.558)),               # wrist bent down
    ([0, 0, 0, 1.0, 0, 2.0], (0.374, 0.0, 0.630)),                   # J4, J6 turn about the forearm axis
])
def test_forward_kinematics_matches_hand_computed_poses(q, flange):
    np.testing.assert_allclose(flange_positions(np.array([q]))[0], flange, atol=1e-9)
    frames = forward_kinematics(np.array([q]))
    np.testing.assert_allclose(frames[0, :, :3, :3] @ np.swapaxes(frames[0, :, :3, :3], 1, 2), np.tile(np.eye(3), (7, 1, 1)),
                               atol=1e-12)


def test_spheres_cover_every_link():
    """Points drawn inside each link's capsule, at random configurations, lie in some sphere."""
    rng = np.random.default_rng(0)
    spheres = SphereModel.covering()
    q = rng.uniform(-2, 2, (5, 6))
    frames = forward_kinematics(q)
    centres = spheres.centres(q)
    for link, start, end, radius in LINK_CAPSULES:
        start, end = np.array(start), np.array(end)
        t = rng.random(2000)
        direction = rng.normal(size=(2000, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        local = start + t[:, None] * (end - start) + direction * radius * rng.random((2000, 1)) ** (1 / 3)
        for n in range(len(q)):
            world = local @ frames[n, link, :3, :3].T + frames[n, link, :3, 3]
            inside = np.linalg.norm(world[:, None] - centres[n][None], axis=2) <= spheres.radius + 1e-9
            assert inside.any(axis=1).all(), f"link {link}: a capsule point lies outside every sphere"


@pytest.fixture(scope="module")
def scene(anny_body):
    """Scene 3 of family 0: the straight joint path from start to goal clears the person by
    more than the 3 cm margin at first, and runs into the raised arm (checked in the tests
    that rely on it)."""
    return make_scene(anny_body, seed=0, index=3)


def _straight_clearance(scene, frame):
    truth = FieldClearance(ExactGT(), scene.person, SphereModel.covering(), scene.base)
    return truth.sphere_clearance(interpolate(scene.start, scene.goal, 0.02), frame).min()


def _held(person, frame, shift=(0.0, 0.0, 0.0)):
    """The person standing still in one frame, moved by ``shift`` metres."""
    keep = slice(frame, frame + 1)
    return dataclasses.replace(person, vertices=person.vertices[keep] + np.float32(shift),
                               keypoints=person.keypoints[keep] + np.float32(shift),
                               surface_points=person.surface_points[keep] + np.float32(shift), delay=0.0)


def test_without_a_person_the_path_is_straight(scene):
    far = dataclasses.replace(scene, person=_held(scene.person, 0, (50.0, 0.0, 0.0)))
    for planner in ("rrtconnect", "rrt"):
        path = plan(lambda q: np.ones(len(q), bool), scene.start, scene.goal, planner).path
        np.testing.assert_allclose(path, np.stack([scene.start, scene.goal]))
    outcome = run_scene(far, ExactGT())
    assert outcome.success and outcome.replans == 0
    np.testing.assert_allclose(outcome.path_length_rad, np.abs(scene.goal - scene.start).sum(), rtol=1e-9)


def test_a_blocking_person_forces_a_detour_the_ground_truth_confirms(scene):
    raised = scene.person.num_frames - 1
    assert _straight_clearance(scene, raised) < 0                       # the straight line runs into the arm
    blocked = dataclasses.replace(scene, person=_held(scene.person, raised))
    truth = FieldClearance(ExactGT(), blocked.person, SphereModel.covering(), blocked.base)
    result = plan(lambda q: truth.clearance(q, [0]) > 0.03, blocked.start, blocked.goal)
    assert result.path is not None and len(result.path) > 2
    outcome = run_scene(blocked, ExactGT())
    assert outcome.success and outcome.collision_steps == 0 and outcome.min_true_clearance > 0
    assert outcome.path_length_rad > 1.05 * np.abs(scene.goal - scene.start).sum()


def test_replanning_starts_when_the_arm_rises(scene):
    """The person stands at rest while the robot plans and sets off along the straight path,
    then (after 1 s) raises the arm into it: the monitor sees it coming and the robot replans."""
    raised = scene.person.num_frames - 1
    assert _straight_clearance(scene, 0) > 0.03 and _straight_clearance(scene, raised) < 0
    person = scene.person
    two = dataclasses.replace(person, vertices=person.vertices[[0, raised]], keypoints=person.keypoints[[0, raised]],
                              surface_points=person.surface_points[[0, raised]], delay=0.5, frame_period=0.5)
    outcome = run_scene(dataclasses.replace(scene, person=two), ExactGT())
    assert outcome.replans >= 1 and outcome.success, outcome.to_dict()


class _FailsMidPlan(SDFMethod):
    """Exact distances for a while, then a crash: a method's own bug in the middle of a run."""

    name = "fails-mid-plan"
    inputs = frozenset({"mesh"})

    def __init__(self, calls: int = 40, device: str = "cpu") -> None:
        super().__init__(device)
        self.calls, self._inner = calls, ExactGT()

    def prepare(self, obs):
        return self._inner.prepare(obs)

    def query(self, state, points):
        self.calls -= 1
        if self.calls < 0:
            raise RuntimeError("out of memory")
        return self._inner.query(state, points)


def test_bad_scenes_and_failing_methods_are_reported_per_scene(scene):
    outcome = run_scene(scene, _FailsMidPlan())
    assert outcome.status == "method_error" and "out of memory" in outcome.error
    pelvis = scene.person.keypoints[0, 0]
    # the person moved onto the start configuration's flange
    onto_start = flange_positions(scene.start[None], scene.base)[0] - np.array([pelvis[0], pelvis[1], 0.0])
    crowded = dataclasses.replace(scene, person=_held(scene.person, 0, (onto_start[0], onto_start[1], 0.0)))
    assert run_scene(crowded, ExactGT()).status == "start_in_collision"


class _WritesIntoPoints(ExactGT):
    name = "writes-into-points"

    def query(self, state, points):
        points *= 1.0
        return super().query(state, points)


def test_harness_errors_stop_the_run_and_method_errors_stay_the_scene_s(scene, monkeypatch):
    outcome = run_scene(scene, _WritesIntoPoints())
    assert outcome.status == "method_error" and "read-only" in outcome.error
    import benchmark.planning.execute as execute

    def broken(*args, **kwargs):
        raise KeyError("a bug in the harness")

    monkeypatch.setattr(execute, "plan", broken)
    with pytest.raises(KeyError, match="a bug in the harness"):
        run_scene(scene, ExactGT())


@pytest.mark.slow
def test_plan_command_writes_a_valid_record_and_a_picture(tmp_path, capsys):
    from benchmark.planning.run import validation_errors
    from cli import main

    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    assert main(["plan", "--method", "exact-gt,aabb", "--scenes", "1", "--public-split", "--out", str(out), "--render",
                 str(png), "--quiet"]) == 0
    record = json.loads(out.read_text())
    assert validation_errors(record) == []
    assert set(record["methods"]) == {"exact-gt", "aabb"} and len(record["scenes"]) == 1
    gt = record["scenes"][0]["results"]["exact-gt"]
    assert gt["success"] and gt["collision_steps"] == 0 and gt["sdf_points"] > 0
    from PIL import Image

    with Image.open(png) as picture:
        pixels = np.asarray(picture.convert("RGB"), dtype=float)
    assert pixels.std() > 10 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50   # drawn, not blank
    assert "| exact-gt |" in capsys.readouterr().out
    assert main(["plan", "--method", "no-such-method", "--scenes", "1", "--out", str(out)]) == 2

    from leaderboard.build import build_leaderboard

    built = build_leaderboard(tmp_path, [], tmp_path / "site")
    assert built.rendered == [out] and not built.skipped
    text = built.markdown.read_text()
    assert "## Motion planning: ABB IRB120, 1 scenes (seed 0)" in text and "| exact-gt | 3.0 cm | 100% | 0 / 0 |" in text
    assert "<td>exact-gt</td><td>3.0 cm</td><td>100%</td>" in built.page.read_text()

    gif = tmp_path / "plan.gif"
    assert main(["plan", "--method", "exact-gt", "--scenes", "1", "--public-split", "--out",
                 str(tmp_path / "gif" / "one.json"), "--render", str(gif), "--quiet"]) == 0

    with Image.open(gif) as animation:
        assert animation.n_frames > 10



def test_retreat_goes_back_along_the_trail_to_the_latest_clear_configuration():
    from benchmark.planning.execute import retreat

    trail = [np.full(6, 0.1 * k) for k in range(10)]                 # the current configuration last
    assert retreat(trail, lambda q: q[:, 0] < 0.45, depth=20) == 5     # back to 0.4: five steps
    assert retreat(trail, lambda q: q[:, 0] < 0.45, depth=3) is None   # not within reach
    assert retreat(trail[:1], lambda q: np.ones(len(q), bool), depth=3) is None


def test_the_person_can_come_from_a_dataset_sequence(small_dataset, tmp_path):
    from cli import main

    out = tmp_path / "plan.json"
    assert main(["plan", "--method", "exact-gt", "--scenes", "1", "--data", str(small_dataset), "--public-split",
                 "--out", str(out), "--quiet"]) == 0
    record = json.loads(out.read_text())
    assert record["protocol"]["person"].startswith(f"dataset synthetic {protocol_version('synthetic')} test")
    scene = record["scenes"][0]
    assert scene["sequence_id"].startswith("proc-") and scene["results"]["exact-gt"]["success"]
    assert main(["plan", "--method", "exact-gt", "--scenes", "1", "--data", str(small_dataset), "--public-split",
                 "--split", "train", "--out", str(out), "--quiet"]) == 2            # the train split stores no meshes


def test_the_robot_can_see_the_person_through_a_camera_profile(scene):
    from benchmark.planning.sensing import observe_track

    seen = observe_track(scene.person, "tof-1", scene.seed, scene.index, scene.base)
    assert seen.profile == "tof-1" and seen.observed_points.shape == scene.person.surface_points.shape
    np.testing.assert_array_equal(seen.vertices, scene.person.vertices)            # the truth stays the truth
    obs = seen.observation(0, frozenset({"keypoints", "surface_points", "cameras"}))
    assert len(obs.cameras) == 1 and obs.cameras[0].model.name == "azure-kinect-nfov"
    camera = obs.cameras[0].pose[:3, 3]
    assert np.linalg.norm(camera[:2]) < np.linalg.norm(camera[:2] - scene.person.keypoints[0, 0, :2])  # behind the robot
    # one camera sees the front: the observed points lie on the side of the body facing it
    pelvis = scene.person.keypoints[0, 0]
    towards = (camera - pelvis)[:2] / np.linalg.norm((camera - pelvis)[:2])
    assert np.mean((obs.surface_points[:, :2] - pelvis[:2]) @ towards > 0) > 0.8
    again = observe_track(scene.person, "tof-1", scene.seed, scene.index, scene.base)
    np.testing.assert_array_equal(again.observed_points, seen.observed_points)     # keyed by the scene
    assert observe_track(scene.person, "ideal", scene.seed, scene.index, scene.base) is scene.person


def test_plan_takes_calibrated_margins_under_a_camera_profile(small_dataset, tmp_path):
    from cli import main

    calibration = tmp_path / "calibration"
    assert main(["calibrate", "--method", "capsules19", "--data", str(small_dataset), "--public-split", "--observation",
                 "tof-1", "--queries", "300", "--out", str(calibration), "--quiet"]) == 0
    out = tmp_path / "plan.json"
    assert main(["plan", "--method", "exact-gt,capsules19", "--scenes", "1", "--public-split", "--observation", "tof-1", "--margin",
                 "calibrated", "--calibration", str(calibration), "--out", str(out), "--quiet"]) == 0
    record = json.loads(out.read_text())
    assert record["protocol"]["observation"] == "tof-1" and record["protocol"]["margin"] == "calibrated"
    margin = record["methods"]["capsules19"]["margin"]
    fitted = json.loads((calibration / "capsules19.json").read_text())["results"]["0.01"]
    assert margin["kind"] == "calibrated" and margin["alpha"] == 0.01 and margin["variant"] in fitted
    assert margin["fitted"]["global"] == fitted["global"]["margin_m"]
    assert record["methods"]["exact-gt"]["margin"] == {"kind": "fixed", "value_m": 0.0, "variant": None, "alpha": None,
                                                       "fitted": None, "source": None}
    assert main(["plan", "--method", "aabb", "--scenes", "1", "--public-split", "--margin", "calibrated", "--calibration",
                 str(calibration), "--observation", "tof-1", "--out", str(out), "--quiet"]) == 2   # no record for aabb
    assert main(["plan", "--method", "capsules19", "--scenes", "1", "--public-split", "--margin", "calibrated", "--calibration",
                 str(calibration), "--out", str(out), "--quiet"]) == 2    # calibrated under tof-1, not ideal


def test_a_scene_s_executed_path_is_drawn(scene, tmp_path):
    from PIL import Image

    from pictures.planning import render_runs

    out = render_runs(scene, {"exact-gt": run_scene(scene, ExactGT())}, tmp_path / "scene.png", snapshots=2)
    with Image.open(out) as picture:
        pixels = np.asarray(picture.convert("RGB"), dtype=float)
    assert pixels.std() > 10                                              # drawn, not blank
