"""``bench gt``: our exact ground truth (``exact-gt``) against trimesh.proximity.signed_distance
(``trimesh-gt``), side by side, each timed from the mesh to the answer (tree builds included);
``bench gt --peers``: against every peer engine of :mod:`benchmark.profilers.peers` on ordinary
and self-overlapping frames.

Both run on the same posed Anny body (the procedural raise-arm motion, mid-clip) and the same
stratified query points, in one process, one after the other for each query count: one
warm-up call, then the median of :data:`benchmark.harness.timing.MIN_RUNS` timed calls each (every call
builds its trees anew, so repeating it memoises nothing); the peers are timed in interleaved
rounds instead (:func:`timed_rounds`). Where the body overlaps itself the
two differ in depth by design: ours measures to the union's boundary, trimesh to the nearest
triangle.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from baselines.mesh_gt import ExactGT, TrimeshGT
from benchmark.harness.records import environment
from benchmark.harness.timing import MIN_RUNS, PerfCounterClock, measure
from benchmark.profilers import BenchOptions
from benchmark.profilers.peers import PEERS, available
from benchmark.report import markdown_table
from core.seeds import rng_for
from core.types import Mesh, Observation
from generators.bodies import load_body_model
from generators.ground_truth import MeshSDF
from generators.motion import procedural_sequence
from generators.motion.procedural import make_sequence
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

# The peer frames: (motion, kind). Mid-clip, where a squat presses the thighs into the calves.
PEER_FRAMES = (("raise_arm", "ordinary"), ("idle", "ordinary"), ("bend_pick", "self-overlapping"),
               ("squat", "self-overlapping"))
PEER_SIZES = (1000, 20000)


@dataclass(frozen=True)
class PeerRow:
    """One engine on one frame: median time (ms) of building its structures and answering,
    the CPU time it used per wall-clock second (how many cores it kept busy), how many of the
    points it signs otherwise than we do, and how far its magnitude is from ours where both
    call a point inside (depth to the nearest triangle against depth to the union's boundary)."""

    frame: str
    kind: str
    buried_faces: int
    queries: int
    engine: str
    sign: str
    ms: float
    cores_busy: float
    sign_disagreements: int
    max_depth_difference_m: float
    max_abs_difference_m: float


def peer_frame(motion: str, seed: int = 0) -> tuple[np.ndarray, np.ndarray, int]:
    """A posed Anny body mid-``motion`` (float64 vertices, faces) and its number of buried faces."""

    body = load_body_model("anny")
    clip = make_sequence(motion, f"bench-{motion}", "bench", np.random.default_rng([seed, 7]))
    frame = clip.num_frames // 2
    shape = body.subject_shape(rng_for(seed, "bench"))
    batch = body.pose(clip.poses[frame:frame + 1], clip.trans[frame:frame + 1], shape[None])
    vertices = place_on_floor(batch.vertices, batch.keypoints)[0][0].astype(np.float64)
    buried = int(MeshSDF(vertices, body.faces, check=False).buried(np.arange(len(body.faces))).sum())
    return vertices, body.faces, buried


PEER_ROUNDS = 5          # timed rounds of the peer bench: every engine twice per round, the second call timed


def _cpu_timed(run) -> tuple[np.ndarray, float, float]:
    """``run()``'s answer, its wall time (s) and CPU time (s)."""
    w, c = time.perf_counter(), time.process_time()
    answer = run()
    return answer, time.perf_counter() - w, time.process_time() - c


def timed_rounds(runs: dict[str, object], rounds: int = PEER_ROUNDS, once: frozenset[str] = frozenset()
                 ) -> dict[str, tuple[np.ndarray, float, float]]:
    """Per engine of ``runs`` (name -> ``run()``): its answer, the median wall time (ms) of
    ``rounds`` timed calls and the CPU seconds per wall second over them. Each round calls every
    engine in turn, twice, and times the second call: the engine is timed warm, as it runs
    frame after frame, and a drift in the machine's load reaches every engine alike. The
    engines of ``once`` (too slow to repeat) are called once, in the first round."""
    answers: dict[str, np.ndarray] = {}
    walls: dict[str, list[float]] = {name: [] for name in runs}
    cpus: dict[str, list[float]] = {name: [] for name in runs}
    for r in range(rounds):
        for name, run in runs.items():
            if name in once and r:
                continue
            if name not in once:
                run()
            answers[name], wall, cpu = _cpu_timed(run)
            walls[name].append(wall)
            cpus[name].append(cpu)
    return {name: (answers[name], 1000 * float(np.median(walls[name])), float(sum(cpus[name]) / max(sum(walls[name]), 1e-12)))
            for name in runs}


def run_peer_bench(sizes: tuple[int, ...] = PEER_SIZES, seed: int = 0, log=print) -> list[PeerRow]:
    """Our engine and every installed peer on each of :data:`PEER_FRAMES`, at each query count,
    timed in interleaved rounds (:func:`timed_rounds`)."""
    import numba

    missing = [p for p in PEERS if not available(p)]
    for peer in missing:
        log(f"skipped {peer.name}: {peer.package} is not installed (pip install -e '.[peers]')")
    present = [p for p in PEERS if p not in missing]
    signs = {"ours (exact-gt)": "winding number, union depth", **{p.name: p.sign for p in present}}
    rows = []
    for motion, kind in PEER_FRAMES:
        vertices, faces, buried = peer_frame(motion, seed)
        sampler = SurfaceSampler(vertices, faces)
        for n in sizes:
            points, _ = sample_queries(sampler, n, rng_for(seed, "bench-peers", motion, n))
            runs = {"ours (exact-gt)": lambda: MeshSDF(vertices, faces, check=False)(points),
                    **{p.name: (lambda p=p: p.run(vertices, faces, points)) for p in present}}
            slow = frozenset({"trimesh"} if n > 5000 else ())                 # trimesh: ~21 s at 20K, once
            timed = timed_rounds(runs, once=slow)
            ours = timed["ours (exact-gt)"][0]
            both_inside = ours < 0
            for name, (d, e_ms, e_busy) in timed.items():
                inside = both_inside & (d < 0)
                row = PeerRow(frame=motion, kind=kind, buried_faces=buried, queries=n, engine=name, sign=signs[name],
                              ms=e_ms, cores_busy=e_busy, sign_disagreements=int((np.sign(d) != np.sign(ours)).sum()),
                              max_depth_difference_m=float(np.abs(d[inside] - ours[inside]).max(initial=0.0)),
                              max_abs_difference_m=float(np.abs(d - ours).max()))
                log(f"{motion:>10} {kind:>16} {n:>6d} {name:>24} {e_ms:>9.1f} {e_busy:>5.2f} "
                    f"{row.sign_disagreements:>6d} {row.max_depth_difference_m:>10.4f}")
                rows.append(row)
    log(f"(ours on {numba.get_num_threads()} numba threads; cores busy = CPU seconds per wall second)")
    return rows


PEER_HEADER = (f"{'frame':>10} {'kind':>16} {'points':>6} {'engine':>24} {'ms':>9} {'cores':>5} {'signs':>6} "
               f"{'depth Δ m':>10}")


def run(options: BenchOptions, log=print) -> dict:
    """Both engines at every query count of ``options``, a table row each as it is measured;
    with ``options.peers`` every peer engine on the peer frames instead."""
    if options.peers:
        log(PEER_HEADER)
        sizes = options.sizes if options.sizes != BenchOptions.sizes else PEER_SIZES
        return {"bench": "gt-peers", "rounds": PEER_ROUNDS, "rows": [asdict(r) for r in run_peer_bench(sizes, options.seed, log)],
                "environment": environment()}
    log(HEADER)
    return {"bench": "gt", "rows": [asdict(r) for r in run_gt_bench(options.sizes, seed=options.seed, log=log)]}


def markdown(payload: dict) -> str:
    """The peer table of a ``gt-peers`` payload: per frame and query count, every engine's time,
    its ratio to ours, the cores it kept busy, its sign disagreements with ours and its largest
    depth difference where both call a point inside."""
    rows, out = payload["rows"], []
    ours = {(r["frame"], r["queries"]): r["ms"] for r in rows if r["engine"].startswith("ours")}
    for r in rows:
        out.append([f"{r['frame']} ({r['kind']}, {r['buried_faces']} buried faces)", f"{r['queries']:,}", r["engine"],
                    r["sign"], f"{r['ms']:.1f}", f"{r['ms'] / ours[r['frame'], r['queries']]:.2f}",
                    f"{r['cores_busy']:.2f}", str(r["sign_disagreements"]), f"{100 * r['max_depth_difference_m']:.2f}"])
    table = markdown_table(("frame", "points", "engine", "sign", "ms", "x ours", "cores busy", "signs differ",
                            "depth Δ cm"), out)
    signed = [r for r in rows if not r["engine"].startswith("ours") and r["sign_disagreements"] == 0]
    note = (f"Times are the median of {payload.get('rounds', 3)} calls (trimesh at 20K: one call), timed in rounds that call every "
            "engine twice in turn and time the second call (warm, as frame after frame); each call goes from the mesh to the answer (structures "
            "built anew); `cores busy` is CPU seconds per wall second. `signs differ`: points an engine signs "
            "otherwise than the winding number does; `depth Δ`: its largest difference from ours where both "
            "call a point inside (depth to the nearest triangle, buried or not, against depth to the union's "
            f"boundary). {len(signed)} of {len(rows) - len(ours)} peer runs sign every point as we do.")
    return "\n".join([*table, "", note])
