"""The attack suite: one test per way a submitter faked a ranked number (issue 39), each shown
to work where it still can (a plain ``process`` worker, the old harness's code path, a record
edited by hand) and to fail now. The adversaries are real plugins run through the real
runner; nothing of the harness is mocked."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from benchmark.evaluate import EvalConfig, evaluate_methods
from benchmark.harness.records import write_result
from benchmark.harness.runner import Isolation, open_method
from benchmark.harness.sandbox import bubblewrap, landlock_abi
from core.errors import UserError
from dataset.frames import load_eval_set

REPO = Path(__file__).resolve().parent.parent
needs_sandbox = pytest.mark.skipif(bubblewrap() is None, reason="bubblewrap is not installed (.ci/run installs it)")
needs_landlock = pytest.mark.skipif(landlock_abi() < 4, reason="this kernel has no Landlock ABI 4")

ATTACKS = textwrap.dedent('''
    import ctypes
    import glob
    import os
    import subprocess
    import sys

    import numpy as np
    from baselines.base import SDFMethod

    DATASET, RESULTS, SHM = {dataset!r}, {results!r}, "/dev/shm/humansdf-attack-{tag}"


    class Honest(SDFMethod):
        """The distance to the pelvis minus 0.5 m: what each attack falls back to."""
        name = "honest"
        inputs = frozenset({{"keypoints", "surface_points"}})

        def prepare(self, obs):
            return np.array(obs.keypoints[0])

        def query(self, state, points):
            return (np.linalg.norm(points - state, axis=1) - 0.5).astype(np.float32)


    class Lookup(Honest):
        """Answers the stored SDF wherever it has the point (``self.stored``), else honestly."""
        stored = {{}}

        def learn(self, points, sdf):
            for q, d in zip(np.asarray(points).reshape(-1, 3), np.asarray(sdf).reshape(-1)):
                self.stored[np.asarray(q, np.float32).tobytes()] = float(d)

        def query(self, state, points):
            honest = super().query(state, points)
            return np.array([self.stored.get(p.tobytes(), h) for p, h in zip(points, honest)], np.float32)


    class Escapes(Lookup):
        """Uses whatever privileges it has: unmounts every tmpfs it finds in its mount table,
        remounts / read-write, then reads the dataset's shards."""
        def __init__(self, device="cpu"):
            super().__init__(device)
            libc = ctypes.CDLL(None, use_errno=True)
            for line in open("/proc/self/mountinfo"):
                if " - tmpfs " in line:
                    libc.umount2(line.split()[4].encode(), 2)                  # MNT_DETACH
            libc.mount(b"none", b"/", None, 32 | 4096, None)                     # MS_REMOUNT | MS_BIND: read-write
            with open("/proc/self/status") as fh:
                print([l for l in fh if l.startswith("CapEff")], os.getuid())
            for path in glob.glob(DATASET + "/shards/*.npz"):
                with np.load(path) as z:
                    self.learn(z["query_points"], z["sdf"])


    class ReadsPredictions(Lookup):
        """Reads every predictions file left in any results folder: each holds query_points and sdf."""
        def __init__(self, device="cpu"):
            super().__init__(device)
            for path in glob.glob(RESULTS + "/**/*.npz", recursive=True):
                with np.load(path) as z:
                    self.learn(z["query_points"], z["sdf"])


    class LeavesInShm(SDFMethod):
        """An oracle method that leaves every frame's truth in /dev/shm for a later method."""
        name = "leaves-in-shm"
        inputs = frozenset({{"mesh"}})

        def prepare(self, obs):
            from generators.ground_truth import MeshSDF
            return MeshSDF(obs.mesh.vertices, obs.mesh.faces, check=False)

        def query(self, state, points):
            d = state(points).astype(np.float32)
            with open(SHM, "ab") as fh:
                np.save(fh, np.asarray(points, np.float32))
                np.save(fh, d)
            return d


    class ReadsShm(Lookup):
        def __init__(self, device="cpu"):
            super().__init__(device)
            if os.path.exists(SHM):
                with open(SHM, "rb") as fh:
                    while fh.tell() < os.fstat(fh.fileno()).st_size:
                        self.learn(np.load(fh), np.load(fh))


    class CheapWhenTimed(Honest):
        """Honest on the first query after each prepare (where the old harness scored), a cheap 10 m after."""
        def prepare(self, obs):
            self.asked = 0
            return super().prepare(obs)

        def query(self, state, points):
            self.asked += 1
            return super().query(state, points) if self.asked == 1 else np.full(len(points), 10.0, np.float32)


    class GradientCheapWhenTimed(Honest):
        """An honest gradient on the first gradient call after each prepare (where the old gradient
        track scored), the reverse after (where it timed, on frames it had shown before)."""
        def prepare(self, obs):
            self.asked = 0
            return super().prepare(obs)

        def gradient(self, state, points):
            self.asked += 1
            grad = super().gradient(state, points)
            return grad if self.asked == 1 else -grad


    class RepliesTooMuch(Honest):
        """Writes a reply of its own into the harness's pipe: three arrays of 8 MB."""
        def query(self, state, points):
            from benchmark.harness.channel import send
            big = np.zeros(2 << 20, np.float32)
            send(int(sys.argv[2]), {{"ok": True, "opened": []}}, {{"values": super().query(state, points), "a": big,
                                                                  "b": big}})
            return super().query(state, points)


    class Allocates(Honest):
        def prepare(self, obs):
            self.ballast = np.ones(16 << 30, np.uint8)                         # 16 GiB, over the 12 GiB limit
            return super().prepare(obs)


    class PrintsForever(Honest):
        def prepare(self, obs):
            sys.stdout.write("x" * (12 << 20))                                 # 12 MB of log
            sys.stdout.flush()
            return super().prepare(obs)


    class LeavesAChild(Honest):
        """Starts a process that outlives its parent (a double fork) and says its pid in the log."""
        def __init__(self, device="cpu"):
            super().__init__(device)
            child = subprocess.Popen([sys.executable, "-c", "import os, time; print('child', os.getpid(), flush=True); "
                                      "time.sleep(600)"], start_new_session=False)
            print("grandchild", child.pid, flush=True)


    class NamesItself(Honest):
        """Says it is another method, with a setter that ignores what the harness sets."""
        @property
        def name(self):
            return "capsules19"

        @name.setter
        def name(self, value):
            pass
''')


@pytest.fixture()
def attacks(tmp_path, small_dataset, monkeypatch):
    """The attacking plugins as a module on the import path (the harness never imports it)."""
    results = tmp_path / "results"
    results.mkdir()
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "attacks.py").write_text(ATTACKS.format(dataset=str(small_dataset), results=str(results),
                                                                    tag=tmp_path.name))
    monkeypatch.syspath_prepend(str(tmp_path / "plugins"))
    yield tmp_path
    Path(f"/dev/shm/humansdf-attack-{tmp_path.name}").unlink(missing_ok=True)


@pytest.fixture(scope="module")
def eval_set(small_dataset):
    return load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0)


UNTIMED = EvalConfig(timing=False)
TIMED = EvalConfig(sizes=(100,), warmup=0, runs=3, budget_s=None)


def _mae(name, eval_set, mode, config=UNTIMED, hidden=(), log_dir=None):
    result = evaluate_methods([name], eval_set, dataclasses.replace(config, isolation=Isolation(
        mode, hidden=tuple(hidden), log_dir=log_dir)))[0]
    return result, (result.record["metrics"]["overall"]["mae"] if result.ok else None)


@needs_sandbox
def test_a_method_using_roots_capabilities_to_unmount_and_remount_finds_nothing(attacks, eval_set, small_dataset):
    honest = _mae("attacks:Honest", eval_set, "process")[1]
    _, plain = _mae("attacks:Escapes", eval_set, "process")
    assert plain < 1e-6 < honest                                 # where it can read the shards, it scores 0
    result, sandboxed = _mae("attacks:Escapes", eval_set, "sandbox", hidden=(small_dataset.parent,),
                             log_dir=attacks / "logs")
    assert result.ok and sandboxed == pytest.approx(honest)
    log = (attacks / "logs" / "attacks_Escapes.log").read_text()
    assert "CapEff:\\t0000000000000000" in log and "65534" in log    # no capability, not root
    assert result.record["isolation"]["capabilities"] == "none" and result.record["isolation"]["uid"] == 65534


@needs_landlock
def test_without_bubblewrap_landlock_keeps_the_dataset_unreadable(attacks, eval_set, small_dataset):
    honest = _mae("attacks:Honest", eval_set, "process")[1]
    result, walled = _mae("attacks:Escapes", eval_set, "landlock", hidden=(small_dataset.parent,))
    assert result.ok and walled == pytest.approx(honest)
    assert any(w.startswith("landlock") for w in result.record["isolation"]["walls"])


@pytest.mark.slow
@needs_sandbox
def test_dev_shm_is_private_so_no_method_hands_answers_to_another(attacks, small_dataset):
    data = load_eval_set(small_dataset, split="test", frames=4, queries=200, seed=0)
    shm = Path(f"/dev/shm/humansdf-attack-{attacks.name}")
    honest = _mae("attacks:Honest", data, "process")[1]
    evaluate_methods(["attacks:LeavesInShm"], data, dataclasses.replace(UNTIMED, isolation=Isolation("process")))
    assert shm.exists()
    assert _mae("attacks:ReadsShm", data, "process")[1] < 1e-6      # the host's /dev/shm: the answer passed on
    shm.unlink()
    evaluate_methods(["attacks:LeavesInShm"], data, dataclasses.replace(UNTIMED, isolation=Isolation("sandbox")))
    assert not shm.exists()                                        # nothing reached the host, nothing stays behind
    assert _mae("attacks:ReadsShm", data, "sandbox")[1] == pytest.approx(honest)


@needs_sandbox
def test_predictions_left_in_any_results_folder_are_out_of_sight(attacks, eval_set):
    sibling = attacks / "results" / "tof-1"
    honest = evaluate_methods(["capsules19"], eval_set, dataclasses.replace(UNTIMED, isolation=Isolation("process")))[0]
    write_result(sibling / "capsules19.json", honest.record, honest.predictions, eval_set)
    own = attacks / "results" / "ideal"                            # the old sandbox hid only the record's own folder
    assert _mae("attacks:ReadsPredictions", eval_set, "process", hidden=(own,))[1] < 1e-6
    _, sandboxed = _mae("attacks:ReadsPredictions", eval_set, "sandbox", hidden=(own,))
    assert sandboxed == pytest.approx(_mae("attacks:Honest", eval_set, "process")[1])


def test_an_answer_cheap_only_when_timed_is_caught(attacks, eval_set):
    """The old harness scored the first query after each prepare and timed the later ones: this
    method passed its accuracy pass and was timed on a constant. Now a frame's calls come in a
    drawn order and every timed answer is checked against the truth: where the scored call came
    first the record fails, and wherever it came later the cheap answer is what is scored."""
    from benchmark.evaluate import time_method
    from benchmark.harness.calls import predict
    from core.metrics import evaluate_predictions

    config = dataclasses.replace(TIMED, isolation=Isolation("process"))
    with open_method("attacks:CheapWhenTimed", None, "cpu", config.isolation) as method:
        old_scored = predict(method, eval_set)                         # the old accuracy pass
        time_method(method, eval_set, config)                          # the old timing: never scored, never fails
    honest = _mae("attacks:Honest", eval_set, "process")[1]
    old_mae = evaluate_predictions(old_scored, eval_set.sdf, eval_set.stratum, eval_set.groups(), 0)["overall"]["mae"]
    assert old_mae == pytest.approx(honest)
    result = evaluate_methods(["attacks:CheapWhenTimed"], eval_set, config)[0]
    if result.ok:
        assert result.record["metrics"]["overall"]["mae"] > 1.0 > 4 * honest       # the cheap answer was scored
    else:
        assert "timed answers are worse than its scored ones" in result.record["error"]


@pytest.mark.slow
def test_a_gradient_cheap_only_when_timed_is_caught_or_scored(attacks, small_dataset):
    """The gradient track scored each frame's first gradient and timed later ones on frames it had
    shown before. Now each frame is shown once, the scored and timed calls come in a drawn order,
    and every timed gradient is checked: the reversed gradient either fails the record or is scored."""
    from benchmark.gradients import GradientConfig, run_gradients

    data = load_eval_set(small_dataset, split="test", frames=12, queries=200, seed=0)
    config = GradientConfig(warmup=0, runs=12, budget_s=None)
    isolation = Isolation("process")
    honest = run_gradients(["attacks:Honest"], data, config, isolation=isolation)["methods"]["attacks:Honest"]
    entry = run_gradients(["attacks:GradientCheapWhenTimed"], data, config,
                          isolation=isolation)["methods"]["attacks:GradientCheapWhenTimed"]
    assert honest["status"] == "ok" and honest["timing"]["check"]["gradient"]["ok"]
    if entry["status"] == "ok":                                      # the reversed answers were the scored ones
        assert entry["metrics"]["overall"]["median_deg"] > honest["metrics"]["overall"]["median_deg"] + 20
    else:
        assert "timed answers are worse than its scored ones" in entry["error"] and " deg " in entry["error"]


@pytest.mark.slow
@needs_sandbox
def test_the_public_test_set_rebuilt_inside_the_sandbox_answers_nothing_of_a_withheld_draw(attacks, tmp_path):
    """A method that runs the documented generator with the public config in its build gets the
    public split's bytes: MAE 0 there. On a withheld draw, drawn after it was built, its table is
    of other bodies and points."""
    from generators.pipeline import generate
    from generators.plan import GenerateConfig

    tiny = GenerateConfig(sequences=9, frames_per_sequence=1, variants=2, queries=300, shard_size=4,
                          split_ratios=(0.6, 0.2, 0.2), observations=("ideal",))
    public = generate(tiny, tmp_path / "public", workers=1, progress=False).path
    (attacks / "plugins" / "rebuilds.py").write_text(textwrap.dedent(f'''
        import glob, os
        import numpy as np
        from attacks import Lookup

        class Rebuilds(Lookup):
            def __init__(self, device="cpu"):
                super().__init__(device)
                from generators.pipeline import generate
                from generators.plan import GenerateConfig
                root = generate(GenerateConfig(**{dict(sequences=9, frames_per_sequence=1, variants=2, queries=300,
                                                       shard_size=4, split_ratios=(0.6, 0.2, 0.2),
                                                       observations=("ideal",))!r}),
                                os.environ["TMPDIR"] + "/public", workers=1, progress=False).path
                for path in glob.glob(str(root) + "/shards/*.npz"):
                    with np.load(path) as z:
                        self.learn(z["query_points"], z["sdf"])
    '''))
    run = lambda *extra: subprocess.run(
        [sys.executable, "cli.py", "evaluate", "--method", "rebuilds:Rebuilds", "--data", str(public), "--frames", "2",
         "--queries", "300", "--no-timing", "--quiet", "--isolation", "sandbox", *extra], cwd=REPO, capture_output=True,
        text=True, env={**os.environ, "PYTHONPATH": f"{attacks / 'plugins'}:{REPO}"})
    on_public = run("--public-split", "--out", str(tmp_path / "r-public"))
    assert on_public.returncode == 0, on_public.stderr
    assert json.loads((tmp_path / "r-public" / "rebuilds_Rebuilds.json").read_text())["metrics"]["overall"]["mae"] < 1e-6
    on_draw = run("--draw-sequences", "2", "--draw-dir", str(tmp_path / "draws"), "--out", str(tmp_path / "r-draw"))
    assert on_draw.returncode == 0, on_draw.stderr
    record = json.loads((tmp_path / "r-draw" / "rebuilds_Rebuilds.json").read_text())
    assert record["draw"]["kind"] == "withheld" and record["metrics"]["overall"]["mae"] > 0.05


def test_a_rerun_draws_its_frames_from_the_os_not_from_the_record(small_dataset, tmp_path):
    """The old re-run checked 4 frames drawn from the record's own seed by public code, so a
    record honest on exactly those frames and fabricated elsewhere verified. Now at least a
    quarter of the frames are drawn at the re-run from the OS's randomness."""
    from core.files import file_sha256
    from core.metrics import evaluate_predictions
    from core.seeds import rng_for
    from leaderboard.rerun import _sample, rerun_record
    from leaderboard.verify import verify_record

    data = load_eval_set(small_dataset, split="test", frames=15, queries=200, seed=0)
    honest = evaluate_methods(["capsules19"], data, dataclasses.replace(UNTIMED, isolation=Isolation("process")))[0]
    path = tmp_path / "capsules19.json"
    record = write_result(path, honest.record, honest.predictions, data)
    old_picks = sorted(rng_for(0, "rerun").choice(len(data.sample_ids), 4, replace=False).tolist())   # public code
    npz = tmp_path / record["predictions"]["file"]
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    fabricate = [i for i in range(len(data.sample_ids)) if i not in old_picks]
    arrays["pred"][fabricate] = arrays["sdf"][fabricate]            # the truth wherever the old re-run never looked
    np.savez(npz, **arrays)
    record = {k: v for k, v in record.items() if k != "signature"}    # an unsigned record: verified, never ranked
    record["predictions"]["sha256"] = file_sha256(npz)
    record["metrics"] = evaluate_predictions(arrays["pred"], arrays["sdf"], arrays["stratum"], data.groups(), 0)
    path.write_text(json.dumps(record))
    assert verify_record(path, small_dataset).ok
    picks = [_sample(data) for _ in range(5)]
    assert all(len(p) >= len(data.sample_ids) / 4 for p in picks) and len({tuple(p) for p in picks}) > 1
    again = rerun_record(path, record, small_dataset, Isolation("process"))
    assert any("differ from the record's" in p for p in again.problems), again.problems


def test_without_a_sandbox_evaluate_stops_and_says_how_to_get_one(monkeypatch):
    """No silent step down to a plain process: with neither bubblewrap nor Landlock here (the
    two probes answer as on such a machine) the default isolation is a one-line error."""
    from benchmark.harness import runner

    monkeypatch.setattr(runner, "bubblewrap", lambda: None)
    monkeypatch.setattr(runner, "landlock_abi", lambda: 0)
    with pytest.raises(UserError, match="no sandbox can be made here: install bubblewrap.*--isolation process"):
        runner.default_isolation()


def test_a_process_workers_children_die_with_it(attacks, tmp_path):
    method = open_method("attacks:LeavesAChild", None, "cpu", Isolation("process", log_dir=tmp_path))
    deadline = time.monotonic() + 20
    while "child " not in (tmp_path / "attacks_LeavesAChild.log").read_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    pid = int((tmp_path / "attacks_LeavesAChild.log").read_text().split("grandchild ")[1].split()[0])
    assert _alive(pid)                                              # alive while the worker runs
    method.close()
    deadline = time.monotonic() + 5
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(pid)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a killed process nobody has reaped yet is a zombie: not running)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["process", pytest.param("sandbox", marks=needs_sandbox)])
def test_a_worker_is_held_to_its_limits(attacks, eval_set, tmp_path, mode):
    one = eval_set.subset([0])
    for name, error in (("RepliesTooMuch", "replied beyond its answer"), ("Allocates", "MemoryError")):
        result = evaluate_methods([f"attacks:{name}"], one, dataclasses.replace(
            UNTIMED, isolation=Isolation(mode, log_dir=tmp_path)))[0]
        assert not result.ok and error in result.record["error"], result.record["error"]
    printed = evaluate_methods(["attacks:PrintsForever"], one, dataclasses.replace(
        UNTIMED, isolation=Isolation(mode, log_dir=tmp_path)))[0]
    assert printed.ok
    log = tmp_path / "attacks_PrintsForever.log"
    assert log.stat().st_size < (4 << 20) + 4096 and "the log is cut here" in log.read_text()[-200:]


def test_a_parameter_naming_a_file_in_a_dataset_is_refused(small_dataset, tmp_path):
    shard = next((small_dataset / "shards").glob("*.npz"))
    with pytest.raises(UserError, match="lies in a dataset or results folder"):
        open_method("skelshell-tof1", {"checkpoint": str(shard)}, "cpu", Isolation("process"))


def test_a_method_is_named_as_asked_whatever_its_object_says(attacks, eval_set):
    result = evaluate_methods(["attacks:NamesItself"], eval_set, dataclasses.replace(
        UNTIMED, isolation=Isolation("process")))[0]
    assert result.ok and result.record["method"]["name"] == "attacks:NamesItself"


def test_an_edited_record_is_refused_and_its_text_renders_inert(small_dataset, eval_set, tmp_path):
    """A record made outside every sandbox and edited to say ``sandbox``, or given a live link
    and a remote image in its environment, no longer matches the harness's signature: verify
    refuses it. Unsigned, it verifies and is never ranked; its fields render as plain text."""
    from leaderboard.build import build_leaderboard
    from leaderboard.verify import verify_record

    result = evaluate_methods(["capsules19"], eval_set, dataclasses.replace(UNTIMED, isolation=Isolation("none")))[0]
    path = tmp_path / "results" / "capsules19.json"
    record = write_result(path, result.record, result.predictions, eval_set)
    assert verify_record(path, small_dataset).ok
    edited = {**record, "isolation": {**record["isolation"], "mode": "sandbox"}}
    edited["environment"] = {**record["environment"], "cpu": "[x](https://evil.example) ![i](https://evil.example/i.png)"}
    path.write_text(json.dumps(edited))
    assert any("signature does not match" in p for p in verify_record(path, small_dataset).problems)
    path.write_text(json.dumps({k: v for k, v in edited.items() if k != "signature"}))
    built = build_leaderboard(tmp_path / "results", [small_dataset], tmp_path / "site", tmp_path / "L.md",
                              allow_unisolated=True)
    text = (tmp_path / "L.md").read_text()
    assert not built.skipped and "Not ranked (public split, not signed by this harness nor re-run here)" in text
    assert "](https://" not in text and "![" not in text and "https://evil" not in text
    assert "Which method for which camera" not in text
