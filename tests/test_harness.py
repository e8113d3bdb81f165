"""The evaluation harness on a real small dataset: ground truth alignment, input hiding,
plugins, failures, records and predictions, CLI errors."""

import dataclasses
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from benchmark.evaluate import EvalConfig, evaluate_methods
from benchmark.harness.records import validation_errors, write_result
from benchmark.harness.runner import Isolation
from core.errors import UserError
from core.metrics import evaluate_predictions
from dataset.frames import load_eval_set

REPO = Path(__file__).resolve().parent.parent
FAST = EvalConfig(sizes=(200,), warmup=0, runs=3, budget_s=None)

PLUGIN = textwrap.dedent('''
    import numpy as np
    from baselines.base import SDFMethod


    class SensorSpy(SDFMethod):
        """Fails unless it gets exactly the sensor inputs; answers the distance to the pelvis minus 0.5."""
        name = "sensor-spy"
        inputs = frozenset({"keypoints", "surface_points"})

        def prepare(self, obs):
            if obs.mesh is not None:
                raise RuntimeError("a sensor-track method was given the mesh")
            if obs.keypoints is None or obs.surface_points is None:
                raise RuntimeError("declared inputs are missing")
            return obs.keypoints[0]

        def query(self, state, points):
            return (np.linalg.norm(points - state, axis=1) - 0.5).astype(np.float32)


    class CameraSpy(SDFMethod):
        """Answers the distance to the first observed point minus 0.1; fails unless it gets
        the cameras it declared and the keypoint confidences."""
        name = "camera-spy"
        inputs = frozenset({"keypoints", "surface_points", "cameras"})

        def prepare(self, obs):
            if obs.cameras is None or obs.keypoint_confidence is None or obs.keypoint_confidence.shape != (32,):
                raise RuntimeError("cameras or keypoint confidences are missing")
            return obs.surface_points[0]

        def query(self, state, points):
            return (np.linalg.norm(points - state, axis=1) - 0.1).astype(np.float32)


    class OracleSpy(SensorSpy):
        name = "oracle-spy"
        inputs = frozenset({"mesh"})

        def prepare(self, obs):
            if obs.mesh is None or obs.keypoints is not None:
                raise RuntimeError("an oracle-only method must get the mesh and nothing else")
            return obs.mesh.vertices.mean(axis=0)


    class WrongShape(SensorSpy):
        def query(self, state, points):
            return np.zeros((len(points), 1), np.float32)


    class Nan(SensorSpy):
        def query(self, state, points):
            out = np.zeros(len(points), np.float32)
            out[3] = np.nan
            return out


    class Raises(SensorSpy):
        def prepare(self, obs):
            raise RuntimeError("boom")


    class Recentres(SensorSpy):
        """Moves the points it is given in place: the harness's arrays must refuse it."""
        def query(self, state, points):
            points -= state
            return (np.linalg.norm(points, axis=1) - 0.5).astype(np.float32)


    class Recorder(SensorSpy):
        """Remembers every frame it is prepared on and every batch of points it is asked."""
        prepared, batches = [], []

        def prepare(self, obs):
            Recorder.prepared.append(obs.keypoints.tobytes())
            return super().prepare(obs)

        def query(self, state, points):
            Recorder.batches.append((state.tobytes(), points.copy()))
            return super().query(state, points)


    class TrainedOnTest(SensorSpy):
        """A learned method whose training data is the split it will be scored on."""
        identity = None

        def training_data(self):
            return TrainedOnTest.identity
''')


@pytest.fixture()
def plugin(tmp_path, monkeypatch):
    """A plugin package installed into a temporary site directory (module + dist-info with an
    entry point in group humansdf.methods)."""
    (tmp_path / "humansdf_test_plugin.py").write_text(PLUGIN)
    info = tmp_path / "humansdf_test_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: humansdf-test-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[humansdf.methods]\nsensor-spy = humansdf_test_plugin:SensorSpy\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


@pytest.fixture(scope="module")
def eval_set(small_dataset):
    return load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0)


def test_frames_and_queries_are_chosen_by_seed(small_dataset, eval_set):
    again = load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0)
    assert again.sample_ids == eval_set.sample_ids
    np.testing.assert_array_equal(again.query_points, eval_set.query_points)
    other = load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=1)
    assert other.sample_ids != eval_set.sample_ids or not np.array_equal(other.query_points, eval_set.query_points)
    counts = np.bincount(eval_set.stratum[0], minlength=3)
    assert counts.tolist() == [100, 40, 60]   # the stored 50/20/30 shares


@pytest.mark.slow
def test_frames_align_and_sensor_spy_never_sees_the_mesh(eval_set, plugin):
    results = evaluate_methods(["trimesh-gt", "sensor-spy", "humansdf_test_plugin:OracleSpy"], eval_set, FAST)
    by_name = {r.name: r for r in results}
    assert all(r.ok for r in results), [r.record["error"] for r in results]
    # An independent engine (trimesh's closest point and ray test) on the meshes the harness
    # hands out agrees with the stored ground truth: frames, meshes and queries are aligned.
    ref = by_name["trimesh-gt"].record["metrics"]["overall"]
    assert ref["mae"] < 1e-4 and ref["sign_accuracy"] > 0.99
    # The sensor spy answers |q - pelvis| - 0.5 from the keypoints it was given: exactly that
    # for every frame's own keypoints and queries.
    want = np.linalg.norm(eval_set.query_points - eval_set.keypoints[:, :1], axis=2) - 0.5
    np.testing.assert_allclose(by_name["sensor-spy"].predictions, want, rtol=1e-6)
    assert by_name["sensor-spy"].record["method"]["track"] == "sensor"
    assert by_name["humansdf_test_plugin:OracleSpy"].record["method"]["track"] == "oracle"


def test_a_camera_profile_gives_its_own_points_cameras_and_confidences(small_dataset, eval_set, plugin):
    from generators.sensors.profiles import PROFILES

    tof2 = load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0, observation="tof-2")
    assert tof2.sample_ids == eval_set.sample_ids                       # same frames and queries, other inputs
    np.testing.assert_array_equal(tof2.query_points, eval_set.query_points)
    assert not np.array_equal(tof2.surface_points, eval_set.surface_points)
    assert all(len(c) == 2 for c in tof2.cameras) and eval_set.cameras == ((),) * 4
    assert tof2.cameras[0][0].model == PROFILES["tof-2"].cameras[0][1]
    obs = tof2.observation(0, frozenset({"keypoints", "surface_points", "cameras"}))
    assert obs.cameras[0].pose.shape == (4, 4) and not obs.cameras[0].pose.flags.writeable
    assert obs.keypoint_confidence.shape == (32,)
    assert tof2.observation(0, frozenset({"keypoints"})).cameras is None    # undeclared: not given
    results = evaluate_methods(["humansdf_test_plugin:CameraSpy"], tof2, FAST)
    assert results[0].ok, results[0].record["error"]
    want = np.linalg.norm(tof2.query_points - tof2.surface_points[:, :1], axis=2) - 0.1
    np.testing.assert_allclose(results[0].predictions, want, rtol=1e-5)
    assert results[0].record["dataset"]["observation"] == "tof-2"
    with pytest.raises(UserError, match="no observation 'sonar'"):
        load_eval_set(small_dataset, queries=200, observation="sonar")


def test_a_method_that_writes_into_its_inputs_fails_alone(eval_set, plugin):
    before = {k: getattr(eval_set, k).copy() for k in ("keypoints", "surface_points", "query_points", "sdf")}
    results = evaluate_methods(["humansdf_test_plugin:Recentres", "sensor-spy"], eval_set, FAST)
    assert not results[0].ok and "read-only" in results[0].record["error"]
    assert results[1].ok
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(eval_set, k), v)
    want = np.linalg.norm(eval_set.query_points - eval_set.keypoints[:, :1], axis=2) - 0.5
    np.testing.assert_allclose(results[1].predictions, want, rtol=1e-6)


def test_timing_shows_each_frame_once_on_fresh_points_and_scores_what_it_timed(eval_set, plugin):
    """One pass: every frame prepared once (no repeat to memoise), its stored queries asked once
    (the scored answer) among timed calls on points never asked before, and every timed answer
    checked against the exact ground truth."""
    import humansdf_test_plugin as mod

    mod.Recorder.prepared.clear()
    mod.Recorder.batches.clear()
    config = EvalConfig(sizes=(300, 700), warmup=1, runs=5, budget_s=None, isolation=Isolation("none"))  # in-process: the test reads the plugin's memory
    record = evaluate_methods(["humansdf_test_plugin:Recorder"], eval_set, config)[0].record
    frames = len(eval_set.sample_ids)
    assert len(mod.Recorder.prepared) == frames == len(set(mod.Recorder.prepared))
    by_size = {n: [b for _, b in mod.Recorder.batches if len(b) == n] for n in (300, 700)}
    assert [len(v) for v in by_size.values()] == [frames, frames]            # 1 warm-up + 3 timed each: one per frame
    points = np.concatenate([b for _, b in mod.Recorder.batches])
    assert len(np.unique(points, axis=0)) == len(points)                    # no point is ever asked twice
    stored = [b for _, b in mod.Recorder.batches if len(b) == eval_set.sdf.shape[1]]
    assert len(stored) == frames                                            # the scored queries, once per frame
    t = record["timing"]
    assert t["frames"] == frames == 4 and t["query"]["300"]["runs"] == 3 and t["prepare"]["warmup"] == 1
    assert t["check"]["points"] == 2 * frames * 64 and t["check"]["ok"]      # warm-up answers are checked too


@pytest.mark.slow
def test_the_budget_never_cuts_the_reference_below_three_runs(eval_set):
    config = EvalConfig(sizes=(200, 400), warmup=1, runs=100, budget_s=1e-9)
    t = evaluate_methods(["trimesh-gt"], eval_set, config)[0].record["timing"]
    assert [t["query"][n]["runs"] for n in ("200", "400")] == [3, 3] and t["prepare"]["runs"] == 3
    assert t["query"]["200"]["warmup"] == 1


def test_a_method_that_says_it_trained_on_the_test_split_is_refused(small_dataset, eval_set, plugin):
    """What a method declares of itself can only add a refusal (tests/test_isolation.py: the
    training record bound to its checkpoint decides). In-process, as the test sets the claim."""
    import humansdf_test_plugin as mod

    from dataset.reader import split_identity

    inside = dataclasses.replace(FAST, isolation=Isolation("none"))
    mod.TrainedOnTest.identity = split_identity(small_dataset, "test")
    with pytest.raises(UserError, match="may not be scored on this split: it was trained on 3 of the 3 sequences"):
        evaluate_methods(["humansdf_test_plugin:TrainedOnTest"], eval_set, inside)
    mixed = evaluate_methods(["humansdf_test_plugin:TrainedOnTest", "aabb"], eval_set, inside)
    assert not mixed[0].ok and "may not be scored" in mixed[0].record["error"] and mixed[1].ok
    # Its own train split shares no subject with test: allowed.
    mod.TrainedOnTest.identity = split_identity(small_dataset, "train")
    assert evaluate_methods(["humansdf_test_plugin:TrainedOnTest"], eval_set, inside)[0].ok


def test_bad_methods_fail_with_their_frame_and_the_run_goes_on(eval_set, plugin):
    names = [f"humansdf_test_plugin:{c}" for c in ("WrongShape", "Nan", "Raises")] + ["no-such-method", "aabb"]
    results = evaluate_methods(names, eval_set, FAST)
    errors = [r.record["error"] for r in results[:4]]
    assert [r.ok for r in results] == [False] * 4 + [True]
    named = [e.split("frame ")[1].split(":")[0] for e in errors[:3]]     # the first frame of the run's drawn order
    assert all(n in eval_set.sample_ids for n in named) and len(set(named)) == 1
    assert "shape (200, 1)" in errors[0] and "NaN" in errors[1] and "RuntimeError: boom" in errors[2]
    assert "unknown method 'no-such-method'" in errors[3]
    for r in results:
        assert validation_errors(r.record) == []


@pytest.mark.slow
def test_records_validate_and_predictions_reproduce_the_metrics(eval_set, tmp_path):
    results = evaluate_methods(["trimesh-gt", "nearest-point-wn"], eval_set, FAST)
    for r in results:
        written = write_result(tmp_path / f"{r.name}.json", r.record, r.predictions, eval_set)
        record = json.loads((tmp_path / f"{r.name}.json").read_text())
        assert record == json.loads(json.dumps(written))
        assert validation_errors(record) == []
        with np.load(tmp_path / record["predictions"]["file"]) as z:
            assert z["sample_ids"].tolist() == eval_set.sample_ids
            recomputed = evaluate_predictions(z["pred"], z["sdf"], z["stratum"], eval_set.groups(), 0)
        assert json.loads(json.dumps(recomputed)) == record["metrics"]
        lo, hi = record["metrics"]["overall"]["ci95"]["mae"]
        assert lo <= record["metrics"]["overall"]["mae"] <= hi
        timing = record["timing"]
        assert timing["clock"] == "perf_counter_ns" and timing["query"]["200"]["runs"] == 3
    wn, ref = results[1].record, results[0].record
    assert wn["speedup"]["reference"] == "trimesh-gt"
    assert wn["speedup"]["query"]["200"] == pytest.approx(
        ref["timing"]["query"]["200"]["median_ms"] / wn["timing"]["query"]["200"]["median_ms"])
    assert wn["speedup"]["reference_timing"]["query"]["200"]["runs"] == 3
    assert ref["speedup"]["query"]["200"] == 1.0


@pytest.mark.slow
def test_methods_evaluated_side_by_side_give_the_records_of_one_at_a_time(eval_set):
    """``jobs=2`` runs two workers at once and hands the results over in the order asked, each
    the same record and predictions as one at a time; with timing, or in-process, it is refused."""
    names = ["capsules19", "aabb", "nearest-point", "nope"]
    untimed = dataclasses.replace(FAST, timing=False)
    handed = []
    one = evaluate_methods(names, eval_set, untimed)
    two = evaluate_methods(names, eval_set, dataclasses.replace(untimed, jobs=2),
                           on_result=lambda r: handed.append(r.name))
    assert handed == [r.name for r in two] == names
    for a, b in zip(one, two):
        assert a.ok == b.ok and a.record.get("error") == b.record.get("error")
        assert a.record.get("metrics") == b.record.get("metrics")
        assert (a.predictions is None and b.predictions is None) or np.array_equal(a.predictions, b.predictions)
    assert not two[-1].ok and "unknown method 'nope'" in two[-1].record["error"]
    with pytest.raises(UserError, match="--jobs above 1 needs --no-timing"):
        dataclasses.replace(FAST, jobs=2)
    with pytest.raises(UserError, match="use --isolation sandbox or process"):
        dataclasses.replace(untimed, jobs=2, isolation=Isolation("none"))


def _cli(*args):
    return subprocess.run([sys.executable, str(REPO / "cli.py"), *args], capture_output=True, text=True, cwd=REPO)


@pytest.mark.slow
def test_cli_evaluate_writes_records_and_table(small_dataset, tmp_path):
    out = tmp_path / "results"
    r = _cli("evaluate", "--method", "exact-gt,aabb", "--data", str(small_dataset), "--public-split", "--frames", "4",
             "--queries", "100", "--sizes", "100", "--warmup", "1", "--runs", "3", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "exact-gt" in r.stdout and "aabb" in r.stdout and "prepare ms" in r.stdout
    for name in ("exact-gt", "aabb"):
        assert validation_errors(json.loads((out / f"{name}.json").read_text())) == []
        assert (out / f"{name}.npz").exists()


@pytest.mark.slow
def test_cli_evaluate_user_errors_are_one_line(small_dataset, tmp_path):
    cases = [
        (["--method", "nope"], "unknown method 'nope'"),
        (["--method", "aabb", "--param", "size=3"], "has no parameter 'size'"),
        (["--method", "aabb", "--split", "holdout", "--public-split"], "split 'holdout'"),
        (["--method", "aabb", "--split", "val"], "a withheld draw is a test split; add --public-split"),
        (["--method", "aabb", "--frames", "3"], "timing shows each frame once: it needs at least --warmup + 3"),
        (["--method", "aabb", "--queries", "100000"], "--queries must be between"),
        (["--method", "aabb", "--runs", "2"], "--runs must be at least 3"),
        (["--method", "aabb", "--jobs", "2"], "--jobs above 1 needs --no-timing"),
        (["--method", "aabb", "--jobs", "0", "--no-timing"], "--jobs must be at least 1"),
    ]
    if not __import__("torch").cuda.is_available():
        cases.append((["--method", "aabb", "--device", "cuda"], "no CUDA GPU"))
    for extra, message in cases:
        public = [] if "--split" in extra or "--frames" in extra else ["--public-split"]
        r = _cli("evaluate", "--data", str(small_dataset), "--out", str(tmp_path / "r.json"), "--queries", "100",
                 *public, *extra)
        assert r.returncode == 2, (extra, r.stderr)
        assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_cli_refuses_a_dataset_that_fails_validation(small_dataset, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(small_dataset, broken)
    shard = sorted((broken / "shards").glob("test-*.npz"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    r = _cli("evaluate", "--method", "aabb", "--data", str(broken), "--out", str(tmp_path / "r.json"))
    assert r.returncode == 2 and "fails validation" in r.stderr and "sha256" in r.stderr


def test_method_lists_expand_all_and_sensor_once_each():
    from baselines.registry import BUILTIN
    from commands.options import method_names as _method_names

    sensor = _method_names("sensor")
    assert "skelshell-tof1" in sensor and "posefilm" in sensor and "exact-gt" not in sensor and "voxel32" not in sensor
    assert _method_names("sensor,exact-gt,capsules19") == sensor + ["exact-gt"]        # capsules19 once
    assert _method_names("all") == list(BUILTIN)
    with pytest.raises(UserError, match="empty"):
        _method_names(",")
