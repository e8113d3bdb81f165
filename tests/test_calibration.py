"""Safety margins by split-conformal calibration: the quantile and its finite-sample rank, the
coverage it gives on fresh draws, the per-band and normalised variants, the ``calibrate``
command's record and its verification, and margins applied to a field for planning."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from core.conformal import calibrate, conformal_quantile, fit_margins
from runtime.safe_sdf import PRED_BANDS, band_index, best_variant, point_margins


def test_the_quantile_takes_the_finite_sample_rank():
    scores = np.arange(1.0, 100.0)                            # n = 99: 1, 2, ..., 99
    assert conformal_quantile(scores, 0.1) == 90.0            # ceil(100 * 0.9) = 90th smallest
    assert conformal_quantile(scores[::-1].copy(), 0.05) == 95.0
    assert conformal_quantile(scores, 0.001) == math.inf      # rank 100 > n: too few points for alpha


def _draws(rng, n, heteroscedastic=False):
    """Predictions whose error (pred - gt) is normal with a spread that grows with |gt| (or not)."""
    gt = rng.uniform(-0.05, 0.24, n)
    spread = 0.002 + 0.05 * np.abs(gt) if heteroscedastic else np.full(n, 0.01)
    return gt + rng.normal(0.0, 1.0, n) * spread, gt, spread


def test_the_margin_holds_its_rate_on_fresh_draws_and_is_not_overly_wide():
    rng = np.random.default_rng(0)
    pred, gt, _ = _draws(rng, 4000)
    m = fit_margins(pred, gt, 0.05)["global"]
    assert m == pytest.approx(0.01 * 1.645, rel=0.08)          # the normal's 95th percentile
    pred_t, gt_t, _ = _draws(rng, 200_000)
    rate = np.mean(pred_t - m > gt_t)
    assert 0.04 < rate <= 0.056


def test_per_band_margins_follow_the_predicted_distance_and_pool_sparse_bands():
    rng = np.random.default_rng(1)
    pred, gt, spread = _draws(rng, 20_000, heteroscedastic=True)
    bands = fit_margins(pred, gt, 0.01)["per_band"]
    assert bands["lt_1cm"] < bands["1_5cm"] < bands["5_25cm"]           # errors grow with the distance
    # only 30 near points predicted >= 25 cm: alone too few for 1 %, pooled with the band below
    few = np.concatenate([pred[pred < 0.25], np.full(30, 0.3)])
    few_gt = np.concatenate([gt[pred < 0.25], np.full(30, 0.2)])
    pooled = fit_margins(few, few_gt, 0.01)["per_band"]
    assert math.isfinite(pooled["ge_25cm"]) and pooled["ge_25cm"] >= pooled["5_25cm"]
    assert list(band_index(np.array([-0.1, 0.0099, 0.01, 0.2, 0.25, 3.0]))) == [0, 0, 1, 2, 3, 3]
    assert [name for name, _, _ in PRED_BANDS] == list(bands)


def test_a_spread_that_knows_where_the_error_is_gives_tighter_margins_at_the_same_rate():
    rng = np.random.default_rng(2)
    val = dict(zip(("pred", "gt", "spread"), _draws(rng, 20_000, heteroscedastic=True)))
    test = dict(zip(("pred", "gt", "spread"), _draws(rng, 50_000, heteroscedastic=True)))
    for split in (val, test):
        split["groups"] = np.arange(len(split["gt"])) % 20      # 20 "sequences"
    results = calibrate(val, test, alphas=(0.01,), seed=0)["0.01"]
    assert set(results) == {"global", "per_band", "normalised"}
    glob, norm = results["global"]["test"], results["normalised"]["test"]
    assert norm["mean_margin_m"] < 0.8 * glob["mean_margin_m"]          # measured: 0.75
    for variant in results.values():
        assert variant["test"]["violation_rate"] <= 0.013            # 1 % and sampling noise
        lo, hi = variant["test"]["violation_rate_ci95"]
        assert lo <= variant["test"]["violation_rate"] <= hi
    # the clearance given up is the mean of gt - (pred - margin) over the points within 25 cm
    near = np.abs(test["gt"]) < 0.25
    m = results["global"]["margin_m"]
    assert glob["clearance_given_up_m"] == pytest.approx(np.mean(test["gt"][near] - test["pred"][near] + m))
    assert best_variant({"0.01": results}, 0.01) == "normalised"
    margins = point_margins("normalised", {"normalised": results["normalised"]["spread_scale"]}, test["pred"],
                            test["spread"])
    assert np.allclose(margins, results["normalised"]["spread_scale"] * test["spread"])


def test_too_few_calibration_points_for_alpha_is_a_clear_error():
    from core.errors import UserError

    split = {"pred": np.zeros(500), "gt": np.full(500, 0.1), "groups": np.zeros(500, int), "spread": None}
    assert calibrate(split, split, alphas=(0.01,))["0.01"]["global"]["margin_m"] == 0.0
    with pytest.raises(UserError, match="500 points within 0.25 m of the body; a margin at alpha = 0.001 needs at least 999"):
        calibrate(split, split, alphas=(0.01, 0.001))


def test_a_conservative_method_gets_no_negative_margin():
    gt = np.linspace(-0.05, 0.2, 1000)
    assert fit_margins(gt - 0.05, gt, 0.01)["global"] == 0.0


@pytest.mark.slow
def test_calibrate_command_writes_a_record_the_leaderboard_recomputes(small_dataset, tmp_path, capsys):
    from benchmark.calibration_record import validation_errors, verify_calibration
    from cli import main

    out = tmp_path / "calibration"
    assert main(["calibrate", "--method", "capsules19,skelshell-tof1", "--data", str(small_dataset), "--public-split",
                 "--observation",
                 "tof-1", "--queries", "300", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "| skelshell-tof1 | tof-1 | normalised" in printed and "| capsules19 | tof-1 | per_band" in printed
    chosen = [line.split(" | ")[0].strip("| ") for line in printed.splitlines() if " * | " in line]
    assert sorted(chosen) == ["capsules19", "skelshell-tof1"]          # val's choice named, once per method
    record = json.loads((out / "skelshell-tof1.json").read_text())
    assert validation_errors(record) == [] and record["uncertainty"] is True
    assert set(record["results"]) == {"0.01", "0.001"}
    capsules = json.loads((out / "capsules19.json").read_text())
    assert capsules["uncertainty"] is False and "normalised" not in capsules["results"]["0.01"]
    assert verify_calibration(out / "skelshell-tof1.json", record, small_dataset) == []

    tampered = json.loads(json.dumps(record))
    tampered["results"]["0.01"]["global"]["test"]["violation_rate"] = 0.0
    (out / "tampered.json").write_text(json.dumps(tampered))
    problems = verify_calibration(out / "tampered.json", tampered, small_dataset)
    assert any("violation_rate" in p for p in problems)
    tampered = json.loads(json.dumps(record))
    tampered["dataset"]["people"]["test"]["subjects"] += 9                  # claims more people than it saw
    (out / "tampered.json").write_text(json.dumps(tampered))
    assert any("dataset people" in p for p in verify_calibration(out / "tampered.json", tampered, small_dataset))

    from leaderboard.build import build_leaderboard

    (out / "tampered.json").unlink()
    built = build_leaderboard(out, [small_dataset], tmp_path / "site")
    assert not built.skipped and len(built.rendered) == 2
    text = built.markdown.read_text()
    assert "## Not ranked (public split): Safety margins at alpha = 1 %" in text    # scored on the public split
    assert "| skelshell-tof1 | tof-1 | normalised" in text and "## Which method for which camera" not in text
    people = record["dataset"]["people"]
    assert f"val frames ({people['val']['sequences']} sequences of {people['val']['subjects']} subjects)" in text

    assert main(["calibrate", "--method", "capsules19", "--data", str(small_dataset), "--alpha", "2",
                 "--out", str(out)]) == 2


def test_a_calibrated_margin_is_subtracted_from_the_field(small_dataset, tmp_path):
    from baselines.registry import make_method
    from benchmark.planning.margins import Margin, MarginedMethod, calibrated_margin
    from core.errors import UserError
    from dataset.frames import load_eval_set

    fitted = {"global": 0.02, "per_band": {"lt_1cm": 0.01, "1_5cm": 0.02, "5_25cm": 0.03, "ge_25cm": 0.04},
              "normalised": None}
    inner = make_method("capsules19")
    margined = MarginedMethod(inner, Margin("calibrated", None, "per_band", 0.01, fitted, "test"))
    data = load_eval_set(small_dataset, frames=1, queries=200)
    obs = data.observation(0, inner.inputs)
    pred = inner.query(inner.prepare(obs), data.query_points[0])
    shifted = margined.query(margined.prepare(obs), data.query_points[0])
    expected = pred - np.array([0.01, 0.02, 0.03, 0.04])[band_index(pred.astype(np.float64))]
    np.testing.assert_allclose(shifted, expected, atol=1e-6)
    assert margined.name == "capsules19" and margined.get_params() == inner.get_params()
    with pytest.raises(UserError, match="does not exist"):
        calibrated_margin("capsules19", tmp_path, "tof-1", 0.01)
