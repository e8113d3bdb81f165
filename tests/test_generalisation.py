"""The generalisation gap: a fresh test draw made at evaluation time, and the leaderboard table
that puts each method's public MAE beside its fresh-draw and recorded-motion MAE."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dataset.leakage import training_overlap
from dataset.reader import read_card, split_identity

REPO = Path(__file__).resolve().parent.parent


def _evaluate(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "cli.py", "evaluate", "--method", "capsules19,aabb", "--frames", "4",
                           "--queries", "200", "--no-timing", "--quiet", *args], cwd=REPO, capture_output=True, text=True)


@pytest.mark.slow
def test_a_fresh_draw_is_a_new_test_split_named_by_its_record_and_shown_beside_the_public_one(small_dataset, tmp_path):
    from leaderboard.build import build_leaderboard

    public = _evaluate("--data", str(small_dataset), "--public-split", "--out", str(tmp_path / "results" / "public"))
    assert public.returncode == 0, public.stderr
    assert json.loads((tmp_path / "results" / "public" / "aabb.json").read_text())["draw"]["kind"] == "public split"
    fresh = _evaluate("--data", str(small_dataset), "--draw-sequences", "3",
                      "--draw-dir", str(tmp_path / "fresh"), "--out", str(tmp_path / "results" / "fresh"))
    assert fresh.returncode == 0, fresh.stderr
    record = json.loads((tmp_path / "results" / "fresh" / "capsules19.json").read_text())
    draw, card = record["draw"], read_card(small_dataset)
    assert draw["kind"] == "withheld" and draw["seed"] != card["config"]["seed"] and "seed" not in draw["config"]
    assert draw["public"]["content_hash"] == card["content_hash"] != record["dataset"]["content_hash"]
    drawn = tmp_path / "fresh" / f"seed-{draw['seed']}" / "synthetic" / card["version"]
    assert read_card(drawn)["config"]["seed"] == draw["seed"] and f"seed {draw['seed']}" in fresh.stdout
    # New subjects and motions: the public dataset's splits share none with it.
    fresh_identity = split_identity(drawn, "test")
    for split in ("train", "val", "test"):
        assert training_overlap(split_identity(small_dataset, split), fresh_identity) is None
    built = build_leaderboard(tmp_path / "results", [small_dataset, drawn], tmp_path / "site", tmp_path / "L.md")
    assert not built.skipped, built.skipped
    text = (tmp_path / "L.md").read_text()
    table = text.split("## Generalisation:")[1].split("\n## ")[0]
    row = next(line for line in table.splitlines() if line.startswith("| `capsules19`"))
    public_mae = json.loads((tmp_path / "results" / "public" / "capsules19.json").read_text())["metrics"]["overall"]["mae"]
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[1].startswith(f"{public_mae:.4f} [") and cells[2].startswith(f"{record['metrics']['overall']['mae']:.4f} [")
    assert cells[3] == f"{record['metrics']['overall']['mae'] / public_mae:.2f}"


def test_a_withheld_draw_of_recorded_takes_keeps_the_public_test_takes_and_draws_the_rest_anew():
    """Recorded motion: the public split of the takes (its seed), the test split alone, a new seed for the rest."""
    from benchmark.harness.fresh_draw import fresh_config

    config = fresh_config({"name": "cmu-mocap", "config": {"dataset": "cmu-mocap", "seed": 3, "mocap_dir": "takes",
                                                          "split_ratios": [0.8, 0.1, 0.1]}},
                          7)
    assert (config.seed, config.split_seed, config.only_splits, config.split_ratios) == (7, 3, ("test",), (0.8, 0.1, 0.1))
