"""Raw motion capture: BVH and ASF/AMC readers on files written here with known rotations, the
real CMU and HDM05 takes in tests/data/mocap (see its README for their attribution), retargeting
to Anny, and datasets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bvh_conversions import DAZ, HANGING, MAX3DS, write_conversion
from motion_files import amass_file

from core.errors import UserError
from generators import protocol_version
from generators.motion.asf_amc import read_amc, read_asf
from generators.motion.bvh import read_bvh
from generators.motion.mocap import (LIMBS, global_rotations_from, limb_directions, naming_of, source_joint_positions,
                                     to_motion)
from generators.motion.mocap_clip import METRES_PER_UNIT, MocapFileError, axis_rotations
from generators.motion.skeleton import JOINT_INDEX

MOCAP = Path(__file__).resolve().parent / "data" / "mocap"   # real takes, attribution in its README

# A three-joint chain: root at the origin, a child 10 units up, an end site 5 units along +x.
BVH = """HIERARCHY\r
ROOT Hips\r
{\r
\tOFFSET 0 0 0\r
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\r
\tJOINT Spine\r
\t{\r
\t\tOFFSET 0 10 0\r
\t\tCHANNELS 3 Xrotation Yrotation Zrotation\r
\t\tEnd Site\r
\t\t{\r
\t\t\tOFFSET 5 0 0\r
\t\t}\r
\t}\r
}\r
MOTION\r
Frames: 2\r
Frame Time: 0.01\r
"""
FRAMES = np.array([[1, 2, 3, 30, 0, 0, 0, 0, 0],
                   [0, 0, 0, 10, 20, 30, 40, 50, 60]], dtype=float)


def _write_bvh(path: Path, frames=FRAMES) -> Path:
    path.write_text(BVH + "".join(" ".join(f"{v:g}" for v in row) + "\r\n" for row in frames), newline="")
    return path


def test_bvh_reads_known_rotations_and_positions(tmp_path):
    clip = read_bvh(_write_bvh(tmp_path / "chain.bvh"), units=1.0)
    assert clip.names == ("Hips", "Spine") and clip.num_frames == 2 and clip.fps == pytest.approx(100)
    rz, ry, rx = (axis_rotations(FRAMES[:, k], a) for k, a in ((3, "z"), (4, "y"), (5, "x")))
    root = rz @ ry @ rx                                   # channel order Z Y X
    np.testing.assert_allclose(clip.rotations[:, 0], root, atol=1e-12)
    spine = axis_rotations(FRAMES[:, 6], "x") @ axis_rotations(FRAMES[:, 7], "y") @ axis_rotations(FRAMES[:, 8], "z")
    np.testing.assert_allclose(clip.rotations[:, 1], root @ spine, atol=1e-12)
    np.testing.assert_allclose(clip.positions[:, 0], FRAMES[:, :3])
    np.testing.assert_allclose(clip.positions[:, 1], FRAMES[:, :3] + root @ np.array([0, 10, 0]), atol=1e-12)
    # frame 0: 30 deg about z tips the spine towards -x
    np.testing.assert_allclose(clip.positions[0, 1], [1 - 10 * np.sin(np.pi / 6), 2 + 10 * np.cos(np.pi / 6), 3])
    np.testing.assert_allclose(clip.rest_directions, [[0, 1, 0], [1, 0, 0]])
    assert read_bvh(tmp_path / "chain.bvh", drop_first=True).num_frames == 1


def test_bad_bvh_files_say_what_is_wrong(tmp_path):
    full = _write_bvh(tmp_path / "full.bvh").read_text()
    (tmp_path / "cut.bvh").write_text(full[: len(full) - 12])
    with pytest.raises(MocapFileError, match="truncated"):
        read_bvh(tmp_path / "cut.bvh")
    (tmp_path / "nomotion.bvh").write_text(BVH.split("MOTION")[0])
    with pytest.raises(MocapFileError, match="no MOTION"):
        read_bvh(tmp_path / "nomotion.bvh")
    (tmp_path / "nan.bvh").write_text(full.replace("0 0 0 10", "0 0 0 nan"))
    with pytest.raises(MocapFileError, match="NaN"):
        read_bvh(tmp_path / "nan.bvh")
    with pytest.raises(MocapFileError, match="cannot be read"):
        read_bvh(tmp_path / "missing.bvh")


ASF = """# comment\r
:version 1.10\r
:units\r
  mass 1.0\r
  length 0.45\r
  angle deg\r
:root\r
   order TX TY TZ RX RY RZ\r
   axis XYZ\r
   position 0 0 0\r
   orientation 0 0 0\r
:bonedata\r
  begin\r
     id 1\r
     name up\r
     direction 0 1 0\r
     length 10\r
     axis 0 0 90  XYZ\r
    dof rx rz\r
    limits (-180 180)\r
           (-180 180)\r
  end\r
:hierarchy\r
  begin\r
    root up\r
  end\r
"""
AMC = """:FULLY-SPECIFIED\r
:DEGREES\r
1\r
root 1 2 3 0 0 0\r
up 90 0\r
2\r
root 0 0 0 0 90 0\r
up 0 45\r
"""


def test_asf_amc_follow_the_acclaim_convention(tmp_path):
    (tmp_path / "s.asf").write_text(ASF, newline="")
    (tmp_path / "s_01.amc").write_text(AMC, newline="")
    skeleton = read_asf(tmp_path / "s.asf")
    assert skeleton.names == ("root", "up") and skeleton.metres_per_unit == pytest.approx(METRES_PER_UNIT)
    clip = read_amc(tmp_path / "s_01.amc", skeleton)
    c = axis_rotations(np.array([90.0]), "z")[0]                 # the bone's axis
    m0 = axis_rotations(np.array([90.0]), "x")[0]                 # frame 1: rx = 90
    np.testing.assert_allclose(clip.rotations[0, 1], c @ m0 @ c.T, atol=1e-12)
    np.testing.assert_allclose(clip.positions[0, 0], np.array([1, 2, 3]) * METRES_PER_UNIT)
    root1 = axis_rotations(np.array([90.0]), "y")[0]
    m1 = axis_rotations(np.array([45.0]), "z")[0]
    np.testing.assert_allclose(clip.rotations[1, 1], root1 @ c @ m1 @ c.T, atol=1e-12)
    (tmp_path / "s_02.amc").write_text(AMC.replace("up 0 45\r\n", "up 0\r\n"), newline="")
    with pytest.raises(MocapFileError, match="frame 2 lacks the 2 values of bone up"):
        read_amc(tmp_path / "s_02.amc", skeleton)
    (tmp_path / "s_03.amc").write_text(AMC.replace("up 90 0", "elbow 90 0"), newline="")
    with pytest.raises(MocapFileError, match="not in the skeleton"):
        read_amc(tmp_path / "s_03.amc", skeleton)


@pytest.fixture(scope="module")
def cmu_clips():
    bvh = read_bvh(MOCAP / "cmu" / "01_01.bvh", drop_first=True)
    amc = read_amc(MOCAP / "cmu" / "01_01.amc", read_asf(MOCAP / "cmu" / "01.asf"))
    return bvh, amc


def test_cmu_bvh_and_asf_amc_readers_agree(cmu_clips):
    """The two formats of CMU trial 01_01, read independently: the same rotations everywhere and the
    same joint positions on the legs and spine (the BVH conversion drops the thorax length above)."""
    bvh, amc = cmu_clips
    assert bvh.num_frames == amc.num_frames == 2751
    for b, a in (("LeftUpLeg", "lfemur"), ("RightLeg", "rtibia"), ("LeftFoot", "lfoot"), ("LowerBack", "lowerback"),
                 ("Spine1", "thorax"), ("LeftArm", "lhumerus"), ("RightForeArm", "rradius"), ("Head", "head")):
        np.testing.assert_allclose(bvh.rotations[:, bvh.index(b)], amc.rotations[:, amc.index(a)], atol=1e-4)
    for b, a in (("LeftUpLeg", "lfemur"), ("RightFoot", "rfoot"), ("Spine", "upperback"), ("Spine1", "thorax")):
        assert np.abs(bvh.positions[:, bvh.index(b)] - amc.positions[:, amc.index(a)]).max() < 1e-5   # 10 um
    thigh = np.linalg.norm(bvh.positions[0, bvh.index("LeftLeg")] - bvh.positions[0, bvh.index("LeftUpLeg")])
    assert 0.35 < thigh < 0.5                               # metres: the unit conversion is right


@pytest.fixture(scope="module")
def cmu_conversions(tmp_path_factory, cmu_clips):
    """CMU 01_01's first 240 frames (T-pose included) as the MotionBuilder file has them and
    rewritten under the 3dsMax and Daz conversions' namings, hierarchies and units."""
    mb = read_bvh(MOCAP / "cmu" / "01_01.bvh")
    mb = type(mb)(mb.names, mb.parents, mb.rest_directions, mb.rotations[:240], mb.positions[:240], mb.fps)
    folder = tmp_path_factory.mktemp("conversions")
    files = {"3dsMax": write_conversion(mb, MAX3DS, folder / "3dsmax" / "01_01.bvh", METRES_PER_UNIT, HANGING),
             "Daz": write_conversion(mb, DAZ, folder / "daz" / "01_01.bvh", 0.01)}
    return mb, files


def test_every_cmu_bvh_conversion_is_recognised_and_retargets_alike(cmu_conversions):
    """MotionBuilder, 3dsMax (arms resting down, Acclaim units) and Daz (two spine segments, no
    toes, centimetres) namings of one take: each recognised by its joint names, read in metres
    whatever its unit, and giving the same SMPL-H rotations for the pelvis, legs and arms; the
    spine and neck (other segments) and Daz's feet (no toes: they follow the ankles) within 20 deg."""
    mb, files = cmu_conversions
    assert naming_of(mb).name == "MotionBuilder"
    reference = global_rotations_from(mb)
    limbs = [JOINT_INDEX[j] for j in ("pelvis", "left_hip", "right_knee", "left_ankle", "right_collar",
                                      "left_shoulder", "right_elbow", "left_wrist", "right_wrist")]
    for naming, path in files.items():
        clip = read_bvh(path)
        assert naming_of(clip).name == naming
        assert "Zrotation Xrotation Yrotation" in path.read_text()
        np.testing.assert_allclose(clip.positions[:, 0], mb.positions[:, 0], atol=1e-4)     # metres: unit inferred
        rotations = global_rotations_from(clip)
        np.testing.assert_allclose(rotations[:, limbs], reference[:, limbs], atol=1e-6)
        cos = (np.trace(np.swapaxes(rotations[:, :22], -1, -2) @ reference[:, :22], axis1=-2, axis2=-1) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 20, naming
    hanging = read_bvh(files["3dsMax"])
    assert hanging.rest_directions[hanging.index("LeftShoulder")] @ [0, -1, 0] > 0.99     # the arms rest down


def test_an_unknown_skeleton_is_one_line_naming_what_is_missing(tmp_path):
    clip = read_bvh(_write_bvh(tmp_path / "chain.bvh"), units=1.0)
    with pytest.raises(MocapFileError, match=r"matches none of the namings MotionBuilder, 3dsMax, Daz, Acclaim: "
                                             r"closest is \w+, which needs the segments \['"):
        to_motion(clip, "chain", "s", "test", "test")


@pytest.mark.parametrize("naming", ["3dsMax", "Daz"])
def test_3dsmax_and_daz_named_bvh_generate_valid_datasets(tmp_path, cmu_conversions, naming):
    from dataset.validate import validate_dataset
    from generators.pipeline import generate
    from generators.plan import GenerateConfig

    config = GenerateConfig(dataset="cmu-mocap", mocap_dir=str(cmu_conversions[1][naming].parent),
                            frames_per_sequence=2, queries=300, split_ratios=(0.0, 0.0, 1.0))
    root = generate(config, tmp_path / "out", workers=1, progress=False).path
    assert validate_dataset(root) == []
    assert (root / "manifest.parquet").exists() and len(list((root / "shards").glob("*.npz"))) == 1


def _anny_limb_errors(anny_body, clip, label):
    motion = to_motion(clip, label, "s", "test", "test")
    keypoints = np.concatenate([
        anny_body.pose(motion.poses[i:i + 256], motion.trans[i:i + 256],
                       np.full((len(motion.poses[i:i + 256]), len(anny_body.shape_labels)), 0.5)).keypoints
        for i in range(0, motion.num_frames, 256)])
    ours, theirs = limb_directions(keypoints[:, :22]), limb_directions(source_joint_positions(clip))
    return {k: np.degrees(np.arccos(np.clip((ours[k] * theirs[k]).sum(1), -1, 1))).max() for k in LIMBS}


@pytest.mark.slow
def test_retargeted_limbs_point_where_the_performer_s_do(anny_body, cmu_clips):
    """Every frame of the CMU take (BVH and ASF/AMC) and the HDM05 take: upper arms, forearms,
    thighs, shins and the neck of the posed Anny body within 1 degree of the source skeleton's;
    the spine (pelvis to neck, three segments of other proportions: 4.9 deg at worst on the BVH,
    whose conversion drops the thorax's length) within 5.5 degrees."""
    hdm = read_amc(MOCAP / "hdm05" / "HDM_dg_06-03_03_120.amc", read_asf(MOCAP / "hdm05" / "HDM_dg.asf"))
    for clip, label in ((cmu_clips[0], "01_01.bvh"), (cmu_clips[1], "01_01.amc"), (hdm, "HDM_dg_06-03_03_120")):
        errors = _anny_limb_errors(anny_body, clip, label)
        assert errors["spine"] < 5.5 and max(e for k, e in errors.items() if k != "spine") < 1.0, (label, errors)


def test_root_displacement_scales_to_the_body(anny_body):
    """A body scales the performer's root displacement by its own rest pelvis height over the
    performer's; with no known height (NaN) the displacement is taken as recorded."""
    upright = np.zeros((1, 52, 3))
    upright[0, 0, 0] = np.pi / 2
    poses, shapes = np.repeat(upright, 2, axis=0), np.full((2, len(anny_body.shape_labels)), 0.5)
    step = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    rest = anny_body.pose(upright, np.zeros((1, 3)), shapes[:1])
    own = rest.keypoints[0, 0, 2] - rest.vertices[0, :, 2].min()        # pelvis above the soles, standing
    assert 0.8 < own < 1.1
    for height in (0.8, 1.2, np.nan):
        pelvis = anny_body.pose(poses, step, shapes, np.full(2, height)).keypoints[:, 0]
        expected = 1.0 if np.isnan(height) else own / height
        assert abs((pelvis[1, 0] - pelvis[0, 0]) - expected) < 0.02 * expected


def test_mocap_datasets_generate_and_validate(tmp_path):
    import json

    from dataset.validate import validate_dataset
    from generators.pipeline import generate
    from generators.plan import GenerateConfig

    mocap = tmp_path / "hdm05"
    mocap.mkdir()
    for name in ("HDM_dg.asf", "HDM_dg_06-03_03_120.amc"):
        (mocap / name).write_bytes((MOCAP / "hdm05" / name).read_bytes())
    (mocap / "HDM_dg_01-01_01_120.amc").write_text(":FULLY-SPECIFIED\n:DEGREES\n")       # bad on its own
    config = GenerateConfig(dataset="hdm05-mocap", mocap_dir=str(mocap), frames_per_sequence=2, queries=300,
                            split_ratios=(0.0, 0.0, 1.0))
    root = generate(config, tmp_path / "out", workers=1, progress=False).path
    assert validate_dataset(root) == []
    card = json.loads((root / "dataset.json").read_text())
    assert root.name == card["version"] == protocol_version("hdm05-mocap")
    assert card["config"]["split_by"] == "sequence"          # recorded motion: the paper's split, stated on the card
    assert card["counts"]["test"]["samples"] == 10 and card["motion_source"]["sequences"] == 1
    assert "no frames" in card["motion_source"]["skipped"][0]["reason"]
    assert "CC BY-SA 3.0" in card["motion_source"]["licence"]


def test_mocap_datasets_need_a_mocap_dir(tmp_path):
    from generators.plan import GenerateConfig, make_plan

    with pytest.raises(UserError, match="--mocap-dir"):
        GenerateConfig(dataset="cmu-mocap")
    with pytest.raises(UserError, match="not a directory"):
        make_plan(GenerateConfig(dataset="cmu-mocap", mocap_dir=str(tmp_path / "none")), None)
    with pytest.raises(UserError, match="holds no .bvh or .amc"):
        make_plan(GenerateConfig(dataset="cmu-mocap", mocap_dir=str(tmp_path)), None)


def test_amass_subsets_generate_on_anny_with_the_file_quirks(tmp_path):
    import json

    import pyarrow.parquet as pq

    from dataset.validate import validate_dataset
    from generators.pipeline import generate
    from generators.plan import GenerateConfig, default_split

    actor = tmp_path / "amass" / "HDM05" / "dg"
    actor.mkdir(parents=True)
    long = amass_file(actor / "HDM_dg_01-01_01_120_poses.npz", 40, 0, marker_data=np.zeros((40, 3, 3)))
    short = amass_file(actor / "HDM_dg_02-01_01_120_poses.npz", 1, 1, gender="male")   # shorter than asked
    np.savez(actor / "shape.npz", betas=np.zeros(16), gender=np.array("female"))         # not a motion
    (actor / "HDM_dg_03-01_01_120_poses.npz").write_bytes((actor / "HDM_dg_01-01_01_120_poses.npz").read_bytes()[:300])
    config = GenerateConfig(dataset="hdm05", amass_dir=str(tmp_path / "amass"), frames_per_sequence=3, queries=300,
                            split_ratios=default_split("hdm05"))
    root = generate(config, tmp_path / "out", workers=1, progress=False).path
    assert validate_dataset(root) == []
    card = json.loads((root / "dataset.json").read_text())
    assert card["counts"]["test"]["samples"] == (3 + 1) * 5 and card["counts"]["train"]["samples"] == 0
    assert len(card["motion_source"]["skipped"]) == 1 and "unreadable" in card["motion_source"]["skipped"][0]["reason"]
    assert "AMASS" in card["motion_source"]["licence"]
    m = pq.read_table(root / "manifest.parquet").to_pydict()
    for seq, frame, pose in zip(m["sequence_id"], m["frame_index"], m["pose"]):
        source = long if seq.endswith("01-01_01_120_poses") else short
        np.testing.assert_allclose(pose, source[frame, :156])
    assert set(m["subject"]) == {"hdm05-dg"}


def test_missing_amass_data_is_one_clear_error(tmp_path):
    from generators.plan import GenerateConfig, make_plan

    with pytest.raises(UserError, match="--amass-dir"):
        GenerateConfig(dataset="grab")
    (tmp_path / "CMU").mkdir()
    with pytest.raises(UserError, match=r"no GRAB/ folder .*\(it has: CMU\)"):
        make_plan(GenerateConfig(dataset="grab", amass_dir=str(tmp_path)), None)
    with pytest.raises(UserError, match="no AMASS motion files"):
        make_plan(GenerateConfig(dataset="cmu", amass_dir=str(tmp_path)), None)


def test_total_frames_spread_over_the_sequences(tmp_path, anny_body):
    from generators.plan import GenerateConfig, default_frames, make_plan

    subject = tmp_path / "GRAB" / "s1"
    subject.mkdir(parents=True)
    for k in range(2):
        amass_file(subject / f"take{k}_poses.npz", 40, k)
    assert default_frames("grab") == {"total_frames": 2000} and default_frames("cmu") == {"frames_per_sequence": 10}
    plan = make_plan(GenerateConfig(dataset="grab", amass_dir=str(tmp_path), total_frames=7,
                                    split_ratios=(0.0, 0.0, 1.0)), anny_body)
    frames = {(s.sequence_id, s.frame_index) for s in plan.samples}
    assert len(frames) == 8 and len(plan.samples) == 40          # ceil(7 / 2) = 4 frames per take, 5 shapes each
