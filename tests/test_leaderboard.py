"""Leaderboard: verify recomputes every metric, a bad record is skipped, the page renders offline."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from benchmark.evaluate import EvalConfig, evaluate_methods
from benchmark.harness.records import write_result
from dataset.frames import load_eval_set

METHODS = ["aabb", "capsules19", "nearest-point", "trimesh-gt"]
TEST_SLICE_SPACING = 0.02   # m: the slice grid of these records (evaluate's 5 mm costs trimesh-gt 29 s)
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def results(small_dataset, tmp_path_factory):
    """Real records of three baselines on the small dataset, as `evaluate` writes them."""
    from dataset.reader import Dataset
    from pictures.method_slices import slice_probe

    out = tmp_path_factory.mktemp("results")
    data = load_eval_set(small_dataset, frames=3, queries=200)
    probe = slice_probe(Dataset(small_dataset), "ideal", spacing=TEST_SLICE_SPACING)
    for r in evaluate_methods(METHODS, data, EvalConfig(sizes=(100, 400), warmup=0, runs=3), probe=probe):
        write_result(out / f"{r.name}.json", r.record, r.predictions, data, r.probe)
    return out


def _copy(results, tmp_path):
    shutil.copytree(results, tmp_path / "results")
    return tmp_path / "results"


@pytest.mark.slow
def test_verify_recomputes_and_catches_edits_and_swaps(results, small_dataset, tmp_path):
    from leaderboard.verify import verify_record

    for name in METHODS:
        checked = verify_record(results / f"{name}.json", small_dataset)
        assert checked.ok, checked.problems
    edited = _copy(results, tmp_path)
    record = json.loads((edited / "aabb.json").read_text())
    record["metrics"]["overall"]["mae"] *= 0.5
    (edited / "aabb.json").write_text(json.dumps(record))
    assert any("metrics.overall.mae" in p for p in verify_record(edited / "aabb.json", small_dataset).problems)
    record = json.loads((results / "capsules19.json").read_text())
    assert record["dataset"]["subjects"] == len(set(load_eval_set(small_dataset, frames=3, queries=200).subject_ids)) >= 1
    record["dataset"]["subjects"] += 9                                          # more people than it was scored on
    (edited / "capsules19.json").write_text(json.dumps(record))
    assert any("dataset subjects" in p for p in verify_record(edited / "capsules19.json", small_dataset).problems)
    shutil.copy(edited / "capsules19.npz", edited / "nearest-point.npz")         # someone else's predictions
    assert any("sha256" in p for p in verify_record(edited / "nearest-point.json", small_dataset).problems)
    other = tmp_path / "other"
    shutil.copytree(small_dataset, other)
    card = json.loads((other / "dataset.json").read_text())
    card["content_hash"] = "0" * 64
    (other / "dataset.json").write_text(json.dumps(card))
    assert any("content_hash" in p for p in verify_record(results / "capsules19.json", other).problems)


def _edited(results, tmp_path, name, edit):
    folder = tmp_path / "edited"
    if not folder.exists():
        shutil.copytree(results, folder)
    record = json.loads((folder / f"{name}.json").read_text())
    edit(record)
    record.pop("signature", None)          # an edit by hand: the harness's signature no longer holds (tests/test_attacks.py)
    (folder / f"{name}.json").write_text(json.dumps(record))
    return folder / f"{name}.json"


def test_verify_checks_intervals_timing_and_speedups(results, small_dataset, tmp_path):
    from leaderboard.verify import verify_record

    def ci(r):
        r["metrics"]["per_band"]["lt_1cm"]["ci95"]["mae"][0] /= 2

    def median(r):
        r["timing"]["query"]["400"]["median_ms"] /= 3

    def speedup(r):
        r["speedup"]["query"]["100"] *= 10

    def reference(r):                                   # a faster reference than the run measured
        r["speedup"]["reference_timing"]["query"]["100"]["median_ms"] *= 10

    def runs(r):
        t = r["timing"]["query"]["100"]
        t["runs_ms"], t["runs"] = t["runs_ms"][:1], 1

    cases = [(ci, "metrics.per_band.lt_1cm.ci95.mae"), (median, "timing query 400: median"),
             (speedup, "speedup at 100: record"), (reference, "speedup at 100: record"), (runs, "schema")]
    for edit, message in cases:
        path = _edited(results, tmp_path / edit.__name__, "capsules19", edit)
        problems = verify_record(path, small_dataset).problems
        assert any(message in p for p in problems), (edit.__name__, problems)
    path = _edited(results, tmp_path / "own", "trimesh-gt", reference)
    assert any("reference's own record" in p for p in verify_record(path, small_dataset).problems)


def test_verify_fails_a_record_trained_on_the_test_split(results, small_dataset, tmp_path):
    from dataset.reader import split_identity
    from leaderboard.verify import verify_record

    def trained_on(split):
        return lambda r: r["method"].__setitem__("training_data", split_identity(small_dataset, split))

    bad = verify_record(_edited(results, tmp_path / "test", "aabb", trained_on("test")), small_dataset).problems
    assert len(bad) == 1 and bad[0].startswith("train-on-test: it was trained on 3 of the 3 sequences")
    assert verify_record(_edited(results, tmp_path / "train", "aabb", trained_on("train")), small_dataset).ok


def test_leaderboard_renders_verified_records_and_skips_a_bad_one(results, small_dataset, tmp_path):
    from leaderboard.build import build_leaderboard

    folder = _copy(results, tmp_path)
    record = json.loads((folder / "capsules19.json").read_text())
    del record["metrics"]
    (folder / "broken.json").write_text(json.dumps(record))
    (folder / "bench-output.json").write_text(json.dumps({"bench": "gt", "rows": []}))   # not a record: ignored
    built = build_leaderboard(folder, [small_dataset], tmp_path / "site", tmp_path / "LEADERBOARD.md")
    assert sorted(p.stem for p in built.rendered) == sorted(METHODS)
    assert "MAE 95% CI" in (tmp_path / "LEADERBOARD.md").read_text()
    assert [p.name for p, _ in built.skipped] == ["broken.json"] and "schema" in built.skipped[0][1]
    text = (tmp_path / "LEADERBOARD.md").read_text()
    assert "sensor track" in text and all(f"`{m}`" in text for m in METHODS) and "broken.json" in text
    people = record["dataset"]
    assert f"3 x 200, {people['sequences']} sequences of {people['subjects']} subjects, observed by ideal" in text
    pngs = sorted(p.name for p in (tmp_path / "site").glob("*.png"))
    assert len(pngs) >= 4 and all(p.stat().st_size > 5000 for p in (tmp_path / "site").glob("*.png"))
    slices = [p for p in pngs if p.endswith("-slices.png")]        # one frontal slice per method
    assert len(slices) == 1 and slices[0] in (tmp_path / "site" / "index.html").read_text()


@pytest.mark.slow
def test_a_robustness_table_puts_every_profile_side_by_side(results, small_dataset, tmp_path):
    from leaderboard.build import build_leaderboard

    folder = _copy(results, tmp_path)
    data = load_eval_set(small_dataset, frames=3, queries=200, observation="tof-1")
    for r in evaluate_methods(["aabb", "capsules19"], data, EvalConfig(timing=False)):
        write_result(folder / "tof-1" / f"{r.name}.json", r.record, r.predictions, data)
    built = build_leaderboard(folder, [small_dataset], tmp_path / "site", tmp_path / "LEADERBOARD.md")
    assert not built.skipped, built.skipped
    text = (tmp_path / "LEADERBOARD.md").read_text()
    assert "observed by ideal: sensor track" in text and "observed by tof-1: sensor track" in text
    table = text.split("## Robustness:")[1].split("\n## ")[0]
    header = next(line for line in table.splitlines() if line.startswith("| method"))
    assert header == "| method | ideal | tof-1 |"
    row = next(line for line in table.splitlines() if line.startswith("| `capsules19`"))
    record = json.loads((folder / "tof-1" / "capsules19.json").read_text())
    assert f"{record['metrics']['overall']['mae']:.4f} / " in row.split("|")[3]
    assert "| `nearest-point` |" in table and " - |" in table     # measured under ideal only


@pytest.mark.slow
def test_page_loads_offline_in_headless_chromium(results, small_dataset, tmp_path):
    from leaderboard.build import build_leaderboard

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    built = build_leaderboard(results, [small_dataset], tmp_path / "site")
    run = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                          "--dump-dom", built.page.resolve().as_uri()], capture_output=True, text=True, timeout=120)
    dom = run.stdout
    assert dom.count("<table") == 2 and all(m in dom for m in METHODS)      # the sensor and the oracle track
    loaded = re.search(r'data-images-loaded="(\d+)" data-images-total="(\d+)"', dom)
    assert loaded and loaded.group(1) == loaded.group(2) == "4", dom[:300]      # 3 plots and the slices
    assert "ERR_FILE_NOT_FOUND" not in run.stderr


def test_the_readme_example_method_registers_and_runs(small_dataset, tmp_path, monkeypatch):
    """The package of docs/methods.md's "Add your method", installed as a dist-info on sys.path."""
    import importlib
    import sys
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "docs" / "methods.md").read_text()
    section = readme.split("## Add your method", 1)[1]
    toml, code = re.findall(r"```toml\n(.*?)```", section, re.S)[0], re.findall(r"```python\n(.*?)```", section, re.S)[0]
    entry = re.search(r'\[project.entry-points."humansdf.methods"\]\n(.*?)\n', toml).group(1)
    (tmp_path / "my_sdf").mkdir()
    (tmp_path / "my_sdf" / "__init__.py").write_text(code)
    info = tmp_path / "my_sdf-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-sdf\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(f"[humansdf.methods]\n{entry.replace(chr(34), '')}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    data = load_eval_set(small_dataset, frames=2, queries=200)
    result = evaluate_methods(["sphere-tree"], data, EvalConfig(timing=False))[0]
    assert result.ok and result.record["method"]["track"] == "sensor"
    assert result.record["metrics"]["overall"]["mae"] < 0.1
    sys.modules.pop("my_sdf", None)


def test_rendering_touches_no_folder_it_did_not_make(tmp_path):
    """``--out X`` stages in a folder of its own: a user's ``X.tmp`` is left as it was."""
    from leaderboard.build import build_leaderboard

    results = tmp_path / "results"
    results.mkdir()
    shutil.copy(ROOT / "leaderboard" / "results" / "planning" / "irb120-seed0.json", results)
    mine = tmp_path / "site.tmp"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    built = build_leaderboard(results, [], tmp_path / "site")
    assert built.rendered and (tmp_path / "site" / "index.html").exists()
    assert (mine / "notes.txt").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results", "site", "site.tmp"]     # no staging left behind


def test_the_markdown_holds_whatever_a_record_names(results):
    """A method name, parameter or CPU string with a backtick, ``|``, a line break or HTML stays
    inside its cell: the table keeps its columns and no heading or tag is injected."""
    from leaderboard.render import groups, markdown

    record = json.loads((results / "aabb.json").read_text())
    record["method"]["name"] = "evil|`name`\n## injected"
    record["environment"]["cpu"] = "<img src=x onerror=alert(1)>\n| fake | row |"
    text = markdown(groups([record]), [], {})
    assert "<img" not in text and "\n## injected" not in text and "\n| fake" not in text
    table = [line for line in text.splitlines() if line.startswith("|")]
    widths = {len(re.split(r"(?<!\\)\|", line)) for line in table}
    assert len(table) == 3 and len(widths) == 1, table


@pytest.mark.slow
def test_leaderboard_md_is_what_the_renderer_makes_of_the_committed_records():
    """Every figure in LEADERBOARD.md comes from a committed record: rendering the records again
    gives the file byte for byte (they verified when it was rendered; their predictions are not
    committed, so this renders without verifying)."""
    from leaderboard.build import record_files
    from leaderboard.render import groups, markdown
    from leaderboard.verify import read_record

    accuracy, studies = [], {"planning": [], "gradients": [], "calibration": []}
    for path in record_files(ROOT / "leaderboard" / "results"):
        record, problems = read_record(path)
        assert not problems, (path, problems)
        (studies[record["kind"]] if record.get("kind") else accuracy).append(record)
    assert markdown(groups(accuracy), [], studies) == (ROOT / "LEADERBOARD.md").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["object array", "missing array", "wrong shape", "not an archive"])
def test_a_broken_predictions_file_is_a_problem_not_a_crash(results, small_dataset, tmp_path, damage):
    """A predictions file with an object array (never unpickled), a missing array, predictions of
    the wrong shape or no archive at all fails verification with a reason (its sha256 updated to
    match), and the leaderboard renders the other records."""
    import numpy as np

    from core.files import file_sha256
    from leaderboard.build import build_leaderboard
    from leaderboard.verify import verify_record

    res = _copy(results, tmp_path)
    npz = res / "aabb.npz"
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    if damage == "object array":
        arrays["pred"] = np.array([{"sdf": 0.0}] * 3, dtype=object)
        np.savez(npz, **arrays, allow_pickle=True)
    elif damage == "missing array":
        del arrays["pred"]
        np.savez(npz, **arrays)
    elif damage == "wrong shape":
        arrays["pred"] = arrays["pred"][:, :10]
        np.savez(npz, **arrays)
    else:
        npz.write_bytes(b"not a zip file")
    record = json.loads((res / "aabb.json").read_text())
    record["predictions"]["sha256"] = file_sha256(npz)
    (res / "aabb.json").write_text(json.dumps(record))
    checked = verify_record(res / "aabb.json", small_dataset)
    expected = {"object array": "unreadable", "missing array": "lack the arrays pred", "wrong shape": "have shape",
                "not an archive": "unreadable"}[damage]
    assert not checked.ok and any(expected in p for p in checked.problems), checked.problems
    built = build_leaderboard(res, [small_dataset], tmp_path / "site")
    assert [p.name for p, _ in built.skipped] == ["aabb.json"] and len(built.rendered) == len(METHODS) - 1


def test_a_truncated_shard_is_one_line_for_verify_and_show(results, small_dataset, tmp_path):
    """``verify`` and ``show`` read shards without validating the dataset first: a truncated
    shard is one line and exit 2 there, and one skipped record on the leaderboard."""
    import sys

    from leaderboard.build import build_leaderboard

    data = tmp_path / "ds"
    shutil.copytree(small_dataset, data)
    for shard in (data / "shards").glob("test-*.npz"):
        shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    res = _copy(results, tmp_path)
    cli = [sys.executable, str(ROOT / "cli.py")]
    for args in (["verify", str(res / "aabb.json"), "--data", str(data)],
                 ["show", "--data", str(data), "--out", str(tmp_path / "x.png")]):
        r = subprocess.run(cli + args, capture_output=True, text=True, timeout=600)
        assert r.returncode == 2 and "unreadable" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    built = build_leaderboard(res, [data], tmp_path / "site")
    assert len(built.skipped) == len(METHODS) and all("unreadable" in why for _, why in built.skipped)


def test_an_unsteady_timing_is_marked_in_the_tables_and_a_steady_one_is_not(tmp_path):
    """A figure whose slowest tenth of runs took over twice its median (a busy machine) gets a
    ``!`` in the leaderboard's row and in evaluate's timing table, with the legend; one slow run
    among steady ones does not."""
    import copy

    from benchmark.harness.timing import TimingStats, unsteady
    from benchmark.report import timing_table
    from leaderboard.render import COLUMNS, row
    from pictures.board import board_plots

    steady = TimingStats.of([1.0] * 19 + [9.0], 2, 5).to_dict()             # one slow run: p90 stays at 1
    busy = TimingStats.of([1.0] * 14 + [3.0] * 6, 2, 5).to_dict()            # 6 runs in 20 at 3x
    assert not unsteady(steady) and unsteady(busy)
    record = json.loads((ROOT / "leaderboard/results/heldout20-seed2/1.5.0/tof-1/skelshell-tof1.json").read_text())
    record["timing"]["prepare"], record["timing"]["query"]["1000"] = steady, steady
    calm = copy.deepcopy(record)
    record["timing"]["query"]["1000"] = busy
    cells = dict(zip(COLUMNS, row(record)))
    assert cells["query ms 1K"] == "1.00!" and cells["prepare ms"] == "1.00"
    assert "!" not in dict(zip(COLUMNS, row(calm)))["query ms 1K"]
    assert "1.00!" in timing_table([record]) and "(!: unsteady" in timing_table([record])
    assert "!" not in timing_table([calm]).replace("(x N", "")
    calm["method"] = {**calm["method"], "name": "calm"}
    files = board_plots([record, calm], "t", tmp_path)              # the Pareto plot draws it hollow, named with !
    assert (tmp_path / files["Error vs. query time"]).stat().st_size > 0


def test_the_plots_keep_labels_apart_one_colour_per_method_and_a_front_per_track():
    """Labels of points that sit on each other (capsules19 and capsules19-fit) are placed apart; a
    built-in method has one colour of its own wherever it is drawn; each track has its own front."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from baselines.registry import BUILTIN
    from pictures.board import method_colour, pareto_front, place_labels

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    rng = np.random.default_rng(0)
    points = [(0.5, 0.5), (0.5, 0.5), (0.505, 0.5), (0.5, 0.51)] + [tuple(p) for p in rng.uniform(0.2, 0.8, (10, 2))]
    names = ["capsules19", "capsules19-fit", "aabb", "voxel32"] + [f"method-{k}" for k in range(10)]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [a.get_window_extent(renderer) for a in place_labels(ax, points, names)]
    assert not any(boxes[i].overlaps(boxes[j]) for i in range(len(boxes)) for j in range(i))
    plt.close(fig)
    colours = [method_colour(n) for n in BUILTIN]
    assert len(set(colours)) == len(BUILTIN) and method_colour("skelshell-tof1") == colours[list(BUILTIN).index("skelshell-tof1")]
    assert pareto_front([(1, 0.5), (2, 0.6), (3, 0.1), (0.5, 0.9)]) == [(0.5, 0.9), (1, 0.5), (3, 0.1)]


def test_a_column_no_row_fills_is_not_shown():
    from leaderboard.render import COLUMNS, filled, row

    record = json.loads((ROOT / "leaderboard/results/heldout20-seed2/1.5.0/tof-1/skelshell-tof1.json").read_text())
    record["timing"]["query"].pop("20000")
    columns, rows = filled(COLUMNS[:-1], [row(record)[:-1]])
    assert "query ms 20K" not in columns and "query ms 1K" in columns and len(rows[0]) == len(columns)


def test_the_separation_cost_prices_latency_in_metres(tmp_path):
    """ISO 13855's approach speeds turn a method's answer time into separation: margin + v x
    (prepare + query 1K), in its row and in the margin-latency picture."""
    from core.metrics import separation_cost
    from leaderboard.render import COLUMNS, latency_ms, margin_latency, row
    from pictures.board import margin_latency_plot

    assert separation_cost(0.02, 10.0, 1.6) == pytest.approx(0.036)
    base = ROOT / "leaderboard/results/heldout20-seed2/1.5.0/tof-1"
    record = json.loads((base / "skelshell-tof1.json").read_text())
    calibration = json.loads((base / "calibration/skelshell-tof1.json").read_text())
    t = record["timing"]
    latency = t["prepare"]["median_ms"] + t["query"]["1000"]["median_ms"]
    assert latency_ms(record) == latency
    cells = dict(zip(COLUMNS, row(record, calibration=calibration)))
    margin = float(cells["margin @ 1% m"])
    for v in (1.6, 2.0):
        assert float(cells[f"separation m @ {v:g} m/s"]) == pytest.approx(margin + v * latency / 1000, abs=6e-4)
    points = margin_latency([record], {"calibration": [calibration]})
    assert [p[0] for p in points] == ["skelshell-tof1"] and points[0][1] == latency
    assert (tmp_path / margin_latency_plot(points * 2, tmp_path / "m.png")).stat().st_size > 0


def test_the_headline_takes_the_least_clearance_given_up_among_methods_that_never_collided():
    """Under a profile the headline names the calibrated method that gives up the least clearance,
    unless the calibrated planning run saw it collide; without such a run every method may win."""
    import copy

    from leaderboard.render import headline

    def ranked(record: dict) -> dict:
        """``record`` as if scored on a sealed withheld draw, sandboxed and re-run here."""
        public = {k: record.get("dataset", {}).get(k) for k in ("name", "version", "content_hash")}
        return {**record, "draw": {"kind": "withheld", "seed": 5, "config": {}, "public": public},
                "isolation": {"mode": "sandbox"}, "rerun": {"frames": [], "speedup": None}}

    base = ROOT / "leaderboard/results/heldout20-seed2/1.5.0/tof-1"
    public_calibrations = [json.loads((base / f"calibration/{n}.json").read_text()) for n in ("skelshell-tof1", "capsules19")]
    public_records = [json.loads((base / f"{n}.json").read_text()) for n in ("skelshell-tof1", "capsules19")]
    public_planning = json.loads((ROOT / "leaderboard/results/planning/irb120-seed0-tof1-calibrated.json").read_text())
    assert headline(public_records, {"calibration": public_calibrations, "planning": [public_planning]}) == []
    calibrations, records = [ranked(c) for c in public_calibrations], [ranked(r) for r in public_records]
    planning = ranked(public_planning)
    rows = headline(records, {"calibration": calibrations, "planning": [planning]})
    assert rows[0][6] == f"{public_records[0]['metrics']['overall']['mae']:.4f}"   # its result record, joined
    assert [r[:2] for r in rows] == [["tof-1", "skelshell-tof1"]] and rows[0][-1] == "0 of 50 scenes"
    crashed = copy.deepcopy(planning)
    crashed["methods"]["skelshell-tof1"]["summary"]["collision_scenes"] = 2
    assert headline(records, {"calibration": calibrations, "planning": [crashed]})[0][1] == "capsules19"
    unsealed = {**planning, "draw": {**planning["draw"], "seed": None}}      # a planning run on public scenes is not read
    assert headline(records, {"calibration": calibrations, "planning": [unsealed]})[0][-1] == "no calibrated planning run"
    unplanned = headline(records, {"calibration": calibrations})[0]
    assert (unplanned[1], unplanned[-1]) == ("skelshell-tof1", "no calibrated planning run")
