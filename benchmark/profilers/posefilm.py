"""PoseFiLM's per-stage inference time, as in the paper's section IV-F: PointNet, keypoint
MLP, fusion and FiLM generator (once per frame), then decoding at each query count.

Each stage is timed on its own with the harness's clock (``measure``) on frame 0 of an
evaluation set and the harness's timing points, in eager mode at the given precision.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from baselines.posefilm.method import SHIPPED, PoseFiLMMethod
from baselines.posefilm.model import centre_on_pelvis
from benchmark.harness.records import environment
from benchmark.harness.timing import StageRow, clock_for, measure, stage_timer
from benchmark.profilers import BenchOptions
from benchmark.report import markdown_table, stages_markdown
from core.errors import UserError
from dataset.frames import EvalSet, load_eval_set


def run_stage_bench(data: EvalSet, checkpoint: str, sizes: tuple[int, ...], precision: str = "fp32",
                    device: str = "cpu", warmup: int = 10, runs: int = 100, seed: int = 0) -> list[StageRow]:
    """Time each stage of the ``checkpoint``'s model on ``data``'s frame 0."""
    method = PoseFiLMMethod(checkpoint=checkpoint, precision=precision, device=device)
    model, clock = method.model, clock_for(device)
    if model.local_count:
        raise UserError("bench posefilm times the paper's variants; the local variant's features are not a model stage")
    obs = data.observation(0, method.inputs)
    kp = torch.tensor(np.asarray(obs.keypoints, np.float32), device=device)[None]
    surf = torch.tensor(np.asarray(obs.surface_points, np.float32), device=device)[None]
    kp, surf, _ = centre_on_pelvis(kp, surf)
    origin = kp.new_tensor(np.asarray(obs.keypoints[0], np.float32))
    rows: list[StageRow] = []
    timed = stage_timer(rows, clock, warmup, runs)

    with torch.inference_mode(), method._autocast():
        g = timed("pointnet", "frame", lambda: model.pointnet(surf))
        if model.use_keypoints:
            k = timed("keypoint_mlp", "frame", lambda: model.keypoint_mlp(kp.flatten(1)))
            fused = torch.cat([g, k], dim=1)
            z = timed("fusion", "frame", lambda: model.fusion(fused))
            c = torch.cat([z, k], dim=1)
        else:
            c = timed("fusion", "frame", lambda: model.fusion(g))
        cond = timed("film_generator", "frame", lambda: model.condition(c))
        timed("encode (all of the above)", "frame", lambda: model.condition(model.encode(kp, surf)[0]))
        for n in sizes:
            q = torch.tensor(data.timing_points(0, n, seed, 0), device=device)[None] - origin
            timed("decode", f"{n} queries", lambda: model.decode_conditioned(cond, q))
    return rows


PATHS = (("eager fp32", "fp32", False), ("eager bf16", "bf16", False), ("compiled fp32", "fp32", True),
         ("compiled bf16", "bf16", True))


@dataclass(frozen=True)
class PathRow:
    """One inference path on frame 0: median times (ms), the speed-up of prepare + query over
    the eager fp32 path at each size, and its deviation from eager fp32 on the frame's queries (m)."""

    path: str
    prepare_ms: float
    query_ms: dict[str, float]
    speedup: dict[str, float]
    max_deviation_m: float
    mean_deviation_m: float
    first_call_s: float


def run_path_bench(data: EvalSet, checkpoint: str, sizes: tuple[int, ...], device: str = "cpu", warmup: int = 10,
                   runs: int = 100, seed: int = 0) -> list[PathRow]:
    """Every inference path of :class:`~baselines.posefilm.method.PoseFiLMMethod`, side by side."""
    import time

    clock = clock_for(device)
    obs = data.observation(0, frozenset({"keypoints", "surface_points"}))
    points = {n: data.timing_points(0, n, seed, 0) for n in sizes}
    rows, reference = [], None
    for label, precision, compiled in PATHS:
        method = PoseFiLMMethod(checkpoint=checkpoint, precision=precision, compiled=compiled, device=device)
        start = time.perf_counter()
        state = method.prepare(obs)
        pred = method.query(state, data.query_points[0])     # compiles here, for the compiled paths
        first = time.perf_counter() - start
        reference = pred if reference is None else reference
        prepare = measure(lambda: method.prepare(obs), clock, warmup, runs).median_ms
        query = {str(n): measure(lambda: method.query(state, points[n]), clock, warmup, runs).median_ms for n in sizes}
        base = rows[0] if rows else None
        total = {k: prepare + v for k, v in query.items()}
        speedup = {k: ((base.prepare_ms + base.query_ms[k]) / t if base else 1.0) for k, t in total.items()}
        deviation = np.abs(pred - reference)
        rows.append(PathRow(label, prepare, query, speedup, float(deviation.max()), float(deviation.mean()), first))
    return rows


def run(options: BenchOptions, log=print) -> dict:
    """Every stage, then every inference path, of a PoseFiLM checkpoint on ``options.data``'s
    test frame 0."""
    if not options.data:
        raise UserError("bench posefilm needs --data DIR/<dataset>/<version> (its test frame 0 is timed)")
    sizes = options.sizes
    data = load_eval_set(Path(options.data), frames=1, seed=options.seed)
    checkpoint = options.checkpoint or SHIPPED
    rows = run_stage_bench(data, checkpoint, sizes, options.precision, options.device, seed=options.seed)
    log(f"{'stage':<28} {'per':<14} {'median ms':>10} {'p90 ms':>9}")
    for r in rows:
        log(f"{r.stage:<28} {r.per:<14} {r.median_ms:>10.3f} {r.p90_ms:>9.3f}")
    paths = run_path_bench(data, checkpoint, sizes, options.device, seed=options.seed)
    log(f"\n{'path':<14} {'prepare ms':>10} " + " ".join(f"{'q' + str(n) + ' ms':>10}" for n in sizes)
        + " " + " ".join(f"{'x' + str(n):>7}" for n in sizes) + f" {'max |d| m':>10} {'mean |d| m':>10} {'first s':>8}")
    for p in paths:
        log(f"{p.path:<14} {p.prepare_ms:>10.3f} " + " ".join(f"{p.query_ms[str(n)]:>10.3f}" for n in sizes) + " "
            + " ".join(f"{p.speedup[str(n)]:>7.2f}" for n in sizes)
            + f" {p.max_deviation_m:>10.5f} {p.mean_deviation_m:>10.6f} {p.first_call_s:>8.1f}")
    log("(x N: eager fp32's prepare + query time over the path's; |d|: deviation from eager fp32 on the frame's "
        "queries)")
    return {"bench": "posefilm", "checkpoint": checkpoint, "precision": options.precision,
            "dataset": {k: data.dataset[k] for k in ("name", "version", "content_hash")},
            "frame": data.sample_ids[0], "stages": [asdict(r) for r in rows],
            "paths": [asdict(p) for p in paths], "environment": environment()}


def markdown(payload: dict) -> str:
    """The payload's stage table and its inference paths side by side, as Markdown."""
    sizes = list(payload["paths"][0]["query_ms"])
    lines = stages_markdown(payload["stages"]) + ["", "Inference paths (x: eager fp32's prepare + query time over the path's; deviation from eager fp32 on "
              "the frame's queries):", ""]
    lines += markdown_table(("path", "prepare ms", *(f"query ms {n}" for n in sizes), *(f"x eager {n}" for n in sizes),
                             "max / mean deviation (mm)", "first call s"),
                            [[p["path"], f"{p['prepare_ms']:.3f}", *(f"{p['query_ms'][n]:.2f}" for n in sizes),
                              *(f"{p['speedup'][n]:.2f}" for n in sizes),
                              f"{1000 * p['max_deviation_m']:.1f} / {1000 * p['mean_deviation_m']:.2f}",
                              f"{p['first_call_s']:.1f}"] for p in payload["paths"]])
    return "\n".join(lines)
