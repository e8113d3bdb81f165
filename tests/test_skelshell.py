"""SkelShell (ours): its features against independent geometry, rigid-motion invariance, the
cameras' free space, the folded inference network against the torch model, training and
resume, the shipped checkpoints; and the two readings of the paper's loss."""

import json

import numpy as np
import pytest
import torch

from baselines.geometry import capsule_sdf, fill_missing_keypoints, skeleton
from baselines.skelshell.features import (CELL_PX, FREE_CLIP, SCALE, capsule_table, feature_count, frame_state,
                                          query_feature_count, query_features)
from baselines.skelshell.model import FoldedNet, NetConfig, SkelShellNet
from core.errors import UserError
from core.types import Camera, Observation
from generators.sensors.profiles import AZURE_NFOV

TINY = {"method": "skelshell", "queries": 128, "epochs": 2, "batch_size": 512, "val_frames": 3, "val_queries": 200,
        "net": {"neighbours": 4, "hidden": [16, 16]}}


def _frame(small_dataset, observation="tof-1", frame=0):
    from baselines.skelshell.train import INPUTS
    from dataset.frames import load_eval_set

    data = load_eval_set(small_dataset, "val", frames=2, queries=300, observation=observation, check=False)
    return data.observation(frame, INPUTS), np.array(data.query_points[frame]), data


def test_capsule_prior_and_nearest_distance_match_independent_geometry(small_dataset):
    from baselines.capsules import RADIUS_FRACTIONS
    from baselines.geometry import stature

    obs, queries, _ = _frame(small_dataset)
    q = query_features(frame_state(obs), queries, 4)
    keypoints = fill_missing_keypoints(obs.keypoints)
    prior = capsule_sdf(queries.astype(np.float64), *skeleton(keypoints), RADIUS_FRACTIONS * stature(keypoints))
    brute = np.sqrt(((queries[:, None] - obs.surface_points[None]) ** 2).sum(-1)).min(1)
    assert np.abs(q.prior - prior).max() < 1e-4
    assert np.abs(q.nearest - brute).max() < 1e-5
    state = frame_state(obs)                    # the k nearest points' offsets, in the body frame, and their plane
    order = np.argsort(((queries[:, None] - obs.surface_points[None]) ** 2).sum(-1), axis=1)[:, :4]
    offsets = queries[:, None] - obs.surface_points[order]                       # (N, 4, 3) metres, world
    body = np.einsum("nkd,rd->nkr", offsets, state.frame).reshape(len(queries), 12)
    assert np.abs(q.values[:, 10:22] / SCALE - body).max() < 1e-5
    p = obs.surface_points[order[:, :3]]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    assert np.abs(np.abs(q.values[:, 26] / SCALE) - np.abs((offsets[:, 0] * normal).sum(1))).max() < 1e-5
    assert q.values.shape == (len(queries), query_feature_count(4)) and np.isfinite(q.values).all()
    assert q.full(capsule_table(frame_state(obs))).shape[1] == feature_count(4)


def test_features_do_not_change_when_the_scene_turns_and_moves(small_dataset):
    """Rotating the person, the cameras and the queries about z and moving them leaves every
    feature as it was (offsets are in the body frame, depths in the camera's)."""
    obs, queries, _ = _frame(small_dataset)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    shift = np.array([0.8, -1.3, 0.0])
    move = np.eye(4)
    move[:3, :3], move[:3, 3] = rot, shift
    turned = Observation(keypoints=obs.keypoints @ rot.T + shift,
                         surface_points=(obs.surface_points @ rot.T + shift).astype(np.float32),
                         keypoint_confidence=obs.keypoint_confidence,
                         cameras=tuple(Camera(move @ cam.pose, cam.model) for cam in obs.cameras))
    a = query_features(frame_state(obs), queries, 4)
    b = query_features(frame_state(turned), (queries @ rot.T + shift).astype(np.float32), 4)
    same = a.capsule == b.capsule                          # a query on the seam of two capsules may flip
    assert same.mean() > 0.98
    assert np.abs(a.values[same] - b.values[same]).max() < 2e-3    # float32 rounding of metre coordinates, x SCALE
    diff = np.abs(capsule_table(frame_state(obs)) - capsule_table(frame_state(turned)))
    assert diff[:, :21].max() < 1e-4                       # one-hot, radius: exact up to rounding
    assert np.median(diff) < 1e-4                          # the fit moves only where a point sits on a seam


def test_free_space_says_in_front_behind_and_empty():
    """A camera at the origin looking along +z at a wall of points 2 m away."""
    g = np.random.default_rng(0)
    wall = np.column_stack([g.uniform(-0.3, 0.3, 4000), g.uniform(-0.3, 0.3, 4000), np.full(4000, 2.0)])
    pose = np.eye(4)
    keypoints = np.zeros((32, 3))
    keypoints[:, 2] = 2.1
    keypoints[:, 1] = np.linspace(-0.5, 0.5, 32)      # a skeleton behind the wall, along y
    obs = Observation(keypoints=keypoints, surface_points=wall.astype(np.float32),
                      keypoint_confidence=np.ones(32, np.float32), cameras=(Camera(pose, AZURE_NFOV),))
    state = frame_state(obs)
    queries = np.array([[0.0, 0.0, 1.5], [0.0, 0.0, 2.4], [1.2, 0.0, 2.0], [0.0, 0.0, 0.2]], np.float32)
    v = query_features(state, queries, 4).values
    free, empty = v[:, -2] / SCALE, v[:, -1]
    assert free[0] == pytest.approx(-0.5, abs=0.02) and empty[0] == 0      # in front of the wall: free space
    assert free[1] == pytest.approx(0.4, abs=0.02) and empty[1] == 0       # behind it: hidden
    assert empty[2] == 1                                                   # its ray meets nothing: free
    assert free[3] == FREE_CLIP and empty[3] == 0                          # nearer than the camera's range
    assert state.depth_maps[0].depth.shape == (-(-576 // CELL_PX), -(-640 // CELL_PX))
    ideal = query_features(frame_state(Observation(keypoints=keypoints, surface_points=wall.astype(np.float32))),
                           queries, 4).values
    assert (ideal[:, -2:] == 0).all()


def test_the_folded_network_is_the_torch_model(small_dataset):
    obs, queries, _ = _frame(small_dataset)
    torch.manual_seed(0)
    model = SkelShellNet(NetConfig(neighbours=4, hidden=(32, 32))).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0, 0.3)
    state = frame_state(obs)
    q, table = query_features(state, queries, 4), capsule_table(state)
    model.set_normalisation(torch.from_numpy(q.full(table)))
    with torch.no_grad():
        expected = model(torch.from_numpy(q.full(table)), torch.from_numpy(q.nearest), torch.from_numpy(q.prior)).numpy()
    net = FoldedNet(model)
    got = net(q, net.frame_bias(table))
    assert got.dtype == np.float32 and np.abs(got - expected).max() < 1e-4 * max(1.0, np.abs(expected).max())


def test_an_untrained_network_answers_with_the_capsule_prior(small_dataset):
    obs, queries, _ = _frame(small_dataset)
    model = SkelShellNet(NetConfig()).eval()
    state = frame_state(obs)
    q = query_features(state, queries, 4)
    net = FoldedNet(model)
    gate = 1 / (1 + np.exp(2.0))                   # the head starts at zero weight, gate bias -2
    assert np.allclose(net(q, net.frame_bias(capsule_table(state))), (1 - gate) * q.prior, atol=1e-6)


@pytest.mark.slow
def test_training_resumes_identically_and_runs_in_the_harness(small_dataset, tmp_path):
    from baselines.skelshell.method import SkelShell
    from baselines.skelshell.train import SkelShellConfig, load_checkpoint, train
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from dataset.frames import load_eval_set

    config = SkelShellConfig.from_dict({**TINY, "observation": "tof-1"})
    straight = train(small_dataset, tmp_path / "a", config)
    first = train(small_dataset, tmp_path / "b", SkelShellConfig.from_dict({**TINY, "observation": "tof-1", "max_minutes": 0}))
    assert first["epochs"] == 1
    with pytest.raises(UserError, match="--resume"):
        train(small_dataset, tmp_path / "b", config)
    with pytest.raises(UserError, match="another config"):
        train(small_dataset, tmp_path / "b", SkelShellConfig.from_dict({**TINY, "lr": 1e-4}), resume=True)
    resumed = train(small_dataset, tmp_path / "b", SkelShellConfig.from_dict({**TINY, "observation": "tof-1",
                                                                             "max_minutes": 0}), resume=True)
    assert resumed["epochs"] == straight["epochs"] == 2
    a, b = load_checkpoint(tmp_path / "a" / "last.pt"), load_checkpoint(tmp_path / "b" / "last.pt")
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert [r["loss"] for r in straight["history"]] == [r["loss"] for r in resumed["history"]]
    assert straight["history"][-1]["queries_seen"] == straight["steps"] * 512

    method = SkelShell(checkpoint=str(tmp_path / "a" / "best.pt"))
    assert method.training_data()["observation"] == "tof-1" and method.training_data()["split"] == "train"
    data = load_eval_set(small_dataset, frames=3, queries=200, observation="tof-1")
    result = evaluate_methods(["skelshell"], data, EvalConfig(timing=False),
                              {"skelshell": {"checkpoint": str(tmp_path / "a" / "best.pt")}})[0]
    assert result.ok, result.record.get("error")
    assert result.record["method"]["training_data"]["observation"] == "tof-1"
    assert result.record["method"]["parameter_count"] == method.parameter_count()
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(UserError, match="unreadable"):
        SkelShell(checkpoint=str(tmp_path / "junk.pt"))
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(UserError, match="not a SkelShell checkpoint"):
        SkelShell(checkpoint=str(tmp_path / "other.pt"))
    with pytest.raises(UserError, match="unknown SkelShell config keys: lr_max"):
        SkelShellConfig.from_dict({"lr_max": 1})


def test_cli_trains_skelshell_from_its_config(small_dataset, tmp_path, capsys):
    from cli import main

    config = tmp_path / "c.json"
    config.write_text(json.dumps({**TINY, "epochs": 1}))
    assert main(["train", "--data", str(small_dataset), "--config", str(config), "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    assert capsys.readouterr().out.strip().endswith("best.pt")
    assert (tmp_path / "r" / "log.csv").read_text().startswith("epoch,step,lr,loss,val_mae")


@pytest.mark.slow
@pytest.mark.parametrize("name,observation", [("skelshell", "ideal"), ("skelshell-tof1", "tof-1")])
def test_shipped_checkpoints_beat_the_capsules_they_start_from(small_dataset, name, observation):
    """The shipped weights (trained on the --seed 1 set, whose people the seed-0 test split does
    not hold) are far better than the keypoint capsules under the profile they were trained for."""
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from dataset.frames import load_eval_set

    data = load_eval_set(small_dataset, frames=3, queries=300, observation=observation)
    ours, capsules = evaluate_methods([name, "capsules19"], data, EvalConfig(timing=False))
    assert ours.ok and capsules.ok, ours.record.get("error")
    assert ours.record["method"]["training_data"]["observation"] == observation
    assert ours.record["metrics"]["overall"]["mae"] < 0.7 * capsules.record["metrics"]["overall"]["mae"]


@pytest.mark.parametrize("reduction", ["mean", "sample_sum"])
def test_the_two_readings_of_the_paper_loss_have_the_optimum_the_derivation_gives(reduction):
    """P near-surface queries at g = 2 cm, all in the sign band: minimising the SDF term plus
    0.1 x the sign term moves f to the fixed point of f - g = c sigmoid(-10 f) with
    c = N / (2 N_band) = 1/2 (the mean, 11 cm off) or 1 / (2 N_band) (the per-sample sum)."""
    from baselines.posefilm.losses import LossWeights, sdf_loss, sign_loss

    w, P, g = LossWeights(sdf_reduction=reduction), 64, 0.02
    gt = torch.full((1, P), g)
    pred = torch.full((1, P), g, requires_grad=True)
    optimiser = torch.optim.LBFGS([pred], max_iter=500, tolerance_grad=1e-12, tolerance_change=1e-14,
                                  line_search_fn="strong_wolfe")

    def closure():
        optimiser.zero_grad()
        loss = w.sdf * sdf_loss(pred, gt, w.sdf_norm, w.sdf_reduction) + w.sign * sign_loss(pred, gt, w.sign_band,
                                                                                           w.sign_scale)
        loss.backward()
        return loss

    optimiser.step(closure)
    f = float(pred.detach().mean())
    c = 0.5 if reduction == "mean" else 1 / (2 * P)
    assert f - g == pytest.approx(c * w.sign * w.sign_scale / (1 + np.exp(w.sign_scale * f)), rel=1e-3)
    assert (f - g > 0.1) if reduction == "mean" else (f - g < 0.004)


@pytest.mark.slow
def test_bench_skelshell_times_every_stage(small_dataset, tmp_path):
    from benchmark.profilers.skelshell import run_skelshell_bench
    from cli import main
    from dataset.frames import load_eval_set

    data = load_eval_set(small_dataset, frames=1, queries=300, observation="tof-2")
    rows = run_skelshell_bench(data, "skelshell-tof2.pt", (100, 300), warmup=1, runs=3)
    stages = [(r.stage, r.per) for r in rows]
    assert stages.count(("depth map", "frame, camera")) == 2                 # two cameras under tof-2
    assert ("query (all)", "300 queries") in stages and all(r.median_ms > 0 and r.runs >= 3 for r in rows)
    out = tmp_path / "b.json"
    assert main(["bench", "skelshell", "--data", str(small_dataset), "--sizes", "100", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["stages"][0]["stage"] == "prepare (all of the below)"


def test_the_spread_grows_where_the_observed_points_are_far(small_dataset):
    from baselines.registry import make_method
    from baselines.skelshell.method import SPREAD
    from dataset.frames import load_eval_set

    method = make_method("skelshell-tof1")
    data = load_eval_set(small_dataset, frames=2, queries=600, observation="tof-1")
    for i in range(2):
        state = method.prepare(data.observation(i, method.inputs))
        points = data.query_points[i]
        spread = method.uncertainty(state, points)
        assert spread.shape == (600,) and spread.dtype == np.float32 and (spread >= SPREAD[0]).all()
        nearest = state[0].tree.query(np.asarray(points, np.float32), k=1)[0].reshape(-1)
        near, far = nearest < np.percentile(nearest, 25), nearest > np.percentile(nearest, 75)
        assert spread[far].mean() > spread[near].mean() + SPREAD[1] * 0.05
