"""``python cli.py plan``: methods side by side on the same seeded scenes, one record.

The record (``schemas/planning_result.schema.json``) holds the protocol, the environment, a
summary per method and every scene's outcome per method. Scenes whose start or goal the
ground truth finds in collision have no safe solution; they are listed and left out of the
rates.
"""

from __future__ import annotations

import dataclasses
import json
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from baselines.base import SDFMethod
from baselines.mesh_gt import ExactGT
from benchmark.formatting import number
from benchmark.harness.record_kinds import kind_named
from benchmark.harness.records import environment, method_block, write_checked
from benchmark.planning.clearance import BENCH_HEIGHT, FieldClearance
from benchmark.planning.execute import PlanningConfig, SceneOutcome, run_scene
from benchmark.planning.margins import Margin, MarginedMethod
from benchmark.planning.person import CONTROL_HZ
from benchmark.planning.robot import SphereModel
from benchmark.planning.scene import PERSON_MOTION, DatasetPeople, make_scene
from benchmark.planning.sensing import observe_track
from benchmark.report import markdown_table
from core.types import IDEAL
from generators.bodies import load_body_model
from runtime.safe_sdf import PRED_BANDS
from schemas import schema_errors

UNSOLVABLE = ("start_in_collision", "goal_in_collision")
RECORD_VERSION = kind_named('planning').version


def summarise(outcomes: list[SceneOutcome]) -> dict:
    """Rates and means over the scenes that have a safe solution."""
    solvable = [o for o in outcomes if o.status not in UNSOLVABLE]
    reached = [o for o in solvable if o.status == "reached"]
    replans = [t for o in solvable for t in o.replan_s]
    clearances = [o.min_true_clearance for o in solvable if np.isfinite(o.min_true_clearance)]

    def mean(values) -> float | None:
        return float(np.mean(values)) if len(values) else None

    return {
        "scenes": len(solvable),
        "success_rate": len([o for o in solvable if o.success]) / len(solvable) if solvable else None,
        "reached": len(reached),
        "collision_scenes": sum(o.collision_steps > 0 for o in solvable),
        "collision_steps": sum(o.collision_steps for o in solvable),
        "statuses": {s: sum(o.status == s for o in solvable) for s in sorted({o.status for o in solvable})},
        "min_true_clearance_m": min(clearances) if clearances else None,
        "median_min_true_clearance_m": float(np.median(clearances)) if clearances else None,
        "path_length_rad": mean([o.path_length_rad for o in reached]),
        "flange_path_m": mean([o.flange_path_m for o in reached]),
        "time_to_goal_s": mean([o.steps / CONTROL_HZ for o in reached]),
        "plan_s": mean([o.plan_s for o in solvable]),
        "replans": sum(o.replans for o in solvable),
        "failed_replans": sum(o.failed_replans for o in solvable),
        "replan_s": mean(replans),
        "replan_max_s": max(replans) if replans else None,
        "sdf_points": sum(o.usage.get("sdf_points", 0) for o in solvable),
        "sdf_query_s": sum(o.usage.get("sdf_query_s", 0.0) for o in solvable),
        "sdf_prepare_s": sum(o.usage.get("sdf_prepare_s", 0.0) for o in solvable),
    }


def run_planning(built: list[SDFMethod], scenes: int, seed: int, config: PlanningConfig = PlanningConfig(),
                 log: Callable[[str], None] | None = None,
                 keep: Callable[[object, str, SceneOutcome], None] | None = None,
                 people: DatasetPeople | None = None, observation: str = IDEAL,
                 margins: dict[str, Margin] | None = None) -> dict:
    """Every method of ``built`` (in this process) on scenes ``0..scenes-1`` of the family
    ``seed`` (people from a dataset's sequences, or the procedural motion), the person seen
    through ``observation``; the record. ``margins`` gives a method another margin than
    ``config.margin`` (a calibrated one). ``keep(scene, method, outcome)`` sees each outcome (to draw one)."""
    margins = {m.name: (margins or {}).get(m.name, Margin("fixed", config.margin)) for m in built}
    methods = [MarginedMethod(m, margins[m.name]) if margins[m.name].kind == "calibrated" else m for m in built]
    configs = {m.name: dataclasses.replace(config, margin=margins[m.name].threshold) for m in methods}
    body = load_body_model("anny")
    if people:
        card = json.loads((people.root / "dataset.json").read_text())
        person = f"dataset {card['name']} {card['version']} {people.split} ({card['content_hash'][:12]})"
    else:
        person = f"procedural {PERSON_MOTION} on Anny"
    spheres = SphereModel.covering()
    per_scene, outcomes = [], {m.name: [] for m in methods}
    t0 = time.perf_counter()
    for index in range(scenes):
        scene = make_scene(body, seed, index, people)
        scene = dataclasses.replace(scene, person=observe_track(scene.person, observation, seed, index, scene.base))
        truth = FieldClearance(ExactGT(), scene.person, spheres, scene.base)
        row = {"index": index, "sequence_id": scene.person.sequence_id, "start": scene.start.tolist(),
               "goal": scene.goal.tolist(), "person_delay_s": scene.person.delay, "results": {}}
        for method in methods:
            outcome = run_scene(scene, method, configs[method.name], spheres, truth)
            outcomes[method.name].append(outcome)
            row["results"][method.name] = outcome.to_dict()
            if keep:
                keep(scene, method.name, outcome)
        per_scene.append(row)
        if log:
            log(f"scene {index + 1}/{scenes} ({time.perf_counter() - t0:.0f} s): " + ", ".join(
                f"{n} {r['status']}{'' if r['success'] else ' (unsafe)' if r['collision_steps'] else ''}"
                for n, r in row["results"].items()))
    record = {
        "record_version": RECORD_VERSION,
        "kind": "planning",
        "isolation": {"mode": "none"},
        "protocol": {**config.to_dict(), "scenes": scenes, "seed": seed, "robot": "ABB IRB120",
                     "robot_spheres": len(spheres.radius), "bench_height_m": BENCH_HEIGHT,
                     "person": person, "body_model": body.version, "observation": observation,
                     **({"margin": "calibrated"} if any(m.kind == "calibrated" for m in margins.values()) else {})},
        "methods": {m.name: {"method": method_block(m), "margin": margins[m.name].to_dict(),
                             "summary": summarise(outcomes[m.name])} for m in methods},
        "scenes": per_scene,
        "seconds": time.perf_counter() - t0,
        "environment": environment(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    return json.loads(json.dumps(record))


def validation_errors(record: dict) -> list[str]:
    """Where ``record`` breaks ``schemas/planning_result.schema.json`` (empty when it is valid)."""
    return schema_errors("planning_result", record)


def write_record(path: Path, record: dict) -> None:
    write_checked(path, record, "planning_result")


PLANNING_COLUMNS = ("method", "margin", "success", "collisions (scenes / steps)", "min clearance (m)",
                    "median min clearance (m)", "path (rad)", "flange path (m)", "time to goal (s)", "plan (s)",
                    "replans (failed)", "replan mean / max (s)", "SDF points", "SDF query (s)")


def margin_label(margin: dict | None, fixed) -> str:
    """``3.0 cm`` for a fixed margin, ``global 2.1 cm @ 1%`` (or the variant) for a calibrated one."""
    if not margin or margin["kind"] == "fixed":
        value = margin["value_m"] if margin else fixed
        return f"{100 * value:.1f} cm"
    alpha = f"{100 * margin['alpha']:g}%"
    if margin["variant"] == "global":
        return f"global {100 * margin['value_m']:.1f} cm @ {alpha}"
    if margin["variant"] == "per_band":
        bands = margin["fitted"]["per_band"]
        return f"per band {'/'.join(f'{100 * bands[name]:.1f}' for name, _, _ in PRED_BANDS)} cm @ {alpha}"
    return f"{margin['fitted']['normalised']:.2f} x spread @ {alpha}"


def planning_rows(record: dict) -> list[list[str]]:
    """One row of :data:`PLANNING_COLUMNS` per method of a planning record."""
    def f(value, digits=3):
        return number(value, f".{digits}f")

    rows = []
    for name, entry in record["methods"].items():
        s = entry["summary"]
        rate = None if s["success_rate"] is None else 100 * s["success_rate"]
        rows.append([name, margin_label(entry.get("margin"), record["protocol"]["margin"]), f"{f(rate, 0)}%", f"{s['collision_scenes']} / {s['collision_steps']}",
                     f(s["min_true_clearance_m"]), f(s["median_min_true_clearance_m"]), f(s["path_length_rad"], 2),
                     f(s["flange_path_m"], 2), f(s["time_to_goal_s"], 1), f(s["plan_s"], 2),
                     f"{s['replans']} ({s['failed_replans']})", f"{f(s['replan_s'], 2)} / {f(s['replan_max_s'], 2)}",
                     f"{s['sdf_points']:,}", f(s["sdf_query_s"], 1)])
    return rows


def planning_table(record: dict) -> str:
    """The summaries as a markdown table, one row per method."""
    return "\n".join(markdown_table(PLANNING_COLUMNS, planning_rows(record)))
