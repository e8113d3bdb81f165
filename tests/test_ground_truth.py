import igl
import numpy as np
import pytest
import trimesh

from generators.ground_truth import MeshNotClosedError, MeshSDF, check_closed, signed_distance


def _box_sdf(p, half):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def test_box_matches_analytic_sdf():
    half = np.array([0.3, 0.2, 0.5])
    box = trimesh.creation.box(extents=2 * half)
    p = np.random.default_rng(0).uniform(-1, 1, (5000, 3))
    np.testing.assert_allclose(signed_distance(box.vertices, box.faces, p), _box_sdf(p, half), atol=1e-9)


def test_sphere_matches_analytic_sdf_within_tessellation_error():
    r = 0.3
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    p = np.random.default_rng(1).uniform(-0.6, 0.6, (5000, 3))
    # Chord error of the tessellation bounds the difference to the true sphere.
    chord = r - np.linalg.norm(sphere.triangles_center, axis=1).min()
    d = signed_distance(sphere.vertices, sphere.faces, p)
    assert np.abs(d - (np.linalg.norm(p, axis=1) - r)).max() <= chord + 1e-9
    assert chord < 5e-4


def test_capsule_matches_analytic_sdf():
    r, h = 0.1, 0.4
    cap = trimesh.creation.capsule(height=h, radius=r, count=[64, 64])
    p = np.random.default_rng(2).uniform(-0.5, 0.5, (5000, 3))
    z = np.clip(p[:, 2], -h / 2, h / 2)
    exact = np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) - r
    d = signed_distance(cap.vertices, cap.faces, p)
    assert np.abs(d - exact).max() < 2e-3
    assert (np.sign(d) == np.sign(exact))[np.abs(exact) > 2e-3].all()


def test_self_intersecting_union_uses_winding_number_sign():
    a = trimesh.creation.capsule(height=0.6, radius=0.1)
    b = a.copy()
    b.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 3, [0, 1, 0]))
    v = np.concatenate([a.vertices, b.vertices])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])
    p = np.random.default_rng(3).uniform(-0.45, 0.45, (6000, 3))
    d = signed_distance(v, f, p)
    inside_wn = igl.winding_number(v, f.astype(np.int64), p) > 0.5
    np.testing.assert_array_equal(d < 0, inside_wn)
    # Points inside both capsules (winding number 2) are inside, not outside as parity would say.
    both = (a.contains(p)) & (b.contains(p))
    assert both.sum() > 20 and (d[both] < 0).all()
    # Magnitude: exact distance to the nearest triangle of the soup.
    sq, _, _ = igl.point_mesh_squared_distance(p, v, f.astype(np.int64))
    np.testing.assert_allclose(np.abs(d), np.sqrt(sq), atol=1e-12)


def test_posed_anny_matches_trimesh(anny_body):
    from baselines.base import Mesh, Observation
    from baselines.mesh_gt import TrimeshGT
    from benchmark.gt_bench import bench_body

    v, f = bench_body()
    rng = np.random.default_rng(4)
    tri = v[f[rng.integers(0, len(f), 3000)]].mean(1)
    p = np.concatenate([tri + rng.normal(0, 0.02, tri.shape), rng.uniform(v.min(0) - 0.3, v.max(0) + 0.3, (2000, 3))])
    ours = MeshSDF(v, f)(p)
    trimesh_gt = TrimeshGT()
    ref = trimesh_gt.query(trimesh_gt.prepare(Observation(mesh=Mesh(v, f))), p)
    assert np.abs(np.abs(ours) - np.abs(ref)).max() <= 5e-5  # trimesh-gt answers in float32
    # Same sign, except where trimesh's ray test contradicts the exact winding number
    # (a posed body touches itself); there ours follows the winding number.
    differ = np.sign(ours) != np.sign(ref)
    assert differ.mean() < 0.005
    exact_inside = igl.winding_number(v.astype(np.float64), f.astype(np.int64), p[differ]) > 0.5
    np.testing.assert_array_equal(ours[differ] < 0, exact_inside)


def test_open_or_flipped_mesh_is_rejected():
    box = trimesh.creation.box()
    with pytest.raises(MeshNotClosedError, match="boundary"):
        check_closed(box.faces[1:])
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(MeshNotClosedError):
        MeshSDF(box.vertices, flipped)
    check_closed(box.faces)


def test_z_order_queries_give_the_same_values(anny_body):
    """Querying in Z order (faster tree walks) changes no value: the bytes of a dataset stay."""
    from generators.sampling import SurfaceSampler, sample_queries

    pose = np.zeros((1, 52, 3))
    pose[0, 0, 0] = np.pi / 2
    vertices = anny_body.pose(pose, np.zeros((1, 3)), np.full((1, len(anny_body.shape_labels)), 0.5)).vertices[0]
    points, _ = sample_queries(SurfaceSampler(vertices, anny_body.faces), 4096, np.random.default_rng(0))
    given = MeshSDF(vertices, anny_body.faces, sort_queries=False)(points)
    assert np.array_equal(MeshSDF(vertices, anny_body.faces)(points), given)
