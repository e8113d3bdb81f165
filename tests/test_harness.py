"""The evaluation harness on a real small dataset: ground truth alignment, input hiding,
plugins, failures, records and predictions, CLI errors."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from benchmark.evaluate import EvalConfig, evaluate_methods
from benchmark.frames import load_eval_set
from benchmark.metrics import evaluate_predictions
from benchmark.records import validation_errors, write_result

REPO = Path(__file__).resolve().parent.parent
FAST = EvalConfig(sizes=(200,), warmup=1, runs=2, budget_s=None)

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


def test_exact_gt_scores_zero_and_sensor_spy_never_sees_the_mesh(eval_set, plugin):
    results = evaluate_methods(["exact-gt", "sensor-spy", "humansdf_test_plugin:OracleSpy"], eval_set, FAST)
    by_name = {r.name: r for r in results}
    assert all(r.ok for r in results), [r.record["error"] for r in results]
    exact = by_name["exact-gt"].record["metrics"]
    assert exact["overall"]["mae"] == 0.0 and exact["overall"]["sign_accuracy"] == 1.0
    assert exact["safety"]["missed_contact_rate"] == 0.0
    assert by_name["sensor-spy"].record["method"]["track"] == "sensor"
    assert by_name["humansdf_test_plugin:OracleSpy"].record["method"]["track"] == "oracle"
    assert by_name["sensor-spy"].record["metrics"]["overall"]["mae"] > 0.05


def test_bad_methods_fail_with_their_frame_and_the_run_goes_on(eval_set, plugin):
    names = [f"humansdf_test_plugin:{c}" for c in ("WrongShape", "Nan", "Raises")] + ["no-such-method", "aabb"]
    results = evaluate_methods(names, eval_set, FAST)
    errors = [r.record["error"] for r in results[:4]]
    assert [r.ok for r in results] == [False] * 4 + [True]
    first = eval_set.sample_ids[0]
    assert f"frame {first}" in errors[0] and "shape (200, 1)" in errors[0]
    assert f"frame {first}" in errors[1] and "NaN" in errors[1]
    assert f"frame {first}" in errors[2] and "RuntimeError: boom" in errors[2]
    assert "unknown method 'no-such-method'" in errors[3]
    for r in results:
        assert validation_errors(r.record) == []


def test_records_validate_and_predictions_reproduce_the_metrics(eval_set, tmp_path):
    results = evaluate_methods(["trimesh-gt", "nearest-point-wn"], eval_set, FAST)
    for r in results:
        written = write_result(tmp_path / f"{r.name}.json", r.record, r.predictions, eval_set)
        record = json.loads((tmp_path / f"{r.name}.json").read_text())
        assert record == json.loads(json.dumps(written))
        assert validation_errors(record) == []
        with np.load(tmp_path / record["predictions"]["file"]) as z:
            assert z["sample_ids"].tolist() == eval_set.sample_ids
            recomputed = evaluate_predictions(z["pred"], z["sdf"], z["stratum"])
        assert json.loads(json.dumps(recomputed)) == record["metrics"]
        timing = record["timing"]
        assert timing["clock"] == "perf_counter_ns" and timing["query"]["200"]["runs"] == 2
    wn = results[1].record
    assert wn["speedup"]["reference"] == "trimesh-gt" and wn["speedup"]["query"]["200"] > 1
    assert results[0].record["speedup"]["query"]["200"] == pytest.approx(1.0)


def _cli(*args):
    return subprocess.run([sys.executable, str(REPO / "cli.py"), *args], capture_output=True, text=True, cwd=REPO)


def test_cli_evaluate_writes_records_and_table(small_dataset, tmp_path):
    out = tmp_path / "results"
    r = _cli("evaluate", "--method", "exact-gt,aabb", "--data", str(small_dataset), "--frames", "2", "--queries", "100",
             "--sizes", "100", "--warmup", "1", "--runs", "2", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "exact-gt" in r.stdout and "aabb" in r.stdout and "prepare ms" in r.stdout
    for name in ("exact-gt", "aabb"):
        assert validation_errors(json.loads((out / f"{name}.json").read_text())) == []
        assert (out / f"{name}.npz").exists()


def test_cli_evaluate_user_errors_are_one_line(small_dataset, tmp_path):
    cases = [
        (["--method", "nope"], "unknown method 'nope'"),
        (["--method", "aabb", "--param", "size=3"], "has no parameter 'size'"),
        (["--method", "aabb", "--split", "holdout"], "split 'holdout'"),
        (["--method", "aabb", "--queries", "100000"], "--queries must be between"),
    ]
    if not __import__("torch").cuda.is_available():
        cases.append((["--method", "aabb", "--device", "cuda"], "no CUDA GPU"))
    for extra, message in cases:
        r = _cli("evaluate", "--data", str(small_dataset), "--out", str(tmp_path / "r.json"), "--queries", "100", *extra)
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
