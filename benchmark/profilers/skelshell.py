"""SkelShell's inference time by stage: what ``prepare`` spends once per frame (capsule fit,
KD-tree, depth maps) and what ``query`` spends per batch (nearest points, capsule distances,
all features, the network), beside the whole calls.

Each stage is timed on its own with the harness's clock (``measure``) on frame 0 of an
evaluation set and the harness's timing points for that frame.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from baselines.skelshell.features import KDTree, capsule_distances, capsule_fit, depth_map, query_features
from baselines.skelshell.method import SkelShell
from benchmark.harness.records import environment
from benchmark.harness.timing import StageRow, clock_for, stage_timer
from benchmark.profilers import BenchOptions
from benchmark.report import stages_markdown
from core.errors import UserError
from dataset.frames import EvalSet, load_eval_set


def run_skelshell_bench(data: EvalSet, checkpoint: str, sizes: tuple[int, ...], warmup: int = 10, runs: int = 100,
                        seed: int = 0) -> list[StageRow]:
    """Time each stage of SkelShell with ``checkpoint`` on ``data``'s frame 0 (its observation profile)."""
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


def run(options: BenchOptions, log=print) -> dict:
    """Every stage of a SkelShell checkpoint on ``options.data``'s test frame 0, as
    ``options.observation`` sees it."""
    if not options.data:
        raise UserError("bench skelshell needs --data DIR/<dataset>/<version> (its test frame 0 is timed)")
    data = load_eval_set(Path(options.data), frames=1, queries=1, seed=options.seed, observation=options.observation)
    checkpoint = options.checkpoint or "skelshell-ideal.pt"
    rows = run_skelshell_bench(data, checkpoint, options.sizes, seed=options.seed)
    log(f"{'stage':<28} {'per':<16} {'median ms':>10} {'p90 ms':>9}")
    for r in rows:
        log(f"{r.stage:<28} {r.per:<16} {r.median_ms:>10.3f} {r.p90_ms:>9.3f}")
    return {"bench": "skelshell", "checkpoint": checkpoint, "observation": options.observation,
            "dataset": {k: data.dataset[k] for k in ("name", "version", "content_hash")},
            "frame": data.sample_ids[0], "stages": [asdict(r) for r in rows], "environment": environment()}


def markdown(payload: dict) -> str:
    """The payload's stage table, as Markdown (for ``docs/results/``)."""
    return "\n".join(stages_markdown(payload["stages"]))
