import numpy as np
from scipy import stats

from generators.ground_truth import MeshSDF
from generators.sampling import MID_OFFSET_M, NEAR_OFFSET_M, SurfaceSampler, sample_queries, stratum_counts


def test_face_counts_are_proportional_to_area():
    # Four triangles of areas 1, 2, 3 and 4 (x 0.5).
    v, f = [], []
    for i, s in enumerate([1.0, 2.0, 3.0, 4.0]):
        v += [[10 * i, 0, 0], [10 * i + s, 0, 0], [10 * i, 1, 0]]
        f.append([3 * i, 3 * i + 1, 3 * i + 2])
    sample = SurfaceSampler(np.array(v, float), np.array(f)).sample(40000, np.random.default_rng(0))
    counts = np.bincount(sample.faces, minlength=4)
    expected = 40000 * np.array([1, 2, 3, 4]) / 10
    assert stats.chisquare(counts, expected).pvalue > 1e-3
    # Points lie inside their triangles (z = 0, within the triangle's x/y range).
    tri = np.array(v, float)[np.array(f)][sample.faces]
    assert np.allclose(sample.points[:, 2], 0)
    assert ((sample.points[:, 0] >= tri[:, 0, 0] - 1e-12) & (sample.points[:, 1] >= -1e-12)).all()


def test_uniform_within_triangle():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    p = SurfaceSampler(v, np.array([[0, 1, 2]])).sample(20000, np.random.default_rng(1)).points
    # Uniform on the triangle x, y >= 0, x + y <= 1: the marginal of x has cdf 1 - (1 - x)^2.
    assert stats.kstest(p[:, 0], lambda x: 1 - (1 - x) ** 2).pvalue > 1e-3
    assert (p[:, 0] + p[:, 1] <= 1 + 1e-12).all()


def test_strata_proportions_and_ranges(anny_body):
    from benchmark.profilers.gt import bench_body

    v, f = bench_body()
    points, stratum = sample_queries(SurfaceSampler(v, f), 10000, np.random.default_rng(2))
    assert stratum_counts(10000) == (5000, 2000, 3000)
    assert np.bincount(stratum).tolist() == [5000, 2000, 3000]
    d = np.abs(MeshSDF(v, f)(points))
    assert d[stratum == 0].max() <= NEAR_OFFSET_M + 1e-6
    assert d[stratum == 1].max() <= MID_OFFSET_M * np.sqrt(3) + 1e-6
    assert d[stratum == 1].max() > NEAR_OFFSET_M
    lo, hi = v.min(0) - 0.5, v.max(0) + 0.5
    u = points[stratum == 2]
    assert ((u >= lo) & (u <= hi)).all()
    # Uniform in the box: each axis' mean is the box centre within 4 standard errors.
    se = (hi - lo) / np.sqrt(12 * len(u))
    assert (np.abs(u.mean(0) - (lo + hi) / 2) < 4 * se).all()
