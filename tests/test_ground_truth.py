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


def _two_spheres():
    """Two overlapping icospheres as one self-intersecting mesh, and the closed-form SDF of their union."""
    r1, r2, c1, c2 = 0.3, 0.25, np.zeros(3), np.array([0.35, 0.0, 0.0])
    a = trimesh.creation.icosphere(subdivisions=4, radius=r1)
    b = trimesh.creation.icosphere(subdivisions=4, radius=r2)
    b.apply_translation(c2)
    v = np.concatenate([a.vertices, b.vertices])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])

    def exact(p):
        d1, d2 = np.linalg.norm(p - c1, axis=1), np.linalg.norm(p - c2, axis=1)
        # The circle where the spheres meet: centre m on the axis, radius rho.
        gap = np.linalg.norm(c2 - c1)
        axis = (c2 - c1) / gap
        x = (gap ** 2 + r1 ** 2 - r2 ** 2) / (2 * gap)
        m, rho = c1 + x * axis, np.sqrt(r1 ** 2 - x ** 2)
        along = (p - m) @ axis
        across = np.linalg.norm(p - m - along[:, None] * axis, axis=1)
        to_circle = np.hypot(across - rho, along)

        def to_exposed_part(c, r, dist, other_c, other_r):
            # Nearest point of this sphere is radial; if the other sphere swallows it, the
            # nearest exposed point of this sphere lies on the circle.
            radial = c + r * (p - c) / dist[:, None]
            return np.where(np.linalg.norm(radial - other_c, axis=1) >= other_r, np.abs(dist - r), to_circle)

        depth = np.minimum(to_exposed_part(c1, r1, d1, c2, r2), to_exposed_part(c2, r2, d2, c1, r1))
        return np.where((d1 < r1) | (d2 < r2), -depth, depth)

    edge = np.linalg.norm(a.vertices[a.edges_unique[:, 0]] - a.vertices[a.edges_unique[:, 1]], axis=1).max()
    chord = max(r1 - np.linalg.norm(a.triangles_center, axis=1).min(), r2 - np.linalg.norm(b.triangles_center - c2, axis=1).min())
    return v, f, exact, edge, chord


def test_overlapping_spheres_match_the_closed_form_union():
    """Inside both spheres the winding number is 2 (ray parity says outside); the depth there is
    to the union's boundary, which near the intersection circle is not the nearest triangle."""
    v, f, exact, edge, chord = _two_spheres()
    p = np.random.default_rng(3).uniform([-0.4, -0.35, -0.35], [0.7, 0.35, 0.35], (8000, 3))
    d = MeshSDF(v, f)(p)
    want = exact(p)
    clear = np.abs(want) > chord
    np.testing.assert_array_equal(d[clear] < 0, want[clear] < 0)
    both = (np.linalg.norm(p, axis=1) < 0.3) & (np.linalg.norm(p - [0.35, 0, 0], axis=1) < 0.25)
    assert both.sum() > 150 and (d[both] < 0).all()
    # Exact to the tessellation: within the chord error away from the intersection circle and
    # within 1/8 of an edge (the cut of the triangles there) near it.
    assert np.abs(d - want).max() <= edge / 8 + chord
    nearest = np.sqrt(igl.point_mesh_squared_distance(p, v, f.astype(np.int64))[0])
    assert (np.abs(np.abs(want) - nearest)[both]).max() > 0.1    # the nearest-triangle depth would be far off


def _closest_on_triangles(p, tri):
    """Brute force: the distance from each point (N, 3) to each triangle (F, 3, 3), minimised
    over the triangles (Ericson, Real-Time Collision Detection 5.1.5, vectorised)."""
    a, b, c = (tri[None, :, k] for k in range(3))
    p = p[:, None]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp, cp = p - b, p - c
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
        q = a + ab * v[..., None] + ac * w[..., None]                       # inside the face
        cases = [
            ((d1 <= 0) & (d2 <= 0), a),
            ((d3 >= 0) & (d4 <= d3), b),
            ((d6 >= 0) & (d5 <= d6), c),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * (d1 / (d1 - d3))[..., None]),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * (d2 / (d2 - d6))[..., None]),
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
             b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None]),
        ]
    for mask, point in reversed(cases):                                   # the first case that holds wins
        q = np.where(mask[..., None], np.broadcast_to(point, q.shape), q)
    return np.linalg.norm(p - q, axis=-1).min(axis=1)


def test_torus_matches_brute_force_distance_and_analytic_inside():
    R, r = 0.3, 0.1
    torus = trimesh.creation.torus(major_radius=R, minor_radius=r, major_sections=40, minor_sections=20)
    p = np.random.default_rng(5).uniform(-0.45, 0.45, (600, 3))
    d = MeshSDF(torus.vertices, torus.faces)(p)
    np.testing.assert_allclose(np.abs(d), _closest_on_triangles(p, torus.vertices[torus.faces]), atol=1e-12)
    # Sign from the solid torus itself; the polygonal tube lies within its sagitta of the round one.
    tube = np.hypot(np.hypot(p[:, 0], p[:, 1]) - R, p[:, 2]) - r
    clear = np.abs(tube) > 0.01
    np.testing.assert_array_equal(d[clear] < 0, tube[clear] < 0)


@pytest.mark.slow
def test_posed_anny_matches_trimesh(anny_body):
    from baselines.mesh_gt import TrimeshGT
    from benchmark.profilers.gt import bench_body
    from core.types import Mesh, Observation

    v, f = bench_body()
    rng = np.random.default_rng(4)
    tri = v[f[rng.integers(0, len(f), 3000)]].mean(1)
    p = np.concatenate([tri + rng.normal(0, 0.02, tri.shape), rng.uniform(v.min(0) - 0.3, v.max(0) + 0.3, (2000, 3))])
    ours = MeshSDF(v, f)(p)
    trimesh_gt = TrimeshGT()
    ref = trimesh_gt.query(trimesh_gt.prepare(Observation(mesh=Mesh(v, f))), p)
    # Same sign, except where trimesh's ray test contradicts the exact winding number
    # (a posed body touches itself); there ours follows the winding number.
    differ = np.sign(ours) != np.sign(ref)
    assert differ.mean() < 0.005
    exact_inside = igl.winding_number(v.astype(np.float64), f.astype(np.int64), p[differ]) > 0.5
    np.testing.assert_array_equal(ours[differ] < 0, exact_inside)
    # Same magnitude (trimesh answers in float32: the nearest triangle), except inside where the
    # body overlaps itself: there ours is deeper, measured to the union's boundary.
    deeper = np.abs(ours) > np.abs(ref) + 5e-5
    assert np.abs(np.abs(ours) - np.abs(ref))[~deeper].max() <= 5e-5
    assert (ours[deeper] < 0).all() and deeper.mean() < 0.05


def test_inside_out_mesh_is_rejected():
    from generators.ground_truth import MeshInsideOutError

    box = trimesh.creation.box()
    with pytest.raises(MeshInsideOutError, match="inside out"):
        MeshSDF(box.vertices, box.faces[:, [0, 2, 1]])
    with pytest.raises(MeshInsideOutError):
        MeshSDF(box.vertices, box.faces[:, [0, 2, 1]], check=False)    # orientation is checked regardless


def test_open_or_flipped_mesh_is_rejected():
    box = trimesh.creation.box()
    with pytest.raises(MeshNotClosedError, match="boundary"):
        check_closed(box.faces[1:])
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(MeshNotClosedError):
        MeshSDF(box.vertices, flipped)
    check_closed(box.faces)


def _posed_overlapping(anny_body):
    from generators.motion.procedural import make_sequence
    from generators.shard_builder import place_on_floor

    motion = make_sequence("squat", "gt-squat", "gt", np.random.default_rng([0, 7]))
    frame = motion.num_frames // 2                        # the deepest squat: thighs pressed into calves
    batch = anny_body.pose(motion.poses[frame:frame + 1], motion.trans[frame:frame + 1],
                           np.full((1, len(anny_body.shape_labels)), 0.5))
    return place_on_floor(batch.vertices, batch.keypoints)[0][0].astype(np.float64)


def test_the_tree_finds_libigls_nearest_distance_and_exact_winding_number(anny_body):
    """Our BVH against libigl's own: the nearest-triangle distance to float precision, and the
    ray-counted winding number equal to the exact one (a sum of solid angles) everywhere."""
    from generators.mesh_bvh import TriangleBVH
    from generators.sampling import SurfaceSampler, sample_queries
    from generators.winding import winding_number

    vertices, faces = _posed_overlapping(anny_body), anny_body.faces
    points, _ = sample_queries(SurfaceSampler(vertices, faces), 3000, np.random.default_rng(0))
    bvh = TriangleBVH(vertices[faces])
    sq, face, closest = bvh.nearest(points)
    ref = igl.point_mesh_squared_distance(points, vertices, faces.astype(np.int64))[0]
    np.testing.assert_allclose(np.sqrt(sq), np.sqrt(ref), rtol=0, atol=1e-12)
    np.testing.assert_allclose(((points - closest) ** 2).sum(axis=1), sq, rtol=1e-9, atol=1e-15)
    exact = igl.winding_number(vertices, faces.astype(np.int64), points)
    w = winding_number(bvh, points, lambda p: igl.winding_number(vertices, faces.astype(np.int64), p))
    np.testing.assert_array_equal(w, np.round(exact))
    assert (w == 2).any()                                 # the frame overlaps itself: some points are inside twice
    mask = np.zeros(len(faces), bool)
    mask[::2] = True
    sq_even, face_even, _ = bvh.nearest(points, mask)
    assert (face_even % 2 == 0).all() and (sq_even >= sq).all()


def test_the_same_values_whatever_the_thread_count(anny_body):
    """The tree (built level by level in parallel) and the values are the same bytes on one
    thread and on all."""
    import numba

    from generators.mesh_bvh import TriangleBVH
    from generators.sampling import SurfaceSampler, sample_queries

    vertices, faces = _posed_overlapping(anny_body), anny_body.faces
    points, _ = sample_queries(SurfaceSampler(vertices, faces), 4096, np.random.default_rng(1))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one, tree_one = MeshSDF(vertices, faces)(points), TriangleBVH(vertices[faces])
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many, tree_many = MeshSDF(vertices, faces)(points), TriangleBVH(vertices[faces])
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(one, many)
    assert np.array_equal(tree_one.order, tree_many.order)
    assert all(np.array_equal(a, b) for a, b in zip(tree_one.nodes, tree_many.nodes))


def test_the_burial_pass_is_local_and_gives_the_brute_force_union_depth(anny_body):
    """Inside a squat, a point whose nearest triangle is buried gets the distance to the union's
    boundary as the definition gives it over every face (each face tested for burial, each one
    beside a buried face cut), whatever other points are asked with it; asked alone, it tests
    and cuts a fraction of the faces that all such points need."""
    from generators import mesh_bvh
    from generators.sampling import SurfaceSampler, sample_queries

    vertices, faces = _posed_overlapping(anny_body), anny_body.faces
    points, _ = sample_queries(SurfaceSampler(vertices, faces), 3000, np.random.default_rng(2))
    every = MeshSDF(vertices, faces)
    sq, nearest, _ = every.bvh.nearest(points)
    buried = every.buried(np.arange(len(faces)))
    deep = points[(every.winding_number(points) > 0.5) & buried[nearest]]
    assert len(deep) >= 20
    # The definition by brute force: every face whole unless it shares a vertex with a buried one,
    # those by their exposed sub-triangles.
    every._classify(np.arange(len(faces)))
    curve = np.flatnonzero(every._near_curve)
    every._cut(curve)
    parts = [every.vertices[every.faces[np.flatnonzero(~every._near_curve)]]] + [every._exposed_parts[f] for f in curve]
    boundary = np.concatenate(parts)
    pair_point = np.repeat(np.arange(len(deep)), len(boundary))
    brute_sq, _ = mesh_bvh.pairs_nearest(deep, pair_point, np.tile(boundary, (len(deep), 1, 1)))
    brute = -np.sqrt(brute_sq.reshape(len(deep), -1).min(axis=1))

    together = MeshSDF(vertices, faces)
    np.testing.assert_array_equal(together(deep), brute)
    alone = MeshSDF(vertices, faces)
    assert alone(deep[:1])[0] == brute[0]
    assert (alone._state > 0).sum() < (together._state > 0).sum() / 2
    assert len(alone._exposed_parts) < len(together._exposed_parts) / 2
    assert (alone._state > 0).sum() < buried.sum()        # no whole buried region is walked
