"""Methods outside Python: ``export-queries`` writes an evaluation's inputs (no ground truth),
a C++ method answers them, ``evaluate --predictions`` scores its values into an offline record
(untimed, self-reported) that ``verify`` recomputes and the leaderboard shows apart."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from benchmark.offline import read_queries_meta
from dataset.frames import load_eval_set

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


@pytest.fixture(scope="module")
def queries(small_dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("offline") / "queries.npz"
    done = _cli("export-queries", "--data", small_dataset, "--observation", "tof-1", "--frames", "4", "--queries", "300",
                "--out", out)
    assert done.returncode == 0, done.stderr
    return out


def test_the_queries_file_holds_the_inputs_and_no_answer(small_dataset, queries):
    data = load_eval_set(small_dataset, frames=4, queries=300, observation="tof-1")
    with np.load(queries) as z:
        stored = {k: z[k] for k in z.files}
    assert "sdf" not in stored and "vertices" not in stored
    meta = json.loads(str(stored["meta"][0]))
    assert meta["dataset"] == data.dataset and (meta["frames"], meta["queries_per_frame"], meta["seed"]) == (4, 300, 0)
    assert read_queries_meta(queries) == meta
    assert list(stored["sample_ids"]) == data.sample_ids
    for key in ("query_points", "keypoints", "keypoint_confidence", "surface_points"):
        np.testing.assert_array_equal(stored[key], getattr(data, key))
    assert stored["camera_poses"].shape == (4, 1, 4, 4) and stored["camera_intrinsics"].shape == (4, 1, 8)
    np.testing.assert_array_equal(stored["camera_poses"][2, 0], data.cameras[2][0].pose)
    assert stored["camera_intrinsics"][0, 0, 6] == data.cameras[0][0].model.width


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("g++") is None, reason="the C++ example needs g++")
def test_a_cpp_method_is_scored_verified_and_shown_apart(small_dataset, queries, tmp_path):
    binary = tmp_path / "sphere_cloud"
    built = subprocess.run(["g++", "-O2", "-std=c++17", "-o", str(binary), str(ROOT / "examples/cpp/sphere_cloud.cpp")],
                           capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr
    ran = subprocess.run([str(binary), str(queries), str(tmp_path / "pred.npy")], capture_output=True, text=True,
                         timeout=300)
    assert ran.returncode == 0, ran.stderr
    pred = np.load(tmp_path / "pred.npy")
    with np.load(queries) as z:
        expected = np.stack([cKDTree(s).query(q)[0] - 0.04 for q, s in zip(z["query_points"], z["surface_points"])])
    np.testing.assert_allclose(pred, expected, atol=1e-6)          # the C++ answers are the README's SphereCloud's

    results = tmp_path / "results"
    done = _cli("evaluate", "--predictions", tmp_path / "pred.npy", "--queries-file", queries, "--method",
                "sphere-cloud-cpp", "--inputs", "surface_points", "--data", small_dataset, "--out",
                results / "sphere-cloud-cpp.json")
    assert done.returncode == 0, done.stderr
    record = json.loads((results / "sphere-cloud-cpp.json").read_text())
    assert record["offline"]["timed"] is False and record["offline"]["self_reported"] is True
    assert record["timing"] is None and record["method"]["track"] == "sensor"
    assert record["dataset"]["frames"] == 4 and record["dataset"]["observation"] == "tof-1"
    verified = _cli("verify", results / "sphere-cloud-cpp.json", "--data", small_dataset)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    built = _cli("leaderboard", "--results", results, "--data", small_dataset, "--out", tmp_path / "site")
    assert built.returncode == 0, built.stderr
    board = (tmp_path / "site" / "LEADERBOARD.md").read_text()
    assert "offline: untimed, self-reported" in board and "| `sphere-cloud-cpp` |" in board
    assert "offline, self-reported" in board and "sensor track" not in board


@pytest.mark.slow
def test_bad_predictions_are_refused_in_one_line(small_dataset, queries, tmp_path):
    base = ("evaluate", "--queries-file", queries, "--data", small_dataset, "--out", tmp_path / "r.json")
    cases = [(np.zeros((4, 299), np.float32), "sphere", "holds (4, 299) float32; the queries file asks (4, 300)"),
             (np.full((4, 300), np.nan, np.float32), "sphere", "1200 values are NaN or infinite"),
             (np.zeros((4, 300), np.float32), "skelshell", "names your one method, not a registered one")]
    for k, (pred, name, message) in enumerate(cases):
        np.save(tmp_path / f"p{k}.npy", pred)
        done = _cli(*base, "--predictions", tmp_path / f"p{k}.npy", "--method", name)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert message in done.stderr
    assert not (tmp_path / "r.json").exists()
    other = _cli("evaluate", "--predictions", tmp_path / "p0.npy", "--method", "sphere", "--data", small_dataset,
                 "--out", tmp_path / "r.json")
    assert other.returncode == 2 and "--predictions and --queries-file go together" in other.stderr


@pytest.mark.slow
def test_a_ros2_bag_round_trips_and_its_answers_are_scored(small_dataset, tmp_path):
    """``export-queries --bag``: the rosbags reader finds every topic once per frame, the clouds,
    keypoints and camera poses of the queries file, the frames of a take stamped at the frame rate
    and played in time order; a node that answers the bag's queries (here the README's
    SphereCloud on the bag's points), its rows put in the queries file's order by sample id, is
    scored."""
    from benchmark.ros_bag import TOPICS, read_bag

    queries, bag = tmp_path / "q.npz", tmp_path / "bag"
    done = _cli("export-queries", "--data", small_dataset, "--observation", "tof-2", "--frames", "20", "--queries", "200",
                "--out", queries, "--bag", bag, "--fps", "30")
    assert done.returncode == 0, done.stderr
    messages = read_bag(bag)
    with np.load(queries) as z:
        stored = {k: z[k] for k in z.files}
    frames = len(stored["sample_ids"])
    assert all(len(messages[t]) == frames for t in TOPICS)
    row = {s: f for f, s in enumerate(stored["sample_ids"])}
    played = [row[s] for _, s in messages["/humansdf/sample"]]
    assert sorted(played) == list(range(frames))
    for m, f in enumerate(played):
        np.testing.assert_array_equal(messages["/humansdf/queries"][m][1], stored["query_points"][f])
        np.testing.assert_array_equal(messages["/humansdf/points"][m][1], stored["surface_points"][f])
        kp = messages["/humansdf/keypoints"][m][1]
        np.testing.assert_array_equal(kp[:, :3], stored["keypoints"][f])
        np.testing.assert_array_equal(kp[:, 3], stored["keypoint_confidence"][f])
        poses = messages["/tf"][m][1]
        assert sorted(poses) == ["camera_0", "camera_1"]
        for k in range(2):
            np.testing.assert_allclose(poses[f"camera_{k}"], stored["camera_poses"][f, k], atol=1e-6)
    stamps = [t for t, _ in messages["/humansdf/queries"]]
    assert stamps == sorted(stamps) and len(set(stamps)) == frames     # one instant per frame, played in order
    answers = np.zeros((frames, 200), np.float32)
    for (_, points), (_, asked), f in zip(messages["/humansdf/points"], messages["/humansdf/queries"], played):
        answers[f] = cKDTree(points).query(asked)[0] - 0.04
    np.save(tmp_path / "pred.npy", answers)
    scored = _cli("evaluate", "--predictions", tmp_path / "pred.npy", "--queries-file", queries, "--method", "ros-node",
                  "--inputs", "surface_points", "--data", small_dataset, "--out", tmp_path / "ros-node.json")
    assert scored.returncode == 0, scored.stderr
    assert json.loads((tmp_path / "ros-node.json").read_text())["offline"]["self_reported"] is True


def test_a_take_s_frames_are_stamped_at_its_frame_rate_and_takes_follow_each_other():
    """Frames of two takes interleaved (as a split stores them: frame by frame, variant by variant):
    within a take the stamps are ``frame_index / fps`` apart; the second take starts after the first
    ends, :data:`benchmark.ros_bag.SEQUENCE_GAP_S` later."""
    from benchmark.ros_bag import SEQUENCE_GAP_S, frame_times

    takes = ["a v0", "a v1", "a v0", "a v1", "a v0"]
    t = frame_times(takes, [0, 0, 42, 42, 84], 30.0)
    assert t[2] - t[0] == pytest.approx(42 / 30) and t[4] - t[0] == pytest.approx(84 / 30)
    assert t[3] - t[1] == pytest.approx(42 / 30)
    assert t[1] == pytest.approx(t[0] + 84 / 30 + SEQUENCE_GAP_S)          # after take a v0's last frame
    assert len(set(t)) == 5
