import igl
import numpy as np
import torch
import trimesh

from core.seeds import rng_for
from generators.bodies.anny_body import KEYPOINT_BONES
from generators.ground_truth import MeshSDF, check_closed
from generators.motion import MOTION_TYPES, procedural_sequences
from generators.motion.skeleton import KEYPOINT_JOINTS, NUM_KEYPOINTS, SMPLH_JOINTS


def _upright_zero_pose(n=1):
    poses = np.zeros((n, 52, 3))
    poses[:, 0] = [np.pi / 2, 0, 0]  # R_x(+90 deg): canonical y-up -> world z-up
    return poses


def test_mesh_is_one_closed_outward_surface(anny_body):
    shape = anny_body.subject_shape(rng_for(0, "t"))
    out = anny_body.pose(_upright_zero_pose(), np.zeros((1, 3)), shape[None])
    check_closed(anny_body.faces)
    mesh = trimesh.Trimesh(out.vertices[0], anny_body.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert len(mesh.split(only_watertight=False)) == 1
    assert 0.03 < mesh.volume < 0.2  # m^3, outward normals give a positive volume
    assert out.vertices.dtype == np.float32 and out.keypoints.shape == (1, NUM_KEYPOINTS, 3)


def test_pockets_are_closed(anny_body):
    # The mouth and eye pockets (open to the outside in Anny's mesh) are dropped and filled:
    # the dropped pocket vertices now lie inside the closed surface.
    assert len(anny_body.closing.loops) == 3
    m = anny_body.model
    with torch.inference_mode():
        raw = m(None, pose_parameterization="world-orient")["vertices"][0].numpy()
    closed = anny_body.closing.apply(raw[None])[0]
    dropped = np.zeros(len(raw), bool)
    dropped[np.setdiff1d(np.arange(len(raw)), anny_body.closing.keep)] = True
    open_faces = m.get_triangular_faces().numpy().astype(np.int64)
    pocket = open_faces[dropped[open_faces].all(axis=1)]
    assert len(pocket) > 100
    # Points in the pockets' air: 0.5 mm off each pocket face, on its outward side.
    tri = raw[pocket].astype(np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    probe = tri.mean(1) + 0.0005 * normal / np.linalg.norm(normal, axis=1, keepdims=True)
    assert (igl.winding_number(raw.astype(np.float64), open_faces, probe) < 0.5).mean() > 0.5  # open: mostly outside
    assert (MeshSDF(closed, anny_body.faces)(probe) < 0).mean() > 0.9                          # closed: inside


def test_keypoints_are_the_mapped_bone_heads(anny_body):
    motion = procedural_sequences(4, seed=3)[3]
    frames = [0, motion.num_frames // 2]
    shapes = np.stack([anny_body.subject_shape(rng_for(1, "a")), anny_body.subject_shape(rng_for(1, "b"))])
    out = anny_body.pose(motion.poses[frames], motion.trans[frames], shapes)
    # Independent path: Anny's own forward() with the same world orientations.
    m = anny_body.model
    with torch.inference_mode():
        rest = m(None, phenotype_kwargs=torch.as_tensor(shapes), pose_parameterization="world-orient")
        d = anny_body._world_orientations(motion.poses[frames], rest["rest_bone_poses"].numpy())
        params = np.tile(np.eye(4), d.shape[:2] + (1, 1))
        params[..., :3, :3] = d
        params[:, 0, :3, 3] = rest["rest_bone_poses"][:, 0, :3, 3].numpy() + motion.trans[frames]
        posed = m(torch.as_tensor(params), phenotype_kwargs=torch.as_tensor(shapes), pose_parameterization="world-orient")
    labels = list(m.bone_labels)
    for k, j in enumerate(KEYPOINT_JOINTS):
        bone = labels.index(KEYPOINT_BONES[SMPLH_JOINTS[j]])
        np.testing.assert_allclose(out.keypoints[:, k], posed["bone_poses"][:, bone, :3, 3].numpy(), atol=1e-5)
    np.testing.assert_allclose(out.vertices[:, : len(anny_body.closing.keep)],
                               posed["vertices"][:, anny_body.closing.keep].numpy(), atol=1e-5)


def test_zero_pose_is_a_t_pose(anny_body):
    shape = anny_body.subject_shape(rng_for(2, "t"))
    kp = anny_body.pose(_upright_zero_pose(), np.zeros((1, 3)), shape[None]).keypoints[0]
    idx = {name: KEYPOINT_JOINTS.index(SMPLH_JOINTS.index(name)) for name in SMPLH_JOINTS[:22]}

    def direction(a, b):
        v = kp[idx[b]] - kp[idx[a]]
        return v / np.linalg.norm(v)

    for side, x in (("left", 1.0), ("right", -1.0)):
        np.testing.assert_allclose(direction(f"{side}_shoulder", f"{side}_elbow"), [x, 0, 0], atol=1e-3)
        np.testing.assert_allclose(direction(f"{side}_elbow", f"{side}_wrist"), [x, 0, 0], atol=1e-3)
        np.testing.assert_allclose(direction(f"{side}_hip", f"{side}_knee"), [0, 0, -1], atol=1e-3)
        np.testing.assert_allclose(direction(f"{side}_knee", f"{side}_ankle"), [0, 0, -1], atol=1e-3)


def test_shape_variants(anny_body):
    base = anny_body.subject_shape(rng_for(0, "s"))
    v = anny_body.shape_variants(base, rng_for(0, "v"), 5)
    assert v.shape == (5, 6)
    np.testing.assert_array_equal(v[0], base)
    assert (np.abs(v[1:] - base) > 0).any() and ((v >= 0) & (v <= 1)).all()
    np.testing.assert_array_equal(v, anny_body.shape_variants(base, rng_for(0, "v"), 5))


def test_procedural_library_covers_the_motions_and_is_smooth():
    seqs = procedural_sequences(len(MOTION_TYPES), seed=0, subjects=1)    # one performer does every type once
    assert sorted(s.label for s in seqs) == sorted(MOTION_TYPES)
    assert len({s.sequence_id for s in seqs}) == len(seqs)
    for s in seqs:
        assert s.fps == 30.0 and 60 <= s.num_frames <= 120
        # Smooth: no joint turns more than 0.4 rad between consecutive frames (12 rad/s, within what
        # a fast human step reaches; the fastest draw over 8 seeds, a step in place, is 10.4 rad/s).
        from scipy.spatial.transform import Rotation

        r = Rotation.from_rotvec(s.poses.reshape(-1, 3)).as_matrix().reshape(s.poses.shape[:2] + (3, 3))
        rel = np.einsum("tjab,tjac->tjbc", r[:-1], r[1:])
        angle = np.arccos(np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1))
        assert angle.max() < 0.4, s.label
        # Joint angles stay in human range: no local rotation beyond 175 degrees.
        assert np.linalg.norm(s.poses[:, 1:], axis=-1).max() < np.radians(175)
    assert procedural_sequences(3, seed=5)[2].poses.tobytes() == procedural_sequences(3, seed=5)[2].poses.tobytes()
