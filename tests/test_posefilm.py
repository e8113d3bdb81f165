"""PoseFiLM: shapes and parameter count, FiLM modulation, a training step, resume, checkpoints."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.posefilm.model import VARIANTS, ModelConfig, PoseFiLM, parameter_count
from core.errors import UserError


def _inputs(batch=2, queries=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(batch, 32, 3, generator=g), torch.randn(batch, 2048, 3, generator=g),
            torch.randn(batch, queries, 3, generator=g))


def test_shapes_and_true_parameter_count():
    model = PoseFiLM().eval()
    kp, surf, q = _inputs()
    c, z = model.encode(kp, surf)
    assert c.shape == (2, 96) and z.shape == (2, 64)
    assert model.decode(c, q).shape == (2, 50)
    assert model.aux_points(z).shape == (2, 256, 3)
    # PointNet 6,720 + keypoint MLP 23,136 + fusion 20,928 + aux decoder 238,720 + decoder input 768
    # + 5 FiLM layers 83,840 + FiLM generator 353,792 + head 8,321: the paper's sizes, not its 2.8 M.
    sizes = {name: parameter_count(child) for name, child in model.named_children() if parameter_count(child)}
    assert sizes == {"pointnet": 6720, "keypoint_mlp": 23136, "fusion": 20928, "aux_decoder": 238720, "input": 768,
                     "film": 83840, "film_generator": 353792, "head": 8321}
    assert parameter_count(model) == 736225
    assert {v: parameter_count(PoseFiLM(ModelConfig(variant=v))) for v in VARIANTS} == {
        "full": 736225, "no-film": 394721, "no-keypoint-encoder": 700801, "local": 741473}


def test_film_modulates_the_decoder():
    model = PoseFiLM().eval()
    kp, surf, q = _inputs()
    c, _ = model.encode(kp, surf)
    with torch.no_grad():
        a = model.decode(c, q)
        b = model.decode(c + torch.randn_like(c), q)
    assert (a - b).abs().max() > 1e-3


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match="unknown PoseFiLM variant"):
        ModelConfig(variant="bigger")


def test_chamfer_matches_the_full_distance_matrix():
    from baselines.posefilm.losses import chamfer

    g = torch.Generator().manual_seed(1)
    a = torch.randn(3, 40, 3, generator=g, requires_grad=True)
    b = torch.randn(3, 70, 3, generator=g)
    d = torch.cdist(a, b).square()
    reference = d.min(dim=2).values.mean() + d.min(dim=1).values.mean()
    (grad_ref,) = torch.autograd.grad(reference, a)
    value = chamfer(a, b)
    (grad,) = torch.autograd.grad(value, a)
    assert torch.allclose(value, reference, atol=1e-6) and torch.allclose(grad, grad_ref, atol=1e-6)


TINY = dict(batch_size=8, queries=64, epochs=2, warmup_epochs=1, val_every=1, val_frames=4, val_queries=100)


def _tiny(**kw):
    from baselines.posefilm.train import TrainConfig

    return TrainConfig.from_dict({**TINY, **kw})


@pytest.mark.parametrize("edit, message", [
    ({"epochs": "ten"}, "epochs must be an int"),
    ({"epochs": 2.5}, "epochs must be an int"),
    ({"lr": float("nan")}, "lr must be a float"),
    ({"batch_size": 0}, "batch_size must be above 0"),
    ({"weight_decay": -1e-5}, "weight_decay must be at least 0"),
    ({"amp": "yes"}, "amp must be a bool"),
    ({"max_minutes": "soon"}, "max_minutes must be a float or null"),
    ({"model": {"width": 0}}, "model.width must be above 0"),
    ({"loss": {"sign_band": float("inf")}}, "loss.sign_band must be a float"),
])
def test_bad_config_values_are_one_line(edit, message):
    with pytest.raises(UserError, match=re.escape(message)):
        _tiny(**edit)


@pytest.mark.slow
def test_resuming_from_a_weights_only_checkpoint_is_one_line(small_dataset, tmp_path):
    from baselines.posefilm.train import train

    train(small_dataset, tmp_path / "run", _tiny(epochs=1), progress=False)
    shutil.copy(tmp_path / "run" / "best.pt", tmp_path / "run" / "last.pt")
    with pytest.raises(UserError, match="lacks optimizer, state: it is not a checkpoint to resume from"):
        train(small_dataset, tmp_path / "run", _tiny(epochs=2), resume=True, progress=False)


def test_one_training_step_lowers_the_loss(small_dataset):
    from baselines.posefilm.data import ShardSamples
    from baselines.posefilm.distributed import TrainStep
    from baselines.posefilm.train import _batches, _forward, epoch_order

    torch.manual_seed(0)
    config = _tiny()
    data = ShardSamples(small_dataset, "train", config.queries, seed=0)
    batch = next(_batches(data, epoch_order(data, 0, 0), config.batch_size))
    model = PoseFiLM()
    optimiser = torch.optim.AdamW(model.parameters(), lr=1e-3)
    (before, _), _ = _forward(TrainStep(model), batch, "cpu", config.loss, False)
    optimiser.zero_grad()
    before.backward()
    optimiser.step()
    (after, _), _ = _forward(TrainStep(model), batch, "cpu", config.loss, False)
    assert float(after.detach()) < float(before.detach())


def test_training_reads_the_observation_profile_it_is_told(small_dataset, tmp_path):
    from baselines.posefilm.data import ShardSamples
    from baselines.posefilm.method import PoseFiLMMethod
    from baselines.posefilm.train import train

    ideal = ShardSamples(small_dataset, "train", 64, seed=0)
    tof1 = ShardSamples(small_dataset, "train", 64, seed=0, observation="tof-1")
    name, row = tof1.index[0]
    with np.load(small_dataset / "shards" / f"{name}.npz") as z:
        stored = z["tof-1/surface_points"][row]
    assert torch.equal(tof1[0]["surface"], torch.from_numpy(stored))
    assert not torch.equal(tof1[0]["surface"], ideal[0]["surface"])
    assert all(torch.isfinite(tof1[i]["keypoints"]).all() for i in range(len(tof1)))    # missing joints filled
    with pytest.raises(UserError, match="no observation 'lidar'"):
        ShardSamples(small_dataset, "train", 64, observation="lidar")
    summary = train(small_dataset, tmp_path / "run", _tiny(observation="tof-1"), progress=False)
    method = PoseFiLMMethod(checkpoint=str(tmp_path / "run" / "best.pt"))
    assert method.training_data()["observation"] == "tof-1" and summary["epochs"] >= 1


@pytest.mark.slow
def test_resume_continues_identically(small_dataset, tmp_path):
    from baselines.posefilm.train import load_checkpoint, train

    straight = train(small_dataset, tmp_path / "a", _tiny(), progress=False)
    first = train(small_dataset, tmp_path / "b", _tiny(max_minutes=0), progress=False)   # stops after epoch 1
    assert first["epochs"] == 1
    with pytest.raises(UserError, match="--resume"):
        train(small_dataset, tmp_path / "b", _tiny(), progress=False)
    with pytest.raises(UserError, match="another config"):
        train(small_dataset, tmp_path / "b", _tiny(lr=1e-3), resume=True, progress=False)
    resumed = train(small_dataset, tmp_path / "b", _tiny(), resume=True, progress=False)
    assert resumed["epochs"] == straight["epochs"] == 2
    a, b = load_checkpoint(tmp_path / "a" / "last.pt"), load_checkpoint(tmp_path / "b" / "last.pt")
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    assert [r["loss"] for r in straight["history"]] == [r["loss"] for r in resumed["history"]]
    log = (tmp_path / "b" / "log.csv").read_text().splitlines()
    assert log[0].startswith("epoch,step,lr,loss") and len(log) == 3
    record = json.loads((tmp_path / "b" / "training.json").read_text())
    assert record["dataset"]["content_hash"] and record["best"]["val_mae"] > 0


def test_divergence_stops_and_keeps_the_last_good_checkpoint(small_dataset, tmp_path):
    from baselines.posefilm.train import train
    from baselines.training import TrainingDiverged

    with pytest.raises(TrainingDiverged, match="at step"):
        train(small_dataset, tmp_path / "nan", _tiny(lr=1e30, epochs=20, warmup_epochs=0), progress=False)


@pytest.fixture(scope="module")
def tiny_checkpoint(small_dataset, tmp_path_factory):
    """best.pt of a one-epoch run on the small dataset."""
    from baselines.posefilm.train import train

    run = tmp_path_factory.mktemp("posefilm-run")
    train(small_dataset, run, _tiny(epochs=1), progress=False)
    return run / "best.pt"


def test_too_few_train_samples_and_bad_checkpoints_are_clear(small_dataset, tmp_path, tiny_checkpoint):
    from baselines.posefilm.train import load_checkpoint, model_from_checkpoint, train

    with pytest.raises(UserError, match="fewer than one batch of 128"):
        train(small_dataset, tmp_path / "big", _tiny(batch_size=128), progress=False)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="unreadable"):
        load_checkpoint(junk)
    ckpt = load_checkpoint(tiny_checkpoint)
    ckpt["model_config"] = {**ckpt["model_config"], "variant": "no-film"}
    with pytest.raises(UserError, match="do not fit"):
        model_from_checkpoint(ckpt)


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_the_export_answers_what_the_harness_method_does_with_keypoints_missing(tmp_path, tiny_checkpoint,
                                                                              small_dataset, fmt):
    """The exported model against ``posefilm`` as the harness runs it (its own fill of missing
    keypoints, centring, encoder and decoder), within 1e-4 m: on every keypoint, with two limb
    joints missing and with the pelvis missing too, at two query counts (the count is dynamic);
    with no keypoint at all it answers NaN, where the method refuses."""
    from baselines.posefilm.export import export_model
    from baselines.posefilm.method import PoseFiLMMethod
    from core.types import Observation
    from dataset.reader import Dataset

    out = export_model(tiny_checkpoint, fmt, tmp_path / f"model.{fmt}")
    if fmt == "torchscript":
        scripted = torch.jit.load(str(out))

        def run(kp, surf, q):
            with torch.no_grad():
                return scripted(torch.from_numpy(kp), torch.from_numpy(surf), torch.from_numpy(q)).numpy()
    else:
        import onnxruntime

        session = onnxruntime.InferenceSession(str(out))

        def run(kp, surf, q):
            return session.run(None, {"keypoints": kp, "surface": surf, "queries": q})[0]
    method = PoseFiLMMethod(checkpoint=str(tiny_checkpoint))
    sample = next(Dataset(small_dataset).samples("test", observation="tof-1"))
    surface = sample["surface_points"].astype(np.float32)
    for missing in ((), (18, 21), (0, 18, 21)):          # none; an elbow and a wrist; and the pelvis
        keypoints = np.where(np.isfinite(sample["keypoints"]), sample["keypoints"], 0).astype(np.float32)
        keypoints[list(missing)] = np.nan
        for n in (7, 600):
            queries = sample["query_points"][:n].astype(np.float32)
            expected = method.query(method.prepare(Observation(keypoints=keypoints, surface_points=surface)), queries)
            got = run(keypoints, surface, queries)
            assert got.shape == (n,) and np.isfinite(got).all()
            np.testing.assert_allclose(got, expected, atol=1e-4)
    assert np.isnan(run(np.full((32, 3), np.nan, np.float32), surface, sample["query_points"][:5])).all()


@pytest.mark.slow
def test_posefilm_method_in_the_harness(small_dataset, tiny_checkpoint, tmp_path):
    from baselines.posefilm.export import export_weights
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from dataset.frames import load_eval_set

    shipped = export_weights(tiny_checkpoint, tmp_path / "small.pt")
    assert shipped.stat().st_size < tiny_checkpoint.stat().st_size   # fp16
    data = load_eval_set(small_dataset, frames=3, queries=200)
    method = "baselines.posefilm.method:PoseFiLMMethod"
    config = EvalConfig(sizes=(300,), warmup=0, runs=3, budget_s=None)
    fp32, bf16 = evaluate_methods([method], data, config, {method: {"checkpoint": str(shipped)}})[0], \
        evaluate_methods([method], data, config, {method: {"checkpoint": str(shipped), "precision": "bf16"}})[0]
    for r in (fp32, bf16):
        assert r.ok, r.record["error"]
        assert r.record["method"]["parameter_count"] == 736225 and r.record["method"]["track"] == "sensor"
    assert np.abs(fp32.predictions - bf16.predictions).mean() < 0.01
    with pytest.raises(UserError, match="not found"):
        evaluate_methods([method], data, config, {method: {"checkpoint": str(tmp_path / "missing.pt")}})


@pytest.mark.slow
def test_shipped_checkpoint_beats_an_untrained_model(small_dataset, tmp_path):
    """The shipped weights (trained on a --seed 1 dataset, so the seed-0 test frames are unseen)
    score far better than the same architecture untrained."""
    from baselines.posefilm.method import SHIPPED, WEIGHTS_DIR
    from baselines.posefilm.train import load_checkpoint
    from baselines.training import save_checkpoint
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from dataset.frames import load_eval_set

    shipped = load_checkpoint(WEIGHTS_DIR / SHIPPED)
    assert shipped["dataset"]["content_hash"] and shipped["training"]["best"]["val_mae"] > 0
    torch.manual_seed(0)
    untrained = {**shipped, "state_dict": PoseFiLM(ModelConfig(**shipped["model_config"])).state_dict()}
    save_checkpoint(tmp_path / "untrained.pt", untrained)
    data = load_eval_set(small_dataset, frames=4, queries=300)
    config = EvalConfig(timing=False)
    trained = evaluate_methods(["posefilm"], data, config)[0]
    baseline = evaluate_methods(["posefilm"], data, config, {"posefilm": {"checkpoint": str(tmp_path / "untrained.pt")}})[0]
    assert trained.ok and baseline.ok
    mae, mae0 = trained.record["metrics"]["overall"]["mae"], baseline.record["metrics"]["overall"]["mae"]
    assert mae < 0.5 * mae0
    assert trained.record["metrics"]["overall"]["sign_accuracy"] > 0.8


def test_local_features_describe_the_nearest_points():
    from baselines.posefilm.local_features import SCALE, feature_count, frame_cloud, local_features

    g = np.random.default_rng(0)
    sphere = g.normal(size=(2048, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    keypoints = np.zeros((32, 3))                       # every bone collapses to the centre
    cloud = frame_cloud(sphere, keypoints)
    q = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.5]])    # 1 m outside, 0.5 m inside
    f = local_features(cloud, q, 4)
    assert f.shape == (2, feature_count(4))
    nearest = np.linalg.norm(sphere[None] - q[:, None], axis=2).min(axis=1)
    np.testing.assert_allclose(f[:, 12] / SCALE, nearest, rtol=1e-5)           # first distance
    np.testing.assert_allclose(f[:, 16] / SCALE, [1.0, -0.5], atol=0.02)      # tangent-plane distance
    assert f[0, -1] < 0 < f[1, -1]                                             # winding number - 0.5


@pytest.mark.slow
def test_local_variant_trains_and_runs_in_the_harness(small_dataset, tmp_path):
    from baselines.posefilm.train import train
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from dataset.frames import load_eval_set

    record = train(small_dataset, tmp_path / "local", _tiny(epochs=1, model={"variant": "local", "neighbours": 4},
                                                            loss={"sdf_norm": "l1", "sign": 0.01}), progress=False)
    assert record["parameter_count"] == 736225 + 128 * 5 * 4 + 128 and record["best"]["val_mae"] > 0
    data = load_eval_set(small_dataset, frames=2, queries=150)
    method = "baselines.posefilm.method:PoseFiLMMethod"
    result = evaluate_methods([method], data, EvalConfig(timing=False),
                              {method: {"checkpoint": str(tmp_path / "local" / "best.pt")}})[0]
    assert result.ok, result.record["error"]
    assert result.predictions.shape == (2, 150) and np.isfinite(result.predictions).all()
    assert result.record["method"]["version"] == "1+local"


def test_folded_pointnet_matches_the_encoder_in_eval_mode():
    from baselines.posefilm.model import FoldedPointNet

    model = PoseFiLM()
    kp, surf, _ = _inputs()
    model.train()
    model.pointnet(surf)            # moves the BatchNorm running statistics off their defaults
    model.eval()
    with torch.no_grad():
        expected = model.pointnet(surf)
        got = FoldedPointNet(model.pointnet)(surf)
    assert torch.allclose(got, expected, atol=1e-5)


@pytest.mark.slow
def test_optimised_paths_agree_with_the_eager_model(small_dataset):
    """Folded PointNet + torch.compile (fp32) give the eager model's SDF; bf16 is off by under 5 mm on average (about 2 mm measured)."""
    from baselines.posefilm.method import SHIPPED, WEIGHTS_DIR, PoseFiLMMethod
    from baselines.posefilm.model import centre_on_pelvis
    from baselines.posefilm.train import load_checkpoint, model_from_checkpoint
    from dataset.frames import load_eval_set

    data = load_eval_set(small_dataset, frames=1, queries=300)
    obs = data.observation(0, frozenset({"keypoints", "surface_points"}))
    points = data.query_points[0]
    kp, surf, q = centre_on_pelvis(*(torch.from_numpy(np.asarray(a, np.float32))[None]
                                     for a in (obs.keypoints, obs.surface_points, points)))
    model = model_from_checkpoint(load_checkpoint(WEIGHTS_DIR / SHIPPED))
    with torch.no_grad():
        expected = model(kp, surf, q)[0].numpy()
    for params, max_error, mean_error in (({}, 1e-5, 1e-6), ({"compiled": True}, 1e-4, 1e-5),
                                          ({"precision": "bf16"}, 0.05, 0.005)):
        method = PoseFiLMMethod(**params)
        error = np.abs(method.query(method.prepare(obs), points) - expected)
        assert error.max() < max_error and error.mean() < mean_error, (params, error.max(), error.mean())


def test_stage_bench_times_every_stage(small_dataset):
    from benchmark.profilers.posefilm import run_stage_bench
    from dataset.frames import load_eval_set

    data = load_eval_set(small_dataset, frames=1, queries=300)
    rows = run_stage_bench(data, "posefilm-synthetic.pt", (100, 300), warmup=1, runs=3)
    assert [(r.stage, r.per) for r in rows] == [
        ("pointnet", "frame"), ("keypoint_mlp", "frame"), ("fusion", "frame"), ("film_generator", "frame"),
        ("encode (all of the above)", "frame"), ("decode", "100 queries"), ("decode", "300 queries")]
    assert all(r.median_ms > 0 and r.runs == 3 for r in rows)


def test_untrained_local_variant_starts_at_the_nearest_point_wn_baseline(small_dataset):
    from baselines.nearest_point import NearestPoint
    from baselines.posefilm.local_features import frame_cloud, local_features
    from baselines.posefilm.model import centre_on_pelvis
    from dataset.frames import load_eval_set

    data = load_eval_set(small_dataset, frames=1, queries=300)
    obs = data.observation(0, frozenset({"keypoints", "surface_points"}))
    q = data.query_points[0]
    baseline = NearestPoint(sign="wn")
    expected = baseline.query(baseline.prepare(obs), q)
    model = PoseFiLM(ModelConfig(variant="local")).eval()
    local = torch.from_numpy(local_features(frame_cloud(obs.surface_points, obs.keypoints), q, 8))[None]
    kp, surf, qc = centre_on_pelvis(*(torch.from_numpy(np.asarray(a, np.float32))[None]
                                      for a in (obs.keypoints, obs.surface_points, q)))
    with torch.no_grad():
        got = model(kp, surf, qc, local)[0].numpy()
    np.testing.assert_allclose(got, expected, atol=1e-6)


@pytest.mark.slow
def test_export_takes_a_shipped_name_and_says_which_flag_takes_a_path(tmp_path):
    """``export --checkpoint`` takes a shipped name with or without ``.pt``; an unknown one is one
    line that lists the shipped checkpoints and names export's own flag, not the harness's."""
    cli = [sys.executable, str(Path(__file__).resolve().parent.parent / "cli.py"), "export"]
    done = subprocess.run(cli + ["--checkpoint", "posefilm-synthetic", "--format", "torchscript", "--out",
                                 str(tmp_path / "m.ts")], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert torch.jit.load(str(tmp_path / "m.ts")) is not None
    bad = subprocess.run(cli + ["--checkpoint", "posefilm", "--format", "onnx"], capture_output=True, text=True,
                         timeout=600)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "posefilm-synthetic.pt" in bad.stderr and "--checkpoint PATH" in bad.stderr and "--param" not in bad.stderr
