"""Warp's mesh queries on the CPU (one thread), for the peer comparison of ``bench gt --peers``.

Warp compiles a kernel from this module's source on first use and caches the build in its
kernel cache (``~/.cache/warp``), so the first call is slow and is the benchmark's warm-up.
"""

from __future__ import annotations

import numpy as np

try:
    import warp as wp
except ImportError:          # the peers extra is missing: benchmark.profilers.peers skips Warp
    wp = None

if wp is not None:
    wp.config.quiet = True

    @wp.kernel
    def _signed_pseudonormal(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
        tid = wp.tid()
        p = points[tid]
        q = wp.mesh_query_point_sign_normal(mesh, p, 1.0e6)
        if q.result:
            out[tid] = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v)) * q.sign


def signed_distance_pseudonormal(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N,)`` float64 signed distance (negative inside), Warp's BVH and pseudonormal sign, float32 inside."""
    mesh = wp.Mesh(points=wp.array(np.asarray(vertices, np.float32), dtype=wp.vec3, device="cpu"),
                   indices=wp.array(np.asarray(faces, np.int32).ravel(), dtype=wp.int32, device="cpu"))
    p = wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros(len(points), dtype=float, device="cpu")
    wp.launch(_signed_pseudonormal, dim=len(points), inputs=[mesh.id, p, out], device="cpu")
    # Warp's sign_normal is +1 outside, -1 inside
    return out.numpy().astype(np.float64)
