"""``bench gt``: our exact ground truth (``exact-gt``) against trimesh.proximity.signed_distance
(``trimesh-gt``), side by side, each timed from the mesh to the answer (tree builds included).

Both run on the same posed Anny body (the procedural raise-arm motion, mid-clip) and the same
stratified query points, in one process, one after the other for each query count: one
warm-up call, then the median of :data:`benchmark.timing.MIN_RUNS` timed calls each (every call
builds its trees anew, so repeating it memoises nothing). Where the body overlaps itself the
two differ in depth by design: ours measures to the union's boundary, trimesh to the nearest
triangle.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from baselines.mesh_gt import ExactGT, TrimeshGT
from benchmark.profilers import BenchOptions
from benchmark.timing import MIN_RUNS, PerfCounterClock, measure
from core.seeds import rng_for
from core.types import Mesh, Observation
from generators.bodies import load_body_model
from generators.motion import procedural_sequence
from generators.plan import GenerateConfig
from generators.sampling import SurfaceSampler, sample_queries
from generators.shard_builder import place_on_floor

SIZES = (1000, 5000, 20000, 50000)


@dataclass(frozen=True)
class GTBenchRow:
    queries: int
    ours_ms: float
    trimesh_ms: float
    runs: int
    speedup: float
    max_abs_diff_m: float
    sign_agreement: float


def bench_body(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A posed, floor-standing Anny body: (vertices (V, 3) float32, faces (F, 3))."""
    body = load_body_model("anny")
    config = GenerateConfig(sequences=10, seed=seed)
    motion = procedural_sequence(3, config.sequences, seed)  # index 3: raise_arm
    frame = motion.num_frames // 2
    shape = body.subject_shape(rng_for(seed, "bench"))
    batch = body.pose(motion.poses[frame:frame + 1], motion.trans[frame:frame + 1], shape[None])
    vertices, _ = place_on_floor(batch.vertices, batch.keypoints)
    return vertices[0], body.faces


def run_gt_bench(sizes: tuple[int, ...] = SIZES, seed: int = 0, log=print) -> list[GTBenchRow]:
    vertices, faces = bench_body(seed)
    obs = Observation(mesh=Mesh(vertices, faces))
    exact, reference = ExactGT(), TrimeshGT()
    sampler = SurfaceSampler(vertices, faces)
    rows = []
    for n in sizes:
        points, _ = sample_queries(sampler, n, rng_for(seed, "bench-queries", n))
        # These two calls are each engine's warm-up; the timed calls build their trees anew too.
        ours = exact.query(exact.prepare(obs), points)
        ref = reference.query(reference.prepare(obs), points)
        clock = PerfCounterClock()
        ours_ms = measure(lambda: exact.query(exact.prepare(obs), points), clock, warmup=0, runs=MIN_RUNS).median_ms
        trimesh_ms = measure(lambda: reference.query(reference.prepare(obs), points), clock, warmup=0,
                             runs=MIN_RUNS).median_ms
        row = GTBenchRow(queries=n, ours_ms=ours_ms, trimesh_ms=trimesh_ms, runs=MIN_RUNS,
                         speedup=trimesh_ms / ours_ms, max_abs_diff_m=float(np.abs(np.abs(ours) - np.abs(ref)).max()),
                         sign_agreement=float((np.sign(ours) == np.sign(ref)).mean()))
        log(f"{row.queries:>7d} {row.ours_ms:>10.1f} {row.trimesh_ms:>12.1f} {row.speedup:>9.1f}x "
            f"{row.max_abs_diff_m:>12.2e} {row.sign_agreement:>8.4f}")
        rows.append(row)
    return rows


HEADER = f"{'queries':>7} {'ours_ms':>10} {'trimesh_ms':>12} {'speedup':>10} {'max|Δd| m':>12} {'sign':>8}"


def run(options: BenchOptions, log=print) -> dict:
    """Both engines at every query count of ``options``, a table row each as it is measured."""
    log(HEADER)
    return {"bench": "gt", "rows": [asdict(r) for r in run_gt_bench(options.sizes, seed=options.seed, log=log)]}
