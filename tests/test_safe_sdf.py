"""``runtime/safe_sdf.py``: margin-applied distances and gradients from a calibration record,
the same margins the planner applies, and the flags a robot engineer needs (a margin that missed
alpha on test, a val split too thin for alpha), shown by ``calibrate`` and the leaderboard too."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from baselines.registry import make_method
from benchmark.planning.margins import MarginedMethod, calibrated_margin
from benchmark.report import calibration_table
from dataset.reader import Dataset
from runtime.safe_sdf import PRED_BANDS, SafeSDF, band_index, best_variant

ROOT = Path(__file__).resolve().parent.parent
CALIBRATION = ROOT / "leaderboard/results/heldout20-seed2/1.5.0/tof-1/calibration"
RECORD = json.loads((CALIBRATION / "skelshell-tof1.json").read_text())


@pytest.fixture(scope="module")
def frame(small_dataset):
    ds = Dataset(small_dataset)
    sample = next(ds.samples("test", observation="tof-1"))
    return ds.observation(sample, make_method("skelshell-tof1").inputs), sample["query_points"][:400]


def test_the_margin_is_val_s_choice_and_the_planner_s(frame):
    """``best`` is the variant that gave up the least clearance on val; the distances are the
    method's less that variant's margin, band by band, and equal what the planner's
    :class:`MarginedMethod` returns from the same record."""
    obs, queries = frame
    method = make_method("skelshell-tof1")
    safe = SafeSDF(method, RECORD, alpha=0.01)
    assert safe.variant == best_variant(RECORD["results"], 0.01) == "per_band"
    pred = method.query(method.prepare(obs), queries).astype(np.float64)
    bands = RECORD["results"]["0.01"]["per_band"]["band_margins_m"]
    expected = pred - np.array([bands[name] for name, _, _ in PRED_BANDS])[band_index(pred)]
    got = safe(queries, observation=obs)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    planner = MarginedMethod(method, calibrated_margin("skelshell-tof1", CALIBRATION, "tof-1", 0.01))
    np.testing.assert_array_equal(got, planner.query(planner.prepare(obs), queries))
    normalised = SafeSDF(method, RECORD, alpha=0.01, variant="normalised")
    pred, spread = method.query_with_uncertainty(method.prepare(obs), queries)
    np.testing.assert_allclose(normalised(queries, observation=obs),
                               pred - RECORD["results"]["0.01"]["normalised"]["spread_scale"] * spread, atol=1e-6)


def test_the_gradient_is_the_margined_field_s(frame):
    """A per-band margin is constant within a band, so the gradient is the field's own (the
    analytic capsule SDF here: unit length off the seams); under ``normalised`` it carries the
    spread's gradient too."""
    obs, queries = frame
    capsules = make_method("capsules19")
    record = copy.deepcopy(RECORD)
    record["method"]["name"] = "capsules19"
    safe = SafeSDF(capsules, record, alpha=0.01, variant="global")
    state = capsules.prepare(obs)
    step = 1e-3
    grad = safe.gradient(queries, observation=obs, step=step)
    own = capsules.gradient(state, queries)
    around = np.stack([capsules.gradient(state, queries + d) for d in np.concatenate([np.eye(3), -np.eye(3)]) * step])
    smooth = np.abs(around - own[None]).max(axis=(0, 2)) < 0.05           # no capsule seam within the step
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(grad[smooth], own[smooth], atol=5e-3)    # both differences of float32 values
    sk = make_method("skelshell-tof1")
    plain = SafeSDF(sk, RECORD, alpha=0.01, variant="global").gradient(queries, observation=obs)
    spread = SafeSDF(sk, RECORD, alpha=0.01, variant="normalised").gradient(queries, observation=obs)
    assert plain.shape == spread.shape == (len(queries), 3) and not np.allclose(plain, spread)
    state, q = sk.prepare(obs), RECORD["results"]["0.01"]["normalised"]["spread_scale"]
    steps = np.concatenate([np.eye(3), -np.eye(3)]) * 1e-3
    sigma = np.stack([sk.uncertainty(state, queries + d) for d in steps]).astype(np.float64)
    spread_gradient = ((sigma[:3] - sigma[3:]) / 2e-3).T
    np.testing.assert_allclose(spread, plain - q * spread_gradient, atol=2e-3)   # the field's less q x the spread's


def test_a_margin_that_missed_alpha_or_rests_on_few_points_is_flagged(frame):
    """The robot's warnings, and the same marks in calibrate's table (which also names val's choice)."""
    assert SafeSDF(make_method("skelshell-tof1"), RECORD).warnings == []
    bad = copy.deepcopy(RECORD)
    block = bad["results"]["0.01"]["per_band"]
    block["test"]["violation_rate"], block["test"]["violation_rate_ci95"] = 0.026, [0.018, 0.034]
    block["calibration"]["points"] = 700
    safe = SafeSDF(make_method("skelshell-tof1"), bad)
    assert safe.warnings == ["misses alpha on test: 2.60 % violations against 1 %, its 95 % interval above it",
                             "val has 700 points within 0.25 m of the body, too few for alpha = 1 % (fewer than 10 "
                             "beyond the margin); calibrate on more frames"]
    assert "misses alpha" in repr(safe)
    table = calibration_table([bad], 0.01)
    row = next(line for line in table.splitlines() if "| per_band * |" in line)
    assert "| 2.60 !! |" in row
    assert "warning: skelshell-tof1 under tof-1: val has 700 points" in table
    assert "| global |" in table and "| global * |" not in table and "2.60 !" not in table.replace(row, "")
    block["test"]["violation_rate_ci95"] = [0.008, 0.044]                   # above alpha, but not clearly
    assert SafeSDF(make_method("skelshell-tof1"), bad).warnings[0] == ("test violations 2.60 % above alpha 1 %, within "
                                                                       "their 95 % interval")
    assert "| 2.60 ! |" in calibration_table([bad], 0.01)


def test_bad_records_and_models_get_clear_errors():
    with pytest.raises(ValueError, match="holds no alpha 0.05"):
        SafeSDF(make_method("skelshell-tof1"), RECORD, alpha=0.05)
    with pytest.raises(ValueError, match="not a calibration record"):
        SafeSDF(make_method("skelshell-tof1"), {"kind": "result"})
    with pytest.raises(ValueError, match="normalised margin scales the method's own spread"):
        SafeSDF(lambda q, **arrays: np.zeros(len(q)), RECORD, variant="normalised")
    with pytest.raises(ValueError, match="pass the frame as observation="):
        SafeSDF(make_method("skelshell-tof1"), RECORD)(np.zeros((3, 3)))
