"""Each baseline against an analytic case."""

import numpy as np
import pytest
import trimesh

from baselines.geometry import BODY_SEGMENTS, capsule_sdf, skeleton
from baselines.registry import make_method
from core.errors import UserError
from core.types import Mesh, Observation


def test_aabb_is_the_exact_sdf_of_the_grown_box():
    rng = np.random.default_rng(0)
    surface = rng.uniform([0, 0, 0], [1, 2, 3], (2048, 3))
    surface[:8] = [[x, y, z] for x in (0, 1) for y in (0, 2) for z in (0, 3)]  # the corners
    method = make_method("aabb")
    state = method.prepare(Observation(surface_points=surface.astype(np.float32)))
    points = np.array([[0.5, 1.0, 1.5], [2.0, 1.0, 1.5], [2.0, 3.0, 4.0], [0.5, 1.0, -0.05]], np.float32)
    expected = [-0.55, 0.95, np.sqrt(3 * 0.95 ** 2), 0.0]
    np.testing.assert_allclose(method.query(state, points), expected, atol=1e-6)


def test_capsule_sdf_analytic():
    a, b, r = np.array([[0.0, 0, 0]]), np.array([[0.0, 0, 1]]), np.array([0.1])
    points = np.array([[0.5, 0, 0.5], [0, 0, 1.5], [0, 0, 0.5], [0, 0.3, -0.4]])
    np.testing.assert_allclose(capsule_sdf(points, a, b, r), [0.4, 0.4, -0.1, 0.4], atol=1e-12)


def _capsule_surface(a, b, radii, per_capsule=400, seed=0):
    """Points on the cylindrical middle of each capsule (t in [0.3, 0.7])."""
    rng = np.random.default_rng(seed)
    out = []
    for ak, bk, rk in zip(a, b, radii):
        axis = (bk - ak) / np.linalg.norm(bk - ak)
        u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        t, phi = rng.uniform(0.3, 0.7, per_capsule), rng.uniform(0, 2 * np.pi, per_capsule)
        out.append(ak + t[:, None] * (bk - ak) + rk * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
    return np.concatenate(out)


def _spread_keypoints():
    """32 keypoints whose 19 body segments are far apart (no capsule touches another's points)."""
    rng = np.random.default_rng(3)
    return rng.uniform(-10, 10, (32, 3))


def test_capsules19_fit_recovers_radii_of_capsule_surfaces():
    kp = _spread_keypoints()
    a, b = skeleton(kp)
    true_radii = np.linspace(0.05, 0.2, len(BODY_SEGMENTS))
    surface = _capsule_surface(a, b, true_radii)
    method = make_method("capsules19-fit")
    assert method.inputs == frozenset({"keypoints", "surface_points"})
    state = method.prepare(Observation(keypoints=kp, surface_points=surface))
    np.testing.assert_allclose(state[2], true_radii, rtol=1e-6)
    on_surface = method.query(state, surface.astype(np.float32))
    assert (on_surface < 1e-5).all()                 # never outside the union
    assert np.mean(np.abs(on_surface) < 1e-5) > 0.99  # on it, except where another capsule crosses


def test_capsules19_radii_scale_with_stature_from_keypoints():
    from baselines.capsules import RADIUS_FRACTIONS
    from baselines.geometry import stature

    kp = np.zeros((32, 3))
    # a standing stick figure: ankles z=0.1, knees 0.5, hips 0.9, pelvis 1.0, spine 1.1/1.2/1.3, neck 1.5, head 1.6
    for idx, z in (((7, 8), 0.1), ((4, 5), 0.5), ((1, 2), 0.9), ((0,), 1.0), ((3,), 1.1), ((6,), 1.2), ((9,), 1.3),
                   ((12,), 1.5), ((15,), 1.6)):
        kp[list(idx), 2] = z
    assert stature(kp) == pytest.approx(1.07 * (0.9 + 0.6))
    method = make_method("capsules19")
    assert method.inputs == frozenset({"keypoints"})
    a, b, radii = method.prepare(Observation(keypoints=kp))
    assert len(radii) == 19
    np.testing.assert_allclose(radii, RADIUS_FRACTIONS * 1.07 * 1.5)
    head_top = np.array([[0.0, 0.0, 1.6 + radii[4] + 0.1]])    # 10 cm above the head capsule
    assert method.query((a, b, radii), head_top)[0] == pytest.approx(0.1, abs=1e-6)


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=5, radius=0.3)


@pytest.mark.parametrize("name", ["voxel32", "voxel64"])
def test_voxel_sphere_within_one_voxel(sphere, name):
    method = make_method(name)
    grid = method.prepare(Observation(mesh=Mesh(sphere.vertices.astype(np.float32), sphere.faces)))
    cell = grid.spacing.max()
    rng = np.random.default_rng(1)
    inside_grid = rng.uniform(-0.38, 0.38, (4000, 3))
    exact = np.linalg.norm(inside_grid, axis=1) - 0.3
    err = np.abs(method.query(grid, inside_grid.astype(np.float32)) - exact)
    assert err.max() < cell
    far = np.array([[2.0, 0, 0], [0, -3.0, 1.0]])
    pred = method.query(grid, far.astype(np.float32))
    exact_far = np.linalg.norm(far, axis=1) - 0.3
    assert (pred >= exact_far - cell).all() and (pred - exact_far < 0.2).all()  # clamped: an upper bound


@pytest.mark.parametrize("name", ["nearest-point", "nearest-point-wn"])
def test_nearest_point_on_a_dense_sphere(sphere, name):
    rng = np.random.default_rng(2)
    surface = rng.normal(size=(20000, 3))
    surface = 0.3 * surface / np.linalg.norm(surface, axis=1, keepdims=True)
    keypoints = np.zeros((32, 3), np.float32)   # the "skeleton" is the centre
    method = make_method(name)
    state = method.prepare(Observation(keypoints=keypoints, surface_points=surface.astype(np.float32)))
    radius = np.concatenate([rng.uniform(0.0, 0.27, 1000), rng.uniform(0.33, 1.5, 1000)])
    direction = rng.normal(size=(2000, 3))
    points = radius[:, None] * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    pred = method.query(state, points.astype(np.float32))
    exact = radius - 0.3
    assert (np.sign(pred) == np.sign(exact)).all()
    assert np.abs(np.abs(pred) - np.abs(exact)).max() < 0.012   # point spacing ~7 mm


def test_method_parameters_are_typed_and_checked():
    method = make_method("voxel32", {"resolution": "16", "margin": "0.2"})
    assert method.get_params() == {"resolution": 16, "margin": 0.2}
    assert make_method("capsules19", {"fit": "true"}).fit is True
    with pytest.raises(UserError, match="no parameter 'size'"):
        make_method("voxel32", {"size": "3"})
    with pytest.raises(UserError, match="expected int"):
        make_method("voxel32", {"resolution": "many"})
    with pytest.raises(UserError, match="sign must be one of"):
        make_method("nearest-point", {"sign": "parity"})
    with pytest.raises(UserError, match="unknown method 'nope'"):
        make_method("nope")
