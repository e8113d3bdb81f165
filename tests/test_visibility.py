"""Observed and occluded points: a query counts as observed when the body surface nearest to
it lies in a camera's view, range and clear line of sight; the metrics split by it, and an
evaluation under a camera profile records the split, which ``verify`` recomputes."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from core.metrics import evaluate_predictions
from core.types import Camera, CameraModel
from generators.visibility import surface_seen


def _camera(kind: str = "tof", baseline: float = 0.0) -> Camera:
    """A camera 2 m in front of the origin along -y, looking along +y (OpenCV axes: z forward)."""
    pose = np.eye(4)
    pose[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]          # columns: x right, y down (world -z), z along world +y
    pose[:3, 3] = [0.0, -2.0, 0.0]
    return Camera(pose, CameraModel("cam", kind, 640, 480, 500.0, 500.0, 320.0, 240.0, 0.3, 5.0, baseline))


def test_the_front_of_a_box_is_seen_and_its_back_is_not():
    box = trimesh.creation.box((0.4, 0.4, 0.4))
    front = np.array([[0.0, -0.25, 0.0], [0.1, -0.21, 0.05]])      # nearest surface: the face towards the camera
    back = np.array([[0.0, 0.25, 0.0], [-0.1, 0.22, -0.05]])       # nearest surface: the far face, behind the box
    inside_front = np.array([[0.0, -0.19, 0.0]])                   # inside, nearest to the front face
    points = np.concatenate([front, back, inside_front])
    seen = surface_seen(box.vertices, box.faces, points, (_camera(),))
    assert seen.tolist() == [True, True, False, False, True]
    assert not surface_seen(box.vertices, box.faces, points, ()).any()           # no camera: nothing observed
    far = _camera()
    far.pose[:3, 3] = [0.0, -9.0, 0.0]                                             # beyond its 5 m range
    assert not surface_seen(box.vertices, box.faces, points, (far,)).any()


def test_the_metrics_split_observed_from_occluded():
    gt = np.array([-0.01, 0.02, 0.05, -0.02])
    pred = np.array([0.01, 0.02, 0.04, -0.01])
    seen = np.array([True, True, False, False])
    v = evaluate_predictions(pred, gt, np.zeros(4, np.uint8), seen=seen)["visibility"]
    assert v["observed"]["count"] == 2 and v["observed"]["mae"] == np.float32(0.01)
    assert v["observed"]["missed_contact_rate"] == 1.0 and v["occluded"]["missed_contact_rate"] == 0.0
    assert abs(v["occluded"]["mae"] - 0.01) < 1e-9


def test_an_evaluation_under_a_camera_records_the_split_and_verify_recomputes_it(small_dataset, tmp_path):
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from benchmark.harness.records import write_result
    from dataset.frames import load_eval_set
    from leaderboard.verify import verify_record

    data = load_eval_set(small_dataset, frames=4, queries=300, observation="tof-1")
    assert data.seen.shape == data.sdf.shape and 0 < data.seen.mean() < 1         # one camera sees part of the body
    assert load_eval_set(small_dataset, frames=4, queries=300).seen is None         # ideal: no camera
    result = evaluate_methods(["capsules19"], data, EvalConfig(timing=False))[0]
    v = result.record["metrics"]["visibility"]
    assert v["observed"]["count"] + v["occluded"]["count"] == data.sdf.size
    write_result(tmp_path / "c.json", result.record, result.predictions, data)
    assert verify_record(tmp_path / "c.json", small_dataset).problems == []
    tampered = json.loads((tmp_path / "c.json").read_text())
    tampered["metrics"]["visibility"]["occluded"]["mae"] *= 0.5
    (tmp_path / "c.json").write_text(json.dumps(tampered))
    assert any("visibility.occluded.mae" in p for p in verify_record(tmp_path / "c.json", small_dataset).problems)
