"""What the commands print: backends stay quiet unless --verbose; doctor reports the install;
and what they load before their first line: the commands and the dataset reader load no torch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from generators import protocol_version

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=900, env={**os.environ, **(env or {})})


@pytest.mark.slow
def test_generate_prints_no_backend_banner_unless_verbose(tmp_path):
    args = ["generate", "--sequences", "1", "--frames-per-sequence", "1", "--queries", "200", "--workers", "1",
            "--observations", "ideal"]
    quiet = _cli(*args, "--out", str(tmp_path / "a"))
    assert quiet.returncode == 0, quiet.stderr
    assert "Warp" not in quiet.stdout + quiet.stderr and "CUDA" not in quiet.stdout + quiet.stderr
    # one sequence of one subject: val and test get nothing, and generate says so before building
    assert ("warning: split val and test will be empty: 1 subject split whole by --split-ratios 0.9/0.05/0.05 "
            "(train 5, val 0, test 0 samples); give more --sequences, or --split-by sequence, or other "
            "--split-ratios") in quiet.stderr
    assert quiet.stdout.strip().splitlines()[-1].endswith(f"synthetic/{protocol_version('synthetic')}")       # the dataset path, last
    loud = _cli(*args, "--out", str(tmp_path / "b"), "--verbose")
    assert loud.returncode == 0, loud.stderr
    assert "Warp" in loud.stderr and "Warp" not in loud.stdout                     # shown, and off stdout


def test_doctor_checks_each_piece_and_writes_a_line_for_it():
    from generators.doctor import report, run_checks

    checks = run_checks()
    lines = report(checks).splitlines()
    assert len(lines) >= len(checks) and {"numpy", "torch", "anny"} <= {c.name for c in checks}
    assert all(c.ok for c in checks if c.required)                     # this install has every required piece
    assert all(any(c.name in line for line in lines) for c in checks)


@pytest.mark.slow
def test_doctor_reports_every_piece_and_what_a_missing_one_enables(tmp_path):
    ok = _cli("doctor")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    for name in ("numpy", "anny", "pandas", "ompl", "Anny model cache", "CUDA GPU", "SMPL-H model files"):
        assert any(line.split()[1:2] == [name.split()[0]] for line in ok.stdout.splitlines()), name
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "ompl.py").write_text("raise ImportError('simulated broken OMPL')\n")
    off = _cli("doctor", env={"PYTHONPATH": str(broken)})
    line = next(x for x in off.stdout.splitlines() if x.split()[1:2] == ["ompl"])
    assert off.returncode == 0 and line.startswith("--") and "simulated broken OMPL" in line and "plan" in line
    (broken / "pandas.py").write_text("raise ImportError('simulated missing pandas')\n")
    missing = _cli("doctor", env={"PYTHONPATH": str(broken)})
    assert missing.returncode == 1
    assert any(x.startswith("MISSING pandas") for x in missing.stdout.splitlines())
    assert "reinstall: make install (pip install --require-hashes -r requirements.lock" in missing.stdout


def test_the_commands_and_the_dataset_reader_load_no_torch_until_a_model_needs_it(small_dataset):
    """Every command's module, the dataset reader, validation and the eval sets: none of them
    imports torch (about 2 s of every command's start), until a body model or an item of the
    torch view of a split is asked for."""
    probe = (f"import sys, cli, commands, dataset.reader, dataset.validate, dataset.frames, benchmark.evaluate, "
             f"leaderboard.build\n"
             f"from dataset.reader import open_dataset\n"
             f"ds = open_dataset({str(small_dataset)!r})\n"
             f"next(ds.samples('test'))\n"
             f"assert 'torch' not in sys.modules, 'torch loaded'\n"
             f"ds.torch('train')[0]\n"
             f"assert 'torch' in sys.modules\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
