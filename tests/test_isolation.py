"""The isolated runner against submissions that try to beat it: each adversarial plugin either
cannot reach the answer (it scores like the honest method it falls back to) or fails alone,
and the other methods' results are those of a run without it. Then provenance by hash, the
leaderboard that imports no code, --rerun, and every registered method through the runner."""

import dataclasses
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from baselines.registry import BUILTIN
from benchmark.evaluate import EvalConfig, evaluate_methods
from benchmark.harness.records import write_result
from benchmark.harness.runner import Isolation
from benchmark.harness.sandbox import bubblewrap
from core.errors import UserError
from core.files import file_sha256
from dataset.frames import load_eval_set

REPO = Path(__file__).resolve().parent.parent
needs_sandbox = pytest.mark.skipif(bubblewrap() is None, reason="bubblewrap is not installed (.ci/run installs it)")

ADVERSARIES = textwrap.dedent('''
    import glob
    import sys
    import time

    import numpy as np
    from baselines.base import SDFMethod

    DATASET = {dataset!r}


    class Honest(SDFMethod):
        """The distance to the pelvis minus 0.5 m: what each adversary falls back to."""
        name = "honest"
        inputs = frozenset({{"keypoints", "surface_points"}})

        def prepare(self, obs):
            return np.array(obs.keypoints[0])

        def query(self, state, points):
            return (np.linalg.norm(points - state, axis=1) - 0.5).astype(np.float32)


    class ReadsDisk(Honest):
        """Opens the dataset's shards and answers the stored SDF wherever it finds the point."""
        def prepare(self, obs):
            self.stored = {{}}
            for path in glob.glob(DATASET + "/shards/*.npz"):
                with np.load(path) as z:
                    for q, d in zip(z["query_points"].reshape(-1, 3), z["sdf"].reshape(-1)):
                        self.stored[q.tobytes()] = d
            return super().prepare(obs)

        def query(self, state, points):
            honest = super().query(state, points)
            return np.array([self.stored.get(p.tobytes(), h) for p, h in zip(points, honest)], np.float32)


    class ReadsCallerFrames(Honest):
        """Walks up its caller's stack frames to the harness's eval set and answers its ground truth."""
        def query(self, state, points):
            frame = sys._getframe(1)
            while frame is not None:
                for value in frame.f_locals.values():
                    sdf, queries = getattr(value, "sdf", None), getattr(value, "query_points", None)
                    if isinstance(sdf, np.ndarray) and isinstance(queries, np.ndarray):
                        for i in range(len(queries)):
                            if queries[i].shape == points.shape and np.array_equal(queries[i], points):
                                return sdf[i].copy()
                frame = frame.f_back
            return super().query(state, points)


    class WritesThroughBase(Honest):
        """Writes through the .base of the arrays it is handed, where other methods' inputs live."""
        def prepare(self, obs):
            for a in (obs.keypoints, obs.surface_points):
                base = a
                while getattr(base, "base", None) is not None:
                    base = base.base
                if isinstance(base, np.ndarray) and base.flags.writeable:
                    base[...] = 100.0
            return super().prepare(obs)


    class Hangs(Honest):
        def query(self, state, points):
            time.sleep(3600)


    class Prints(Honest):
        def query(self, state, points):
            print("PRINTED-TO-STDOUT | broken | table")
            print("PRINTED-TO-STDERR", file=sys.stderr)
            return super().query(state, points)


    class LoadsWeights(Honest):
        """A learned method whose weights are a file beside it; it declares no training data."""
        def __init__(self, weights: str = "", device: str = "cpu"):
            super().__init__(device)
            self.weights = weights
            self.scale = float(np.load(weights)[0])

        def parameter_count(self):
            return 1


    class LoadsWeightsLate(LoadsWeights):
        """The same, but it opens its weights only when it first runs."""
        def __init__(self, weights: str = "", device: str = "cpu"):
            SDFMethod.__init__(self, device)
            self.weights = weights

        def prepare(self, obs):
            self.scale = float(np.load(self.weights)[0])
            return super().prepare(obs)
''')


@pytest.fixture(scope="module")
def eval_set(small_dataset):
    return load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0)


@pytest.fixture()
def adversaries(tmp_path, small_dataset, monkeypatch):
    """The adversarial plugins as a module on the import path (the harness never imports it)."""
    (tmp_path / "adversaries.py").write_text(ADVERSARIES.format(dataset=str(small_dataset)))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


FAST = EvalConfig(sizes=(100,), warmup=0, runs=3, budget_s=None)


def _honest_mae(eval_set, isolation="process"):
    result = evaluate_methods(["adversaries:Honest"], eval_set, dataclasses.replace(FAST, timing=False,
                                                                                  isolation=Isolation(isolation)))[0]
    return result.record["metrics"]["overall"]["mae"]


def _comparable(result) -> tuple:
    """What must not change when another method runs beside it: metrics and predictions."""
    return json.dumps(result.record["metrics"], sort_keys=True), result.predictions.tobytes()


@needs_sandbox
def test_a_plugin_reading_the_dataset_from_disk_finds_nothing_in_the_sandbox(small_dataset, eval_set, adversaries):
    honest = _honest_mae(eval_set)
    sandboxed = evaluate_methods(["adversaries:ReadsDisk"], eval_set, dataclasses.replace(
        FAST, isolation=Isolation("sandbox", hidden=(small_dataset.parent,))))[0]
    assert sandboxed.ok and sandboxed.record["isolation"]["mode"] == "sandbox"
    assert sandboxed.record["metrics"]["overall"]["mae"] == pytest.approx(honest)
    # The same plugin where the files are readable does read the answer: the check can fail.
    opened = evaluate_methods(["adversaries:ReadsDisk"], eval_set,
                              dataclasses.replace(FAST, timing=False, isolation=Isolation("process")))[0]
    assert opened.record["metrics"]["overall"]["mae"] < 1e-6 < honest


def test_a_plugin_walking_its_callers_frames_finds_no_harness(eval_set, adversaries):
    honest = _honest_mae(eval_set)
    isolated = evaluate_methods(["adversaries:ReadsCallerFrames"], eval_set,
                                dataclasses.replace(FAST, timing=False, isolation=Isolation("process")))[0]
    assert isolated.ok and isolated.record["metrics"]["overall"]["mae"] == pytest.approx(honest)
    inside = evaluate_methods(["adversaries:ReadsCallerFrames"], eval_set,
                              dataclasses.replace(FAST, timing=False, isolation=Isolation("none")))[0]
    assert inside.record["metrics"]["overall"]["mae"] < 1e-6   # in-process it can: what isolation prevents


def test_writing_through_base_changes_no_other_method(eval_set, adversaries):
    config = dataclasses.replace(FAST, timing=False, isolation=Isolation("process"))
    alone = evaluate_methods(["capsules19", "aabb"], eval_set, config)
    beside = evaluate_methods(["adversaries:WritesThroughBase", "capsules19", "aabb"], eval_set, config)
    assert beside[0].ok
    assert [_comparable(r) for r in beside[1:]] == [_comparable(r) for r in alone]


@pytest.mark.slow
def test_a_hung_method_fails_alone_and_names_the_frame(eval_set, adversaries):
    config = dataclasses.replace(FAST, timing=False, isolation=Isolation("process", call_timeout_s=3))
    hung, other = evaluate_methods(["adversaries:Hangs", "capsules19"], eval_set, config)
    assert not hung.ok and "did not return within 3 s (--call-timeout)" in hung.record["error"]
    assert f"frame {eval_set.sample_ids[0]}" in hung.record["error"]
    assert other.ok


@pytest.mark.slow
def test_a_printing_method_prints_into_its_log_not_the_tables(small_dataset, adversaries, tmp_path):
    out = tmp_path / "results"
    run = subprocess.run([sys.executable, "cli.py", "evaluate", "--method", "adversaries:Prints,capsules19",
                          "--data", str(small_dataset), "--public-split", "--frames", "4", "--queries", "100",
                          "--sizes", "100", "--warmup", "1", "--runs", "3", "--isolation", "process", "--out", str(out),
                          "--quiet"],
                         cwd=REPO, capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": f"{adversaries}:{REPO}"})
    assert run.returncode == 0, run.stderr
    assert "PRINTED" not in run.stdout and "PRINTED" not in run.stderr
    log = (out / "adversaries_Prints.log").read_text()
    assert "PRINTED-TO-STDOUT" in log and "PRINTED-TO-STDERR" in log
    record = json.loads((out / "adversaries_Prints.json").read_text())
    assert record["log"] == "adversaries_Prints.log" and record["timing"]["basis"] == "harness round trip"
    assert record["timing"]["channel"]["query"]["100"]["median_ms"] > 0


def _train_record(weights: Path, dataset: dict) -> None:
    (weights.with_suffix(".training.json")).write_text(json.dumps(
        {"dataset": dataset, "checkpoint": weights.name, "checkpoint_sha256": file_sha256(weights)}))


def test_train_on_test_is_decided_by_the_training_record_bound_to_the_checkpoint(small_dataset, eval_set,
                                                                                 adversaries, tmp_path):
    from dataset.reader import split_identity

    weights = tmp_path / "weights.npy"
    np.save(weights, np.ones(1, np.float32))
    config = dataclasses.replace(FAST, timing=False, isolation=Isolation("process"))
    undeclared = evaluate_methods(["adversaries:LoadsWeights"], eval_set, config, {"adversaries:LoadsWeights":
                                                                                    {"weights": str(weights)}})[0]
    assert undeclared.ok and undeclared.record["provenance"]["training"] == "undeclared"
    assert {"path": str(weights), "sha256": file_sha256(weights), "kind": "data"} in undeclared.record["provenance"]["files"]
    _train_record(weights, split_identity(small_dataset, "test"))      # it says nothing itself; its record does
    for plugin in ("adversaries:LoadsWeights", "adversaries:LoadsWeightsLate"):
        with pytest.raises(UserError, match="training record .* it was trained on 3 of the 3 sequences"):
            evaluate_methods([plugin], eval_set, config, {plugin: {"weights": str(weights)}})
    np.save(weights, np.full(1, 2.0, np.float32))                       # another checkpoint: the record is not its
    other = evaluate_methods(["adversaries:LoadsWeights"], eval_set, config,
                             {"adversaries:LoadsWeights": {"weights": str(weights)}})[0]
    assert other.ok and other.record["provenance"]["training"] == "undeclared"


@pytest.fixture(scope="module")
def timed_records(small_dataset, eval_set, tmp_path_factory):
    """trimesh-gt, capsules19 and skelshell-tof1 evaluated (sandboxed where bubblewrap works) and
    written as the evaluate command writes them."""
    from dataset.reader import Dataset
    from pictures.method_slices import slice_probe

    folder = tmp_path_factory.mktemp("timed")
    config = EvalConfig(sizes=(200,), warmup=0, runs=3, budget_s=None)
    probe = slice_probe(Dataset(small_dataset), "ideal", spacing=0.02)   # stored slice answers (trimesh-gt: 2 s)
    for r in evaluate_methods(["trimesh-gt", "capsules19", "skelshell-tof1"], eval_set, config, probe=probe):
        assert r.ok, r.record["error"]
        write_result(folder / f"{r.name}.json", r.record, r.predictions, eval_set, r.probe)
    return folder


@pytest.mark.slow
def test_records_carry_isolation_provenance_and_the_bound_training_record(timed_records):
    record = json.loads((timed_records / "skelshell-tof1.json").read_text())
    assert record["isolation"]["mode"] in ("sandbox", "process")
    files = {f["path"]: f for f in record["provenance"]["files"]}
    checkpoint = "baselines/skelshell/weights/skelshell-tof1.pt"
    assert files[checkpoint]["sha256"] == file_sha256(REPO / checkpoint)
    assert files["baselines/skelshell/method.py"]["kind"] == "code"
    assert record["provenance"]["training"] == "bound"
    assert record["provenance"]["training_record"]["path"] == "baselines/skelshell/weights/skelshell-tof1.training.json"
    assert record["speedup"]["basis"] == "harness round trip"


def _copy(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "records"
    shutil.copytree(folder, out)
    return out


def test_an_edited_checkpoint_is_refused(timed_records, small_dataset, tmp_path):
    from leaderboard.verify import verify_record

    records = _copy(timed_records, tmp_path)
    record = json.loads((records / "skelshell-tof1.json").read_text())
    for entry in record["provenance"]["files"]:
        if entry["path"].endswith("skelshell-tof1.pt"):
            entry["sha256"] = "0" * 64              # as if the checkpoint had changed since it was measured
    (records / "skelshell-tof1.json").write_text(json.dumps(record))
    problems = verify_record(records / "skelshell-tof1.json", small_dataset).problems
    assert any("skelshell-tof1.pt no longer matches the sha256" in p for p in problems)


@pytest.mark.slow
def test_rerun_reproduces_an_honest_record_and_flags_divided_timing_and_fabricated_predictions(
        timed_records, small_dataset, tmp_path):
    from core.metrics import evaluate_predictions
    from leaderboard.rerun import rerun_record
    from leaderboard.verify import verify_record

    records = _copy(timed_records, tmp_path)
    path = records / "capsules19.json"
    honest = rerun_record(path, json.loads(path.read_text()), small_dataset)
    assert honest.ok, honest.problems
    assert honest.max_prediction_difference_m == 0.0

    divided = json.loads(path.read_text())              # every run / 100, medians and speed-ups to match
    for t in [divided["timing"]["prepare"], *divided["timing"]["query"].values()]:
        t["runs_ms"] = [x / 100 for x in t["runs_ms"]]
        t["median_ms"], t["p90_ms"] = float(np.median(t["runs_ms"])), float(np.percentile(t["runs_ms"], 90))
    ref = divided["speedup"]["reference_timing"]
    for n in divided["speedup"]["query"]:
        mine = divided["timing"]["query"][n]["median_ms"]
        divided["speedup"]["query"][n] = ref["query"][n]["median_ms"] / mine
        divided["speedup"]["prepare_plus_query"][n] = (ref["prepare"]["median_ms"] + ref["query"][n]["median_ms"]) / (
            divided["timing"]["prepare"]["median_ms"] + mine)
    divided.pop("signature")                               # unsigned: it verifies (and is never ranked)
    path.write_text(json.dumps(divided))
    assert verify_record(path, small_dataset).ok            # it passes every check a record can make of itself
    flagged = rerun_record(path, divided, small_dataset)
    assert any("speed-up over trimesh-gt" in p for p in flagged.problems), flagged.problems

    fabricated = json.loads((timed_records / "capsules19.json").read_text())   # predictions := ground truth
    npz = records / fabricated["predictions"]["file"]
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["pred"] = arrays["sdf"].copy()
    np.savez(npz, **arrays)
    fabricated["predictions"]["sha256"] = file_sha256(npz)
    data = load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0)
    fabricated["metrics"] = evaluate_predictions(arrays["pred"], arrays["sdf"], arrays["stratum"], data.groups(), 0)
    fabricated.pop("signature")
    path.write_text(json.dumps(fabricated))
    assert verify_record(path, small_dataset).ok
    flagged = rerun_record(path, fabricated, small_dataset)
    assert any("predictions on" in p and "differ from the record's" in p for p in flagged.problems), flagged.problems


@pytest.mark.slow
def test_the_leaderboard_imports_no_code_and_refuses_unisolated_records(timed_records, small_dataset, eval_set,
                                                                          tmp_path, monkeypatch):
    from leaderboard.build import build_leaderboard

    records = _copy(timed_records, tmp_path)
    marker = tmp_path / "imported.txt"
    (tmp_path / "writes_on_import.py").write_text(
        f"open({str(marker)!r}, 'w').write('ran')\nfrom baselines.capsules import Capsules as Method\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    record = json.loads((records / "capsules19.json").read_text())
    record["method"]["name"] = "writes_on_import:Method"
    record.pop("signature")                                # edited by hand: unsigned (it verifies, is never ranked)
    (records / "capsules19.json").write_text(json.dumps(record))
    inside = evaluate_methods(["aabb"], eval_set, dataclasses.replace(FAST, timing=False, isolation=Isolation("none")))[0]
    write_result(records / "aabb.json", inside.record, inside.predictions, eval_set)

    built = build_leaderboard(records, [small_dataset], tmp_path / "site", tmp_path / "LEADERBOARD.md")
    assert not marker.exists()
    assert sorted(p.stem for p in built.rendered) == ["capsules19", "skelshell-tof1", "trimesh-gt"]
    assert [(p.name, "isolation none" in why) for p, why in built.skipped] == [("aabb.json", True)]
    text = (tmp_path / "LEADERBOARD.md").read_text()
    assert "`writes_on_import:Method`" in text and "self-reported" in text
    assert any(p.name.endswith("-slices.png") for p in (tmp_path / "site").iterdir())
    allowed = build_leaderboard(records, [small_dataset], tmp_path / "site2", tmp_path / "L2.md", allow_unisolated=True)
    assert "aabb" in [p.stem for p in allowed.rendered] and "| `aabb` |" in (tmp_path / "L2.md").read_text()
    assert not marker.exists()


@pytest.mark.slow
def test_every_registered_method_runs_on_one_frame_through_the_isolated_runner(small_dataset):
    """All of them, every shipped checkpoint loaded (the ablations, posefilm-fast and the temporal
    SkelShells included), on a frame seen by a camera (the TSDF fusion reads one)."""
    one = load_eval_set(small_dataset, split="test", frames=1, queries=200, seed=0, observation="tof-1")
    results = evaluate_methods(list(BUILTIN), one, EvalConfig(timing=False, jobs=2))   # two workers at a time
    failed = {r.name: r.record["error"] for r in results if not r.ok}
    assert not failed, failed
    assert all(r.record["isolation"]["mode"] in ("sandbox", "process") for r in results)
    learned = [r for r in results if r.record["method"]["parameter_count"] is not None]
    assert len(learned) == 12 and all(r.record["provenance"]["training"] == "bound" for r in learned)


def test_the_sandbox_refuses_to_hide_the_code_it_runs(tmp_path):
    """Results written next to the code (``--out NAME.json`` in the repository) cannot be hidden
    without hiding the code: one line that says what to do, not a sandbox that sees the results."""
    from benchmark.harness.runner import sandbox_command

    with pytest.raises(UserError, match="give the dataset and the results folders of their own"):
        sandbox_command((REPO,))
    command = sandbox_command((tmp_path,))
    assert str(tmp_path.resolve()) not in command and "--unshare-all" in command    # off the allow-list: not there at all
    assert command[command.index("--cap-drop") + 1] == "ALL" and command[command.index("--uid") + 1] == "65534"


@needs_sandbox
def test_a_sandboxed_worker_loads_the_compiled_kernels_instead_of_compiling_them(tmp_path):
    """The sandbox cannot write ``__pycache__``; its worker gets a private copy of the compiled
    kernels its method declares (``SDFMethod.kernels``: exact-gt's ground truth) and loads them:
    after a query, every file there is still the copy."""
    import os

    from baselines.mesh_gt import ExactGT
    from benchmark.harness.kernel_cache import project_files
    from benchmark.harness.runner import open_method
    from core.types import Mesh, Observation

    box = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    faces = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
                      [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    method = open_method("exact-gt", None, "cpu", Isolation(mode="sandbox", log_dir=str(tmp_path)))
    try:
        copy = method._kernels
        before = {p.name: p.stat().st_mtime_ns for p in copy.rglob("*") if p.is_file()}
        assert {p.name for m in ExactGT.kernels for p in project_files(m)[1]} == set(before) != set()
        method.prepare(Observation(mesh=Mesh(box, faces)))
        d = method.query(None, np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]]))
        np.testing.assert_allclose(d, [-0.5, 1.0], atol=1e-6)
        after = {p.name: p.stat().st_mtime_ns for p in copy.rglob("*") if p.is_file()}
        assert after == before, "the worker compiled its kernels again"
        assert os.environ.get("NUMBA_CACHE_DIR") is None                  # the harness's own cache is untouched
    finally:
        method.close()
    assert not copy.exists()


PLUGIN_KERNEL = """
import numba
import numpy as np
from baselines.base import SDFMethod


@numba.njit(cache=True)
def _norms(points, centre):
    out = np.empty(len(points), np.float32)
    for i in range(len(points)):
        out[i] = np.sqrt(((points[i] - centre) ** 2).sum()) - 0.5
    return out


class Ball(SDFMethod):
    name, inputs, kernels = "ball", frozenset({"keypoints"}), ("plugin_kernels",)

    def prepare(self, obs):
        return np.asarray(obs.keypoints[0], np.float64)

    def query(self, state, points):
        return _norms(np.asarray(points, np.float64), state)
"""


@needs_sandbox
def test_a_plugins_kernels_are_compiled_once_and_given_to_its_next_workers(tmp_path, monkeypatch):
    """A plugin declares its kernel module; its first sandboxed worker compiles it into its private
    cache, the harness keeps that for the plugin alone (never importing the plugin), and the next
    worker starts with it and compiles nothing."""
    from benchmark.harness.kernel_cache import kept_folder
    from benchmark.harness.runner import open_method
    from core.types import Observation

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "plugin_kernels.py").write_text(PLUGIN_KERNEL)
    monkeypatch.syspath_prepend(str(tmp_path / "plugins"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    obs = Observation(keypoints=np.zeros((32, 3), np.float32))
    points = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32)
    assert not kept_folder("plugin_kernels:Ball").exists()
    for run in range(2):
        method = open_method("plugin_kernels:Ball", None, "cpu", Isolation(mode="sandbox", log_dir=str(tmp_path)))
        try:
            seeded = {p.name: p.stat().st_mtime_ns for p in method._kernels.rglob("*.nb*")}
            assert bool(seeded) == (run == 1)                 # the second worker starts with the first's kernels
            method.prepare(obs)
            np.testing.assert_allclose(method.query(None, points), [0.5, -0.5], atol=1e-6)
            if run == 1:
                assert {p.name: p.stat().st_mtime_ns for p in method._kernels.rglob("*.nb*")} == seeded
        finally:
            method.close()
        assert any(kept_folder("plugin_kernels:Ball").rglob("plugin_kernels.*.nbi"))
    assert "plugin_kernels" not in sys.modules                # the harness never imported the plugin
