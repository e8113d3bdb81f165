"""Every shipped learned method leaves Python: its TorchScript and ONNX graphs, run by
``runtime/onnx_sdf.py`` (numpy and ONNX Runtime only), answer what the harness method answers
on a dataset's observations, missing keypoints included, within 1e-4 m."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.exports import export_graph, find_checkpoint
from baselines.posefilm.method import WEIGHTS_DIR as POSEFILM_WEIGHTS
from baselines.registry import make_method
from dataset.reader import Dataset
from runtime.onnx_sdf import ExportedSDF, camera_arrays

ROOT = Path(__file__).resolve().parent.parent
SKELSHELL_OF = {"ideal": "skelshell", "tof-1": "skelshell-tof1", "tof-2": "skelshell-tof2", "stereo-1": "skelshell-tof1",
                "tof-1-mono": "skelshell-tof1"}
CHECKPOINT_OF = {"skelshell": "skelshell-ideal", "skelshell-tof1": "skelshell-tof1", "skelshell-tof2": "skelshell-tof2"}
TOF1_CALIBRATION = ROOT / "leaderboard/results/heldout20-seed2/1.5.0/tof-1/calibration/skelshell-tof1.json"
MISSING = ((18, 21), (0, 18, 21))     # an elbow and a wrist; and the pelvis too (beside what the estimator dropped)


@pytest.fixture(scope="module")
def skelshell_graphs(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("graphs")
    return {name: export_graph(find_checkpoint(ckpt), "onnx", out / f"{name}.onnx") for name, ckpt in CHECKPOINT_OF.items()}


def _observations(small_dataset, profile: str, inputs):
    """A test sample's observation under ``profile`` with the joints of :data:`MISSING` dropped as
    well, and its query points."""
    ds = Dataset(small_dataset)
    sample = next(ds.samples("test", observation=profile))
    obs = ds.observation(sample, inputs)
    for missing in MISSING:
        keypoints = np.array(obs.keypoints, np.float32)
        keypoints[list(missing)] = np.nan
        yield dataclasses.replace(obs, keypoints=keypoints), sample["query_points"].astype(np.float32)


def _run(sdf, obs, queries):
    poses, intrinsics = camera_arrays(obs.cameras)
    return sdf(queries, keypoints=obs.keypoints, surface=obs.surface_points, confidence=obs.keypoint_confidence,
               camera_poses=poses, camera_intrinsics=intrinsics)


@pytest.mark.slow
@pytest.mark.parametrize("profile", sorted(SKELSHELL_OF))
def test_skelshell_onnx_through_the_runtime_answers_what_the_harness_does(small_dataset, skelshell_graphs, profile):
    name = SKELSHELL_OF[profile]
    method = make_method(name)
    sdf = ExportedSDF(skelshell_graphs[name], block=256)            # 600 queries: three blocks
    for obs, queries in _observations(small_dataset, profile, method.inputs):
        assert np.isnan(obs.keypoints).any(axis=1).sum() >= 2
        for n in (7, 600):
            expected = method.query(method.prepare(obs), queries[:n])
            got = _run(sdf, obs, queries[:n])
            assert got.shape == (n,) and np.isfinite(got).all()
            np.testing.assert_allclose(got, expected, atol=1e-4)


def test_skelshell_torchscript_answers_what_the_harness_does(small_dataset, tmp_path):
    graph = torch.jit.load(str(export_graph(find_checkpoint("skelshell-tof1"), "torchscript", tmp_path / "s.ts")))
    method = make_method("skelshell-tof1")
    for obs, queries in _observations(small_dataset, "tof-1", method.inputs):
        poses, intrinsics = camera_arrays(obs.cameras)
        with torch.no_grad():
            got = graph(*(torch.from_numpy(np.array(a, np.float32)) for a in
                          (obs.keypoints, obs.keypoint_confidence, obs.surface_points, poses, intrinsics, queries)))
        np.testing.assert_allclose(got.numpy(), method.query(method.prepare(obs), queries), atol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint", sorted(p.stem for p in POSEFILM_WEIGHTS.glob("*.pt")))
def test_every_shipped_posefilm_onnx_answers_what_the_harness_does(small_dataset, tmp_path, checkpoint):
    method = make_method("posefilm", {"checkpoint": f"{checkpoint}.pt"})
    sdf = ExportedSDF(export_graph(find_checkpoint(checkpoint), "onnx", tmp_path / "p.onnx"))
    for obs, queries in _observations(small_dataset, "tof-1", method.inputs | {"cameras"}):
        np.testing.assert_allclose(_run(sdf, obs, queries[:300]), method.query(method.prepare(obs), queries[:300]),
                                   atol=1e-4)


def test_the_runtime_needs_numpy_and_onnxruntime_only(skelshell_graphs):
    """The runtime imports nothing of the suite, nor torch; it names a wrong input's shape."""
    code = ("import sys; sys.path.insert(0, 'runtime'); import onnx_sdf; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'scipy', 'numba', 'pykdtree', 'core', "
            "'baselines', 'generators', 'dataset', 'benchmark'}))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stdout + done.stderr
    sdf = ExportedSDF(skelshell_graphs["skelshell-tof1"])
    with pytest.raises(ValueError, match=r"keypoints must have shape \(32, 3\), got \(31, 3\)"):
        sdf(np.zeros((4, 3)), keypoints=np.zeros((31, 3)), surface=np.zeros((2048, 3)))
    with pytest.raises(ValueError, match="1 camera poses but 0 rows of intrinsics"):
        sdf(np.zeros((4, 3)), keypoints=np.zeros((32, 3)), surface=np.zeros((2048, 3)), camera_poses=np.eye(4)[None])


@pytest.mark.slow
def test_export_takes_any_shipped_method_and_refuses_fp16_weights_for_skelshell(tmp_path):
    cli = [sys.executable, str(ROOT / "cli.py"), "export", "--checkpoint", "skelshell-tof1"]
    done = subprocess.run(cli + ["--format", "onnx", "--out", str(tmp_path / "s.onnx")], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    assert ExportedSDF(tmp_path / "s.onnx").inputs == ("keypoints", "confidence", "surface", "camera_poses",
                                                       "camera_intrinsics", "queries")
    bad = subprocess.run(cli + ["--format", "weights"], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "not a PoseFiLM checkpoint" in bad.stderr and "torchscript or onnx" in bad.stderr


@pytest.mark.slow
def test_the_readme_robot_example_runs_as_written(small_dataset, tmp_path):
    """The README's robot section: export by the CLI, the runtime copied beside the graph, the
    example run as written (a dataset frame standing in for the sensors)."""
    from generators import protocol_version

    block = re.search(r"<!-- robot-example[^>]*-->\n```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert block, "README.md lost its robot example"
    (tmp_path / "data" / "synthetic").mkdir(parents=True)
    (tmp_path / "data" / "synthetic" / protocol_version("synthetic")).symlink_to(small_dataset)
    done = subprocess.run([sys.executable, str(ROOT / "cli.py"), "export", "--checkpoint", "skelshell-tof1", "--format",
                           "onnx", "--out", "skelshell-tof1.onnx"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    for name in ("onnx_sdf.py", "safe_sdf.py"):
        shutil.copy(ROOT / "runtime" / name, tmp_path)
    shutil.copy(TOF1_CALIBRATION, tmp_path / "skelshell-tof1.calibration.json")
    (tmp_path / "example.py").write_text(block.group(1))
    run = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr
    mae, claimed = re.search(r"\d+ keypoints missing; MAE ([\d.]+) mm; ([\d.]+) % of points", run.stdout).groups()
    assert 0 < float(mae) < 100 and float(claimed) < 10
    assert "SafeSDF(skelshell-tof1 under tof-1, per_band margin at alpha 0.01" in run.stdout
