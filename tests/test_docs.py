"""The docs: a README that starts where a newcomer starts, results only where records render
them, and the README's plugin snippet evaluated as written."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.registry import BUILTIN
from generators import protocol_version
from leaderboard.bench_report import benchmarks_markdown

ROOT = Path(__file__).resolve().parent.parent
HAND_WRITTEN = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))

# What a figure about a method's results looks like: an error in metres to 3+ decimals, a rate
# with decimals, a speed-up, a time in milliseconds. The protocol's own constants (0.25 m,
# 50 %, 2,048 points) do not match.
RESULT_FIGURES = {
    "a distance in metres to 3 or more decimals": re.compile(r"(?<![\w.])\d+\.\d{3,}\s?m\b"),
    "a rate with decimals": re.compile(r"(?<![\w.])\d+\.\d+\s?%"),
    "a speed-up": re.compile(r"(?<![\w.])\d+(?:\.\d+)?x(?!\w)"),
    "a time in milliseconds": re.compile(r"(?<![\w.])\d+(?:\.\d+)?\s?ms\b"),
}


# Constants of the protocol that look like results: the 0.1 % violation rate calibration targets,
# and the depth camera's specified systematic error of 0.1 % of the distance.
PROTOCOL_CONSTANTS = {"0.1 %", "0.1%"}


DECIMAL_CELL = re.compile(r"[-+]?\d+\.\d+(?:\s*[\[(].*)?")


def result_figures(text: str) -> list[tuple[int, str, str]]:
    """(line, kind, figure) of every figure in ``text`` that looks like a measured result, and
    of every table row with two or more decimal cells (a table of figures, units in its header)."""
    found = []
    for n, line in enumerate(text.splitlines(), 1):
        found += [(n, kind, m.group(0)) for kind, pattern in RESULT_FIGURES.items() for m in pattern.finditer(line)
                  if m.group(0) not in PROTOCOL_CONSTANTS]
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.lstrip().startswith("|") else []
        if sum(bool(DECIMAL_CELL.fullmatch(c)) for c in cells) >= 2:
            found.append((n, "a table row of figures", line.strip()[:60]))
    return found


def test_the_scanner_finds_result_figures_and_passes_protocol_constants():
    assert [f[2] for f in result_figures("MAE 0.0103 m, 2.8 % missed, 190x trimesh in 3.51 ms")] == \
        ["0.0103 m", "2.8 %", "190x", "3.51 ms"]
    assert [f[1] for f in result_figures("| `aabb` | global | 0.0000 | 0.00 [0.00, 0.01] | 0.2717 |")] == \
        ["a table row of figures"]
    assert result_figures("queries 50% near within 0.03 m, box + 0.5 m, 2,048 points, 8 x 8 cuts") == []
    assert result_figures("| `tof-1` | one camera, 640 x 576, 0.5-3.86 m |") == []


@pytest.mark.parametrize("doc", HAND_WRITTEN, ids=lambda p: p.name)
def test_hand_written_docs_quote_no_result_figures(doc):
    """Results are rendered from records (LEADERBOARD.md, docs/results/); prose does not copy them."""
    found = result_figures(doc.read_text())
    assert not found, f"{doc.name} quotes results by hand: " + "; ".join(f"line {n}: {fig} ({kind})"
                                                                       for n, kind, fig in found[:10])


def test_the_benchmark_page_is_rendered_from_the_committed_payloads():
    assert (ROOT / "docs" / "results" / "benchmarks.md").read_text() == benchmarks_markdown(ROOT / "leaderboard" / "bench"), \
        "docs/results/benchmarks.md is stale: run python cli.py bench report"


def _plugin_example() -> str:
    match = re.search(r"<!-- plugin-example[^>]*-->\n```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert match, "README.md lost its plugin example"
    return match.group(1)


@pytest.mark.slow
def test_the_readme_plugin_runs_as_written(small_dataset, tmp_path):
    (tmp_path / "my_sdf.py").write_text(_plugin_example())
    out = tmp_path / "results"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    r = subprocess.run([sys.executable, str(ROOT / "cli.py"), "evaluate", "--method", "my_sdf:SphereCloud,capsules19",
                        "--data", str(small_dataset), "--frames", "3", "--queries", "200", "--no-timing", "--quiet",
                        "--out", str(out)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    record = json.loads((out / "my_sdf_SphereCloud.json").read_text())
    assert record["method"]["name"] == "my_sdf:SphereCloud" and record["method"]["track"] == "sensor"
    assert 0 < record["metrics"]["overall"]["mae"] < 0.5
    assert record["draw"]["kind"] == "withheld" and record["draw"]["seed"]        # scored on a withheld draw
    v = subprocess.run([sys.executable, str(ROOT / "cli.py"), "verify", str(out / "my_sdf_SphereCloud.json")],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert v.returncode == 0, v.stderr
    shutil.rmtree(tmp_path / "data" / "draws")                                  # the draw gone: made again from the record
    v = subprocess.run([sys.executable, str(ROOT / "cli.py"), "verify", str(out / "my_sdf_SphereCloud.json")],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert v.returncode == 0 and "generating the withheld draw of seed" in v.stderr, v.stderr


def test_the_readme_starts_where_a_newcomer_starts():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    headings = re.findall(r"(?m)^## (.+)$", text)
    assert headings[:3] == ["Two commands", "Add your method", "Python API"]
    for link in re.findall(r"\]\(((?:docs/)?[\w./-]+\.md)", text):
        assert (ROOT / link).exists(), f"README links to {link}, which does not exist"


def test_the_paths_a_user_generates_name_the_current_protocol():
    """The demo, the README and the command reference point at the directory ``generate`` writes
    today (committed records name the version they were measured on, and keep it)."""
    version = protocol_version("synthetic")
    assert f"DEMO_DATA := $(DEMO_OUT)/synthetic/{version}" in (ROOT / "Makefile").read_text()
    for doc in ("README.md", "docs/cli.md", "docs/methods.md"):
        found = set(re.findall(r"(?:DIR|data)/synthetic/(\d+\.\d+\.\d+)", (ROOT / doc).read_text()))
        assert found == {version}, f"{doc} names synthetic/{sorted(found)}, generate writes {version}"


# What the demo test adds to each of the demo's command lines (later flags win): a tiny set and short timing.
TINY_DEMO = {"generate": ["--sequences", "9", "--frames-per-sequence", "1", "--variants", "2", "--queries", "600",
                          "--shard-size", "4", "--observations", "ideal", "--quiet"],
             "evaluate": ["--frames", "4", "--queries", "200", "--sizes", "200", "--warmup", "0", "--runs", "3",
                          "--draw-sequences", "4", "--quiet"]}


@pytest.mark.slow
def test_make_demo_runs_as_written_on_a_tiny_set(tmp_path):
    """The demo's own command lines, read from the Makefile, on a tiny set: each exits 0, every
    method that can run under the demo's profile is evaluated (the others named in one line), and
    the leaderboard renders every record."""
    makefile = (ROOT / "Makefile").read_text()
    recipe = makefile.split("\ndemo: $(PY)\n")[1].split("\n\n")[0].replace("\\\n", " ")
    variables = {"$(PY)": sys.executable, "$(DEMO_DATA)": str(tmp_path / "synthetic" / protocol_version("synthetic")),
                 "$(DEMO_OUT)": str(tmp_path), "$(DEMO_TIMING)": "--time-budget 1"}
    commands = [line.strip() for line in recipe.splitlines() if line.strip() and not line.strip().startswith("@")]
    assert [c.split()[2] for c in commands] == ["generate", "validate", "show", "evaluate", "leaderboard"]
    for command in commands:
        for name, value in variables.items():
            command = command.replace(name, value)
        words = command.split()
        run = subprocess.run([*words, *TINY_DEMO.get(words[2], [])], cwd=ROOT, capture_output=True, text=True)
        assert run.returncode == 0, (words[2], run.stdout[-3000:], run.stderr[-3000:])
        if words[2] == "evaluate":
            assert "not applicable under ideal: tsdf-fusion" in run.stderr
    records = sorted(p.stem for p in (tmp_path / "results").glob("*.json"))
    assert len(records) == len(BUILTIN) - 1 and "tsdf-fusion" not in records
    board = (tmp_path / "leaderboard" / "LEADERBOARD.md").read_text()
    assert "Not rendered" not in board
    assert all(f"`{name}`" in board for name in records)
