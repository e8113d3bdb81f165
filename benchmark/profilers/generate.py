"""``bench generate``: generation throughput with 1 and 2 local workers and a Dask LocalCluster,
side by side in one run, the time per sample in each stage (where each sample's time goes),
samples per second per core, and the projected time of the paper's full CMU protocol. The same
config with the ``ideal`` observation alone runs beside them on the 2-worker executor, so
the cost of the camera profiles is a ratio measured in one run.

Each run generates the same config into a fresh folder and must give the same content hash.
Wall time includes starting the workers (loading Anny); the per-stage times are summed over
workers (CPU seconds), so ``core_s_per_sample`` is what one core spends on a sample.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from benchmark.harness.records import environment
from benchmark.profilers import BenchOptions
from benchmark.report import markdown_table
from generators.executors import Executor
from generators.pipeline import generate
from generators.plan import GenerateConfig

CMU_PROTOCOL_SAMPLES = 104_400           # ~10 frames x 5 shapes x 2,088 AMASS CMU sequences (the paper)
STAGES = ("body", "sampling", "ground_truth", "sensors", "writing")


def _run(config: GenerateConfig, executor: Executor) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        report = generate(config, Path(tmp), progress=False, executor=executor)
        wall = time.perf_counter() - start
        card = json.loads((report.path / "dataset.json").read_text())
    per_sample = {k: 1000 * report.stage_seconds[k] / report.samples for k in STAGES}
    core = sum(report.stage_seconds[k] for k in STAGES) / report.samples
    return {"executor": executor.describe(), "samples": report.samples, "wall_s": wall,
            "samples_per_s": report.samples / wall, "stage_ms_per_sample": per_sample,
            "stage_fraction": {k: v / sum(per_sample.values()) for k, v in per_sample.items()},
            "core_s_per_sample": core, "samples_per_core_s": 1.0 / core, "content_hash": card["content_hash"]}


def run_generate_bench(config: GenerateConfig, workers: int = 2, dask: bool = True) -> dict:
    """The runs side by side and the projection of the CMU protocol from the one-process run."""
    executors = [Executor(), Executor("local", workers)] + ([Executor("dask", workers)] if dask else [])
    runs = [_run(config, e) for e in executors]
    if len({r["content_hash"] for r in runs}) != 1:
        raise AssertionError(f"the executors wrote different datasets: {[r['content_hash'][:12] for r in runs]}")
    core = runs[0]["core_s_per_sample"]
    ideal = _run(replace(config, observations=("ideal",)), executors[1])
    observations = {"profiles": list(config.observations), "executor": executors[1].describe(),
                    "samples_per_s": runs[1]["samples_per_s"], "ideal_only_samples_per_s": ideal["samples_per_s"],
                    "rate_ratio": runs[1]["samples_per_s"] / ideal["samples_per_s"]}
    return {"config": config.to_dict(), "runs": runs, "ideal_only": ideal, "observations": observations,
            "cmu_protocol": {"samples": CMU_PROTOCOL_SAMPLES, "core_hours": CMU_PROTOCOL_SAMPLES * core / 3600,
                             "hours_on": {str(n): CMU_PROTOCOL_SAMPLES * core / 3600 / n for n in (1, 2, 16, 64)}}}


def run(options: BenchOptions, log=print) -> dict:
    """The executors side by side on a ``sequences`` x ``frames_per_sequence`` synthetic dataset."""
    config = GenerateConfig(sequences=options.sequences, frames_per_sequence=options.frames_per_sequence,
                            seed=options.seed)
    result = run_generate_bench(config, workers=options.workers, dask=options.dask)
    log(f"{'executor':<34} {'samples':>7} {'wall s':>7} {'samples/s':>9} {'per core':>8} {'core s/sample':>13}  "
        + " ".join(f"{k + ' ms':>16}" for k in STAGES))
    for r in result["runs"]:
        ms = r["stage_ms_per_sample"]
        log(f"{r['executor']:<34} {r['samples']:>7} {r['wall_s']:>7.1f} {r['samples_per_s']:>9.2f} "
            f"{r['samples_per_core_s']:>8.2f} {r['core_s_per_sample']:>13.3f}  " + " ".join(f"{ms[k]:>16.1f}" for k in ms))
    obs = result["observations"]
    log(f"observation profiles {','.join(obs['profiles'])}: {obs['samples_per_s']:.2f} samples/s against "
        f"{obs['ideal_only_samples_per_s']:.2f} with ideal alone ({obs['rate_ratio']:.2f}x the rate, {obs['executor']})")
    cmu = result["cmu_protocol"]
    log(f"full CMU protocol ({cmu['samples']:,} samples): {cmu['core_hours']:.1f} core-hours; "
        + ", ".join(f"{h:.2f} h on {n} cores" for n, h in cmu["hours_on"].items()))
    return {"bench": "generate", **result, "environment": environment()}


def markdown(payload: dict) -> str:
    """The executors side by side, the cost of the camera profiles and the projection of the
    CMU protocol, as Markdown."""
    lines = markdown_table(("executor", "samples", "wall s", "samples/s", "samples/s per core", "core s/sample",
                            *(f"{k} ms" for k in STAGES)),
                           [[r["executor"], str(r["samples"]), f"{r['wall_s']:.1f}", f"{r['samples_per_s']:.2f}",
                             f"{r['samples_per_core_s']:.2f}", f"{r['core_s_per_sample']:.3f}",
                             *(f"{r['stage_ms_per_sample'][k]:.1f}" for k in STAGES)]
                            for r in payload["runs"]])
    obs, cmu = payload["observations"], payload["cmu_protocol"]
    lines += ["", f"- Observation profiles {', '.join(obs['profiles'])}: {obs['samples_per_s']:.2f} samples/s against "
              f"{obs['ideal_only_samples_per_s']:.2f} with `ideal` alone ({obs['rate_ratio']:.2f}x the rate; "
              f"{obs['executor']}).",
              f"- The paper's CMU protocol ({cmu['samples']:,} samples): {cmu['core_hours']:.1f} core-hours; "
              + ", ".join(f"{h:.2f} h on {n} cores" for n, h in sorted(cmu["hours_on"].items(), key=lambda kv: int(kv[0])))
              + "."]
    return "\n".join(lines)
