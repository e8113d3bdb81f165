"""Learning curves: reading training records of both trainers, the power-law extrapolation, the plot."""

import json

import numpy as np
import pytest

from benchmark.learning_curves import extrapolate, read_curve


def _posefilm_record(path, maes, batch=64, queries=256, steps_per_epoch=70, threads=1):
    history = [{"epoch": e + 1, "step": (e + 1) * steps_per_epoch, "seconds": 60.0 * (e + 1),
                "val_mae": m if m is not None else ""} for e, m in enumerate(maes)]
    path.write_text(json.dumps({"config": {"batch_size": batch, "queries": queries}, "threads": threads,
                                "history": history}))
    return path


def test_posefilm_records_count_steps_times_batch_times_queries(tmp_path):
    curve = read_curve(_posefilm_record(tmp_path / "t.json", [None, 0.05, None, 0.04], threads=2), "pf")
    assert curve.label == "pf" and list(curve.val_mae) == [0.05, 0.04]        # epochs without validation skipped
    assert list(curve.queries) == [2 * 70 * 64 * 256, 4 * 70 * 64 * 256]
    assert curve.cpu_hours[1] == pytest.approx(4 * 60 * 2 / 3600)


def test_a_power_law_is_recovered_and_extrapolated(tmp_path):
    epochs = np.arange(1, 11)
    maes = 0.2 * (epochs * 70 * 64 * 256.0) ** -0.25
    fit = extrapolate(read_curve(_posefilm_record(tmp_path / "t.json", list(maes))), target=maes[-1] / 2)
    assert fit["queries"]["exponent"] == pytest.approx(0.25, rel=1e-6)
    assert fit["queries"]["at_target"] == pytest.approx(10 * 70 * 64 * 256 * 2 ** 4, rel=1e-6)
    flat = extrapolate(read_curve(_posefilm_record(tmp_path / "f.json", [0.05, 0.05, 0.06, 0.07])), target=0.01)
    assert flat["queries"]["at_target"] is None                                  # a rising curve never gets there


def test_cli_draws_the_curves_of_a_real_training_run(small_dataset, tmp_path):
    from baselines.skelshell.train import SkelShellConfig, train
    from cli import main

    train(small_dataset, tmp_path / "run", SkelShellConfig.from_dict(
        {"queries": 64, "epochs": 3, "batch_size": 256, "val_frames": 2, "val_queries": 100,
         "net": {"hidden": [8]}}))
    out = tmp_path / "curves.png"
    assert main(["curves", "--training", f"{tmp_path / 'run' / 'training.json'}=ours", "--out", str(out),
                 "--json", str(tmp_path / "fit.json")]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "fit.json").read_text())["ours"]["final_val_mae"] > 0
    assert main(["curves", "--training", str(tmp_path / "missing.json"), "--out", str(out)]) == 2
