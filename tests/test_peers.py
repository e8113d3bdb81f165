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
