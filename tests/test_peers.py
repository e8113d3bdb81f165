"""The peer engines of ``bench gt --peers`` measure what we think they do: each wrapper's sign
convention (negative inside) and magnitude on a sphere, where every engine is right; those not
installed here (the ``peers`` extra) are skipped by name."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from benchmark.profilers.peers import PEERS, available
from generators.ground_truth import MeshSDF


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    points = np.random.default_rng(0).uniform(-0.5, 0.5, (400, 3))
    exact = np.linalg.norm(points, axis=1) - 0.3
    return np.asarray(mesh.vertices), np.asarray(mesh.faces), points, exact


@pytest.mark.parametrize("peer", PEERS, ids=[p.name for p in PEERS])
def test_a_peer_is_negative_inside_and_metric_on_a_sphere(peer, sphere):
    if not available(peer):
        pytest.skip(f"{peer.package} is not installed (pip install -e '.[peers]')")
    vertices, faces, points, exact = sphere
    d = peer.run(vertices, faces, points)
    clear = np.abs(exact) > 0.005
    assert (np.sign(d[clear]) == np.sign(exact[clear])).all()
    assert np.abs(d - exact).max() < 0.002                 # the tessellation's sagitta, about 0.9 mm
    ours = np.abs(MeshSDF(vertices, faces)(points))
    if peer.nearest_magnitude:
        np.testing.assert_allclose(np.abs(d), ours, atol=1e-5)
    else:                                                  # scaled by 1 - 2w: off the distance by up to a millimetre
        assert not np.allclose(np.abs(d), ours, atol=1e-5)


def test_the_peer_bench_times_the_engines_in_interleaved_rounds():
    """Each round calls every engine twice in turn (the second call timed, warm); an engine too
    slow to repeat is called once, in the first round; each reports its last answer."""
    from benchmark.profilers.gt import timed_rounds

    calls = []

    def engine(name):
        return lambda: calls.append(name) or np.full(2, len(calls), float)

    out = timed_rounds({"a": engine("a"), "b": engine("b"), "slow": engine("slow")}, rounds=2, once=frozenset({"slow"}))
    assert calls == ["a", "a", "b", "b", "slow", "a", "a", "b", "b"]
    assert out["a"][0][0] == 7 and out["b"][0][0] == 9 and out["slow"][0][0] == 5
    assert all(ms > 0 and busy >= 0 for _, ms, busy in out.values())
