"""SkelShell's inference time by stage: what ``prepare`` spends once per frame (capsule fit,
KD-tree, depth maps) and what ``query`` spends per batch (nearest points, capsule distances,
all features, the network), beside the whole calls.

Each stage is timed on its own with the harness's clock (``measure``) on frame 0 of an
evaluation set and the harness's timing points for that frame.
"""

from __future__ import annotations

import numpy as np

from benchmark.frames import EvalSet
from benchmark.timing import StageRow, clock_for, stage_timer


def run_skelshell_bench(data: EvalSet, checkpoint: str, sizes: tuple[int, ...], warmup: int = 10, runs: int = 100,
                        seed: int = 0) -> list[StageRow]:
    """Time each stage of SkelShell with ``checkpoint`` on ``data``'s frame 0 (its observation profile)."""
    from baselines.skelshell.features import KDTree, capsule_distances, capsule_fit, depth_map, query_features
    from baselines.skelshell.method import SkelShell

    method, clock = SkelShell(checkpoint=checkpoint), clock_for("cpu")
    obs = data.observation(0, method.inputs)
    rows: list[StageRow] = []
    timed = stage_timer(rows, clock, warmup, runs)

    state = timed("prepare (all of the below)", "frame", lambda: method.prepare(obs))
    frame, bias = state
    timed("capsule fit", "frame", lambda: capsule_fit(frame.points, frame.a, frame.ab, frame.radii, frame.frame))
    timed("KD-tree", "frame", lambda: KDTree(frame.points))
    for cam in obs.cameras or ():
        timed("depth map", "frame, camera", lambda: depth_map(frame.points, cam.pose, cam.model))
    k = method.neighbours
    for n in sizes:
        points = np.asarray(data.timing_points(0, n, seed, 0), np.float32)
        per = f"{n} queries"
        timed("nearest points", per, lambda: frame.tree.query(points, k=k))
        timed("capsule distances", per, lambda: capsule_distances(points, frame.a, frame.ab, frame.radii))
        q = timed("features (all)", per, lambda: query_features(frame, points, k))
        timed("network", per, lambda: method._net(q, bias))
        timed("query (all)", per, lambda: method.query(state, points))
    return rows
