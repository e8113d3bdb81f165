"""Gradients: the exact one from the nearest boundary point, the default central differences, the
analytic and autograd overrides against them, the angle score, and the ``gradients`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.base import SDFMethod
from benchmark.gradients import angle_errors, gradient_metrics
from core.types import Observation
from generators.ground_truth import MeshSDF


class Sphere(SDFMethod):
    """The base module's ten-minute example: its gradient is the default one."""

    name = "sphere"
    inputs = frozenset({"keypoints"})

    def prepare(self, obs):
        return obs.keypoints[0]

    def query(self, state, points):
        return (np.linalg.norm(points - state, axis=1) - 0.5).astype(np.float32)


def _unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_the_exact_gradient_points_out_of_the_solid_inside_and_outside():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.9, 0.9, (3000, 3))
    points = points[np.abs(np.linalg.norm(points, axis=1) - 0.5) > 0.01]
    grad = MeshSDF(sphere.vertices, sphere.faces).gradient(points)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-9)
    assert np.percentile(angle_errors(grad, _unit(points)), 99) < 1.5      # a faceted sphere: within 1.5 deg


def test_central_differences_recover_the_analytic_gradient():
    rng = np.random.default_rng(1)
    method = Sphere()
    state = method.prepare(Observation(keypoints=np.zeros((32, 3), np.float32)))
    points = rng.uniform(-1, 1, (500, 3)).astype(np.float32)
    grad = method.gradient(state, points)
    assert grad.shape == (500, 3) and grad.dtype == np.float32
    assert angle_errors(grad, _unit(points)).max() < 0.5


@pytest.mark.parametrize("name", ["capsules19", "posefilm"])
def test_own_gradients_agree_with_central_differences(small_dataset, name):
    from baselines.registry import make_method
    from dataset.frames import load_eval_set

    method = make_method(name)
    assert type(method).gradient is not SDFMethod.gradient                 # analytic / autograd
    data = load_eval_set(small_dataset, frames=2, queries=300)
    for i in range(2):
        state = method.prepare(data.observation(i, method.inputs))
        points = data.query_points[i]
        own, numeric = method.gradient(state, points), SDFMethod.gradient(method, state, points)
        angles = angle_errors(own, numeric)
        assert np.median(angles) < 1.0 and np.mean(angles < 5.0) > 0.95    # kinks between capsules aside


def test_the_angle_score_counts_zero_gradients_as_no_direction():
    true = np.tile([[0.0, 0.0, 1.0]], (4, 1))
    pred = np.array([[0, 0, 2.0], [1, 0, 0], [0, 0, -1], [0, 0, 0]])
    np.testing.assert_allclose(angle_errors(pred, true), [0, 90, 180, 90])
    metrics = gradient_metrics(pred, true, np.array([0.005, 0.02, 0.1, 0.5]))
    assert metrics["overall"]["zero_share"] == 0.25 and metrics["overall"]["median_deg"] == 90
    assert metrics["per_band"]["lt_1cm"]["median_deg"] == 0 and metrics["per_band"]["ge_25cm"]["count"] == 1


@pytest.mark.slow
def test_gradients_command_scores_the_exact_method_zero(small_dataset, tmp_path, capsys):
    from benchmark.gradients import validation_errors
    from cli import main

    out = tmp_path / "gradients.json"
    assert main(["gradients", "--method", "exact-gt,capsules19,aabb", "--data", str(small_dataset), "--public-split",
                 "--frames", "8",
                 "--queries", "300", "--runs", "3", "--out", str(out), "--quiet"]) == 0
    record = json.loads(out.read_text())
    assert validation_errors(record) == []
    methods = record["methods"]
    assert methods["exact-gt"]["metrics"]["overall"]["p95_deg"] < 1e-3          # float32 rounding
    assert methods["aabb"]["gradient"] == "central differences" and methods["capsules19"]["gradient"] == "own"
    assert methods["capsules19"]["metrics"]["overall"]["median_deg"] < methods["aabb"]["metrics"]["overall"]["median_deg"]
    assert methods["aabb"]["timing"]["gradient"]["runs"] >= 3
    assert "| exact-gt | own | 0.0 |" in capsys.readouterr().out
