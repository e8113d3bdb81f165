"""Every track that ranks scores on a withheld draw made after its methods are built: calibrate
(margins fitted on the draw's val split, checked on its test split), gradients and plan; the
seed is revealed once scoring has finished, and ``verify`` regenerates the draw from the record.
(The streaming track's draw is tested in ``test_streaming.py``, beside its contiguous set.)"""

from __future__ import annotations

import json
import shutil

import pytest

from dataset.leakage import training_overlap
from dataset.reader import read_card, split_identity


def _drawn(record: dict, public, draws):
    """The folder of ``record``'s withheld draw beside the public dataset ``public`` (checked)."""
    draw, card = record["draw"], read_card(public)
    assert draw["kind"] == "withheld" and draw["seed"] not in (None, card["config"]["seed"])
    assert draw["public"]["content_hash"] == card["content_hash"] and "seed" not in draw["config"]
    folder = draws / f"seed-{draw['seed']}" / card["name"] / card["version"]
    drawn = read_card(folder)
    assert drawn["config"]["seed"] == draw["seed"] and drawn["content_hash"] == record["dataset"]["content_hash"]
    return folder, drawn


@pytest.mark.slow
def test_calibrate_fits_its_margins_on_a_withheld_val_split_and_verify_regenerates_it(small_dataset, tmp_path, capsys):
    from cli import main

    out, draws = tmp_path / "calibration", tmp_path / "draws"
    assert main(["calibrate", "--method", "capsules19", "--data", str(small_dataset), "--draw-sequences", "8",
                 "--draw-dir", str(draws), "--calibration-frames", "20", "--frames", "10", "--queries", "200",
                 "--out", str(out), "--quiet"]) == 0
    record = json.loads((out / "capsules19.json").read_text())
    folder, drawn = _drawn(record, small_dataset, draws)
    assert drawn["counts"]["train"]["samples"] == 0 and drawn["counts"]["val"]["samples"] > 0
    assert f"seed {record['draw']['seed']}" in capsys.readouterr().out
    for split in ("train", "val", "test"):                               # new subjects: no public split is its val
        assert training_overlap(split_identity(small_dataset, split), split_identity(folder, "val")) is None
    assert record["dataset"]["people"]["val"]["sequences"] >= 1 and record["results"]["0.01"]

    shutil.rmtree(draws)                                                 # verify makes the draw again from the record
    assert main(["verify", str(out / "capsules19.json"), "--draw-dir", str(draws)]) == 0
    assert "verified" in capsys.readouterr().out and folder.exists()
    tampered = {**record, "results": {**record["results"], "0.01": {}}}
    (out / "tampered.json").write_text(json.dumps(tampered))
    assert main(["verify", str(out / "tampered.json"), "--draw-dir", str(draws)]) == 1


@pytest.mark.slow
def test_gradients_score_on_a_withheld_draw(small_dataset, tmp_path, capsys):
    from cli import main

    out, draws = tmp_path / "gradients.json", tmp_path / "draws"
    assert main(["gradients", "--method", "exact-gt,aabb", "--data", str(small_dataset), "--draw-sequences", "2",
                 "--draw-dir", str(draws), "--frames", "8", "--queries", "200", "--runs", "3", "--out", str(out),
                 "--quiet"]) == 0
    record = json.loads(out.read_text())
    _drawn(record, small_dataset, draws)
    assert record["methods"]["exact-gt"]["metrics"]["overall"]["p95_deg"] < 1e-3
    assert main(["gradients", "--method", "aabb", "--data", str(small_dataset), "--split", "val", "--out",
                 str(out)]) == 2                                         # a withheld draw is a test split
    capsys.readouterr()
    assert main(["verify", str(out)]) == 0 and "schema and signature checked" in capsys.readouterr().out


def test_plan_draws_its_scene_family_after_the_methods_are_built_and_the_public_seed_replays_it(tmp_path):
    from cli import main

    withheld, replay = tmp_path / "withheld.json", tmp_path / "replay.json"
    assert main(["plan", "--method", "exact-gt", "--scenes", "1", "--out", str(withheld), "--quiet"]) == 0
    record = json.loads(withheld.read_text())
    seed = record["draw"]["seed"]
    assert record["draw"]["kind"] == "withheld" and seed == record["protocol"]["seed"] and seed > 0
    assert record["isolation"] == {"mode": "none"}
    assert main(["plan", "--method", "exact-gt", "--scenes", "1", "--public-split", "--seed", str(seed), "--out",
                 str(replay), "--quiet"]) == 0
    again = json.loads(replay.read_text())
    assert again["draw"]["kind"] == "public split"
    for key in ("sequence_id", "start", "goal", "person_delay_s"):
        assert again["scenes"][0][key] == record["scenes"][0][key]


def test_a_draw_too_small_for_its_splits_is_the_user_s_error(small_dataset, tmp_path):
    from benchmark.harness.fresh_draw import withheld_draw
    from core.errors import UserError

    with pytest.raises(UserError, match="split is empty: give more --draw-sequences"):
        withheld_draw(read_card(small_dataset), tmp_path, ("val", "test"), sequences=2)


def test_what_a_study_record_was_scored_on_is_said_in_its_heading():
    from leaderboard.policy import draw_text

    assert draw_text({"draw": {"kind": "public split", "public": {}}}) == "public split (not ranked)"
    assert draw_text({"draw": {"kind": "withheld", "seed": 7, "public": {}}}) == "withheld draw (seed 7)"
    assert draw_text({"draw": {"kind": "withheld", "seed": None, "public": {}}}) == "public split (not ranked)"
