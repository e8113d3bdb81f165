"""Pictures: SDF slices through the body (their zero contour is the mesh surface), the body
frame they follow, and ``show`` with and without a method."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmark.evaluate import EvalConfig, evaluate_methods
from dataset.frames import load_eval_set
from dataset.reader import Dataset, open_dataset
from generators.ground_truth import MeshSDF
from pictures.method_slices import method_slices, slice_probe
from pictures.samples import truth_slices
from pictures.slices import body_axes, slice_plane, zero_contours

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def test_sample(small_dataset):
    ds = open_dataset(small_dataset, validate=False)
    return ds, next(ds.samples("test"))


def test_the_slice_zero_contour_lies_on_the_mesh_within_1_mm(test_sample):
    """Both planes at show's grid spacing (2.5 mm): every vertex of the marching-squares zero
    contour is within 1 mm of the mesh, and the contours go round the body (a closed outline
    at least 3 m long in the frontal plane: legs, trunk and head)."""
    ds, sample = test_sample
    truth = MeshSDF(sample["vertices"], ds.faces)
    for field in truth_slices(sample, ds.faces):
        lines = zero_contours(field.plane, field.sdf)
        points = np.concatenate(lines)
        assert truth.unsigned(points).max() < 1e-3, field.plane.name
        length = sum(np.linalg.norm(np.diff(line, axis=0), axis=1).sum() for line in lines)
        assert length > (3.0 if field.plane.name == "frontal" else 1.5), (field.plane.name, length)
        _, _, off = field.plane.project(points)
        assert np.abs(off).max() < 1e-9                             # the contour lies in its plane
        assert (field.sdf.min() < -0.05) and (field.sdf.max() > 0.1)


def test_planes_follow_the_body_frame_under_any_heading(test_sample):
    ds, sample = test_sample
    kp = sample["keypoints"].astype(np.float64)
    left, forward = body_axes(kp)
    assert left @ (kp[1] - kp[2]) > 0 and abs(left[2]) == 0 and np.isclose(forward @ left, 0)
    assert forward @ (kp[15] - kp[0]) > -0.1         # the head is not far behind the pelvis
    for yaw in (0.7, 2.5):
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        turned_left, turned_forward = body_axes(kp @ rot.T)
        np.testing.assert_allclose(turned_left, rot @ left, atol=1e-9)
        np.testing.assert_allclose(turned_forward, rot @ forward, atol=1e-9)
    plane = slice_plane("sagittal", kp, sample["vertices"], 0.01)
    np.testing.assert_allclose(plane.origin, kp[0])
    np.testing.assert_allclose(plane.normal, -left, atol=1e-12)      # seen from the person's right
    uv = np.array([[0.1, 0.2], [-0.3, 0.5]])
    np.testing.assert_allclose(np.stack(plane.project(plane.lift(uv))[:2], 1), uv, atol=1e-12)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_show_with_a_method_draws_prediction_and_error_beside_the_truth(small_dataset, tmp_path):
    import matplotlib.image

    ds = open_dataset(small_dataset, validate=False)
    sid = next(ds.samples("test"))["sample_id"]
    r = _cli("show", "--data", str(small_dataset), "--sample", sid, "--observation", "tof-1", "--method", "capsules19",
             "--spacing", "0.005", "--out", str(tmp_path / "m.png"))
    assert r.returncode == 0, r.stderr
    with_method = matplotlib.image.imread(tmp_path / "m.png")[..., :3]
    r = _cli("show", "--data", str(small_dataset), "--sample", sid, "--spacing", "0.005", "--out", str(tmp_path / "g.png"))
    assert r.returncode == 0, r.stderr
    truth_only = matplotlib.image.imread(tmp_path / "g.png")[..., :3]
    assert with_method.shape[0] == truth_only.shape[0] and with_method.shape[1] > 1.8 * truth_only.shape[1]
    orange = (with_method[..., 0] > 0.8) & (with_method[..., 1] > 0.45) & (with_method[..., 1] < 0.75) & \
        (with_method[..., 2] < 0.35)                            # the error map's "too far" colour
    assert orange.sum() > 200
    r = _cli("show", "--data", str(small_dataset), "--method", "nope", "--out", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "nope" in r.stderr
    train = next(ds.samples("train"))["sample_id"]
    r = _cli("show", "--data", str(small_dataset), "--sample", train, "--out", str(tmp_path / "y.png"))
    assert r.returncode == 2 and "stores no mesh" in r.stderr


def test_the_board_slice_is_drawn_at_the_spacing_its_records_were_asked_at(small_dataset, tmp_path):
    """A slice asked on a coarser grid is drawn on that grid, and a record asked on another grid
    than the board's first is left out with a line that says so."""
    data = load_eval_set(small_dataset, frames=2, queries=100)
    answers, records = {}, []
    for spacing in (0.02, 0.04):
        probe = slice_probe(Dataset(small_dataset), "ideal", spacing=spacing)
        result = evaluate_methods(["capsules19" if spacing == 0.02 else "aabb"], data, EvalConfig(timing=False),
                                  probe=probe)[0]
        assert result.record["slice"]["spacing"] == spacing and result.probe.size == len(probe.points)
        records.append(result.record)
        answers[id(result.record)] = result.probe
    lines = []
    name = method_slices(records, answers, Dataset(small_dataset), tmp_path / "slices.png", log=lines.append)
    assert name == "slices.png" and (tmp_path / "slices.png").stat().st_size > 0
    assert lines == [f"slice of aabb not drawn: its stored slice is not this dataset's "
                     f"{records[1]['slice']['sample_id']} at 20 mm"]


def test_show_picks_frames_of_different_subjects_and_motions(small_dataset):
    from dataset.reader import open_dataset
    from pictures.samples import default_samples

    ds = open_dataset(small_dataset, validate=False)
    rows = ds.manifest().set_index("sample_id")
    picked = default_samples(ds)
    test = rows[(rows["split"] == "test") & (rows["shape_variant"] == 0)]
    assert len(picked) == 3 and set(picked) <= set(test.index)
    motions = [rows.loc[s, "motion"] for s in picked]
    assert len(set(motions)) == min(3, test["motion"].nunique())        # no motion twice while the split has others


def test_a_stray_observed_point_does_not_move_a_slice_off_the_body(small_dataset):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dataset.reader import open_dataset
    from pictures.samples import _overlay
    from pictures.slices import slice_plane

    ds = open_dataset(small_dataset, validate=False)
    sample = next(ds.samples("test"))
    plane = slice_plane("sagittal", sample["keypoints"], sample["vertices"])
    points = np.vstack([sample["surface_points"], sample["keypoints"][0] + [0.0, 0.0, -1.3]])   # a flying pixel
    fig, ax = plt.subplots()
    _overlay(ax, plane, sample["keypoints"], sample["keypoint_confidence"], points, near_only=False)
    assert ax.get_ylim() == (plane.v[0], plane.v[-1]) and ax.get_xlim() == (plane.u[0], plane.u[-1])
    plt.close(fig)
