"""SMPL-H through smplx on a synthetic model file in the SMPL-H format (no licensed data): the
adapter's vertices equal an independent numpy LBS for random poses and all 16 betas."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.errors import UserError
from generators.motion.skeleton import KEYPOINT_JOINTS, NUM_JOINTS, SMPLH_PARENTS

pytest.importorskip("smplx")


def synthetic_smplh(seed: int = 0) -> dict[str, np.ndarray]:
    """An SMPL-H-format model: the real key names, shapes and kinematic tree; its geometry is a
    closed ellipsoid (an icosphere) 1.7 m tall, with random joint regressor and skinning weights."""
    import trimesh

    g = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=2)
    v = sphere.vertices * [0.25, 0.15, 0.85]
    n = len(v)
    regressor = g.random((NUM_JOINTS, n)) ** 8
    weights = g.random((n, NUM_JOINTS)) ** 4
    kintree = np.array([[2**32 - 1] + SMPLH_PARENTS[1:], list(range(NUM_JOINTS))], dtype=np.int64)
    return {"v_template": v, "f": sphere.faces.astype(np.uint32),
            "shapedirs": g.normal(0, 0.01, (n, 3, 16)), "posedirs": g.normal(0, 0.002, (n, 3, 9 * (NUM_JOINTS - 1))),
            "J_regressor": regressor / regressor.sum(1, keepdims=True), "kintree_table": kintree,
            "weights": weights / weights.sum(1, keepdims=True)}


def numpy_lbs(model: dict, poses: np.ndarray, betas: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SMPL linear blend skinning written out in numpy: vertices (V, 3) and joints (52, 3)."""
    v_shaped = model["v_template"] + model["shapedirs"] @ betas
    joints = model["J_regressor"] @ v_shaped
    rot = Rotation.from_rotvec(poses).as_matrix()
    v_posed = v_shaped + model["posedirs"] @ (rot[1:] - np.eye(3)).reshape(-1)
    world = np.zeros((NUM_JOINTS, 4, 4))
    for j, parent in enumerate(SMPLH_PARENTS):
        local = np.eye(4)
        local[:3, :3] = rot[j]
        local[:3, 3] = joints[j] - (joints[parent] if parent >= 0 else 0)
        world[j] = local if parent < 0 else world[parent] @ local
    skin = world.copy()
    skin[:, :3, 3] -= np.einsum("jab,jb->ja", world[:, :3, :3], joints)
    blended = np.einsum("vj,jab->vab", model["weights"], skin)
    vertices = np.einsum("vab,vb->va", blended[:, :3, :3], v_posed) + blended[:, :3, 3]
    return vertices + trans, world[:, :3, 3] + trans


@pytest.fixture()
def smplh_dir(tmp_path):
    for gender, seed in (("male", 0), ("female", 1)):
        (tmp_path / gender).mkdir()
        np.savez(tmp_path / gender / "model.npz", **synthetic_smplh(seed))
    return tmp_path


def test_vertices_equal_an_independent_lbs_with_16_betas(smplh_dir):
    from generators.bodies.smplh_body import SMPLHBody

    body = SMPLHBody(smplh_dir)
    g = np.random.default_rng(3)
    poses = g.normal(0, 0.4, (4, NUM_JOINTS, 3))
    betas = g.normal(0, 1.0, (4, 16))
    trans = g.normal(0, 0.5, (4, 3))
    genders = np.array([0.0, 1.0, 1.0, 0.0])
    batch = body.pose(poses, trans, np.concatenate([genders[:, None], betas], axis=1))
    for i, gender in enumerate(genders):
        model = synthetic_smplh(int(gender))
        vertices, joints = numpy_lbs(model, poses[i], betas[i], trans[i])
        np.testing.assert_allclose(batch.vertices[i], vertices, atol=2e-5)
        np.testing.assert_allclose(batch.keypoints[i], joints[KEYPOINT_JOINTS], atol=2e-5)
    only_last = np.zeros((1, 17))
    only_last[0, -1] = 3.0                      # beta 15 alone moves the surface: no cap at 10 betas
    moved = body.pose(np.zeros((1, NUM_JOINTS, 3)), np.zeros((1, 3)), only_last).vertices
    rest = body.pose(np.zeros((1, NUM_JOINTS, 3)), np.zeros((1, 3)), np.zeros((1, 17))).vertices
    assert np.abs(moved - rest).max() > 1e-3


def test_mano_pickles_load_and_missing_files_are_clear(tmp_path, smplh_dir):
    from generators.bodies.smplh_body import SMPLHBody

    mano = tmp_path / "mano"
    mano.mkdir()
    with open(mano / "SMPLH_MALE.pkl", "wb") as f:
        pickle.dump(synthetic_smplh(0), f)
    pkl = SMPLHBody(mano).pose(np.zeros((1, NUM_JOINTS, 3)), np.zeros((1, 3)), np.zeros((1, 17))).vertices
    npz = SMPLHBody(smplh_dir).pose(np.zeros((1, NUM_JOINTS, 3)), np.zeros((1, 3)), np.zeros((1, 17))).vertices
    np.testing.assert_allclose(pkl, npz, atol=1e-6)
    from generators.motion.base import MotionSequence

    female = MotionSequence("s1", "s", "amass-cmu", "walk", 120.0, np.zeros((2, NUM_JOINTS, 3)), np.zeros((2, 3)),
                            gender="female", betas=np.zeros(16))
    with pytest.raises(UserError, match="s1 is female but the SMPL-H files found are male"):
        SMPLHBody(mano).subject_shape(np.random.default_rng(0), female)
    with pytest.raises(UserError, match="a female SMPL-H model is needed"):
        SMPLHBody(mano).pose(np.zeros((1, NUM_JOINTS, 3)), np.zeros((1, 3)), np.ones((1, 17)))
    with pytest.raises(UserError, match="holds no SMPL-H model"):
        SMPLHBody(smplh_dir / "male")
    bad = tmp_path / "bad"
    (bad / "neutral").mkdir(parents=True)
    np.savez(bad / "neutral" / "model.npz", v_template=np.zeros((3, 3)))
    with pytest.raises(UserError, match="lacks J_regressor"):
        SMPLHBody(bad)


def test_amass_on_smplh_generates_a_valid_dataset_with_the_sequence_betas(tmp_path, smplh_dir):
    import json

    import pyarrow.parquet as pq
    from motion_files import amass_file

    from dataset.validate import validate_dataset
    from generators.pipeline import generate
    from generators.plan import GenerateConfig

    subject = tmp_path / "amass" / "CMU" / "01"
    subject.mkdir(parents=True)
    amass_file(subject / "01_01_poses.npz", 12, 0, gender=b"female")
    amass_file(subject / "01_02_poses.npz", 12, 1, gender="male")
    config = GenerateConfig(dataset="cmu", body="smplh", smplh_dir=str(smplh_dir), amass_dir=str(tmp_path / "amass"),
                            frames_per_sequence=2, queries=300, split_ratios=(0.5, 0.0, 0.5))
    root = generate(config, tmp_path / "out", workers=1, progress=False).path
    assert validate_dataset(root) == []
    card = json.loads((root / "dataset.json").read_text())
    assert card["body_model"]["name"] == "smplh" and card["body_model"]["faces"] == 320
    m = pq.read_table(root / "manifest.parquet").to_pydict()
    for seq, variant, shape in zip(m["sequence_id"], m["shape_variant"], m["shape"]):
        with np.load(subject / f"{seq.split('-')[-1]}.npz") as z:
            assert shape[0] == (1.0 if z["gender"].item() in (b"female", "female") else 0.0)
            if variant == 0:
                np.testing.assert_allclose(shape[1:], z["betas"])
            else:
                assert 0 < np.abs(np.asarray(shape[1:]) - z["betas"]).max() < 1.5


def test_an_inside_out_body_model_is_refused_in_one_line_before_any_shard(tmp_path):
    """A user's model file whose faces wind inwards would give an SDF positive everywhere."""
    import subprocess
    import sys
    from pathlib import Path

    from motion_files import amass_file

    for gender, seed in (("male", 0), ("female", 1)):
        (tmp_path / "smplh" / gender).mkdir(parents=True)
        model = synthetic_smplh(seed)
        model["f"] = model["f"][:, [0, 2, 1]]
        np.savez(tmp_path / "smplh" / gender / "model.npz", **model)
    subject = tmp_path / "amass" / "CMU" / "01"
    subject.mkdir(parents=True)
    amass_file(subject / "01_01_poses.npz", 12, 0, gender="male")
    repo = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(repo / "cli.py"), "generate", "--dataset", "cmu", "--body", "smplh",
                        "--smplh-dir", str(tmp_path / "smplh"), "--amass-dir", str(tmp_path / "amass"),
                        "--out", str(tmp_path / "out"), "--queries", "300", "--quiet"],
                       capture_output=True, text=True, cwd=repo)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "mesh is inside out" in r.stderr
    written = sorted(p.name for p in (tmp_path / "out").rglob("*") if p.is_file())
    assert written == ["generation.json"]                       # no shard, no faces, no card
