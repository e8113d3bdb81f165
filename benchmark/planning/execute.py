"""One scene run in simulated time: plan, execute at 30 Hz, monitor ahead, replan; every
executed step scored against the exact ground truth on the true mesh.

At control step k the robot is at ``path[i]``. The monitor checks the next ``lookahead``
configurations of the path against the person frames shown at those steps (the scene's
motion is the script of what the person will do, as in the paper's demonstration); a
predicted clearance at or under ``margin`` triggers a replan from ``path[i]``, valid against
the frames shown now and at the end of the look-ahead. A replan that finds nothing sends the
robot back along the way it came (as far back as it has come, retreats undoing their steps), to
the latest configuration within 9 look-aheads that is clear in those frames, to plan again from
there; where there is none it evades, to the configuration within one look-ahead of joint steps
that the field finds furthest from the person. Neither move is replanned on the way. Simulated time does not advance while
planning; the wall time spent is reported. The robot's joint steps are at most ``max_step``
rad; it has reached the goal when it stands on the path's last configuration.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from baselines.base import SDFMethod
from baselines.mesh_gt import ExactGT
from benchmark.harness.runner import MethodFailure
from benchmark.planning.clearance import FieldClearance
from benchmark.planning.person import CONTROL_HZ
from benchmark.planning.planner import densify, plan
from benchmark.planning.robot import JOINT_LIMITS, SphereModel, flange_positions
from benchmark.planning.scene import Scene


@dataclass(frozen=True)
class PlanningConfig:
    """The protocol's constants: seconds, rad, metres."""

    planner: str = "rrtconnect"
    margin: float = 0.03
    lookahead: int = 10
    max_step: float = 0.012
    plan_time: float = 1.0
    replan_time: float = 1.0
    resolution: float = 0.05
    max_seconds: float = 40.0

    def to_dict(self) -> dict:
        return {**asdict(self), "control_hz": CONTROL_HZ}


@dataclass
class SceneOutcome:
    """What happened in one scene with one method (see :func:`run_scene`)."""

    status: str
    success: bool = False
    collision_steps: int = 0
    min_true_clearance: float = float("inf")
    steps: int = 0
    path_length_rad: float = 0.0
    flange_path_m: float = 0.0
    plan_s: float = 0.0
    replans: int = 0
    failed_replans: int = 0
    replan_s: list[float] = field(default_factory=list)
    usage: dict = field(default_factory=dict)
    error: str | None = None
    executed: np.ndarray | None = None

    def to_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k not in ("executed", "usage")}
        out["min_true_clearance"] = None if not np.isfinite(self.min_true_clearance) else self.min_true_clearance
        return {**out, **self.usage}


def run_scene(scene: Scene, method: SDFMethod, config: PlanningConfig = PlanningConfig(),
              spheres: SphereModel | None = None, truth: FieldClearance | None = None) -> SceneOutcome:
    """Run ``scene`` with the robot's collision checks through ``method``.

    Status: ``reached`` (at the goal; ``success`` if no executed step penetrated the body),
    ``timeout`` (not there after ``max_seconds``), ``no_initial_plan``, ``start_in_collision`` /
    ``goal_in_collision`` (by the ground truth: the scene has no safe solution), or
    ``method_error`` (the method raised; the message is kept).
    """
    spheres = spheres or SphereModel.covering()
    person = scene.person
    truth = truth or FieldClearance(ExactGT(), person, spheres, scene.base)
    if body_clearance(truth, scene.start, 0) <= 0:
        return SceneOutcome("start_in_collision")
    if body_clearance(truth, scene.goal, person.num_frames - 1) <= 0:
        return SceneOutcome("goal_in_collision")
    field_ = FieldClearance(method, person, spheres, scene.base)
    outcome = SceneOutcome("timeout")
    try:
        _execute(scene, field_, truth, config, outcome)
    except MethodFailure as exc:         # a method failing mid-plan is this scene's result; a harness error stops the run
        outcome.status, outcome.error = "method_error", str(exc)
    outcome.usage = field_.usage.to_dict()
    return outcome


def body_clearance(truth: FieldClearance, q: np.ndarray, frame: int) -> float:
    """The smallest true distance (metres) from configuration ``q`` ``(6,)``'s spheres to the body."""
    return float(truth.sphere_clearance(q[None], frame).min())


def retreat(trail: list[np.ndarray], valid, depth: int) -> int | None:
    """How many steps back along ``trail`` (the configurations that led here, the current one
    last) the latest one that ``valid`` accepts lies, looking at most ``depth`` back; None if none."""
    back = np.array(trail[::-1][1:depth + 1])
    if len(back) == 0:
        return None
    ok = np.flatnonzero(valid(back))
    return None if len(ok) == 0 else int(ok[0]) + 1


def evade(q: np.ndarray, clearance, radius: float, rng: np.random.Generator, count: int = 64) -> np.ndarray:
    """Of ``q`` and ``count`` configurations drawn within ``radius`` rad of it per joint, the one
    that ``clearance`` (batched) finds furthest from the person and the bench."""
    candidates = np.concatenate([q[None], q + rng.uniform(-radius, radius, (count, 6))])
    candidates = np.clip(candidates, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
    return candidates[int(np.argmax(clearance(candidates)))]


def _execute(scene: Scene, field_: FieldClearance, truth: FieldClearance, config: PlanningConfig,
             outcome: SceneOutcome) -> None:
    person, h = scene.person, config.lookahead

    def planner_for(frames):
        return lambda q: field_.clearance(q, frames) > config.margin

    result = plan(planner_for([person.frame_at(0), person.frame_at(h)]), scene.start, scene.goal,
                  config.planner, config.plan_time, config.resolution)
    outcome.plan_s = result.seconds
    if result.path is None:
        outcome.status = "no_initial_plan"
        return
    path, i, busy_until = densify(result.path, config.max_step), 0, -1
    rng = np.random.default_rng([scene.seed, scene.index])
    executed, trail, retreating = [scene.start], [scene.start], False
    for step in range(int(config.max_seconds * CONTROL_HZ)):
        at_end = i == len(path) - 1
        if at_end and np.allclose(path[i], scene.goal):
            outcome.status = "reached"
            break
        ahead = path[i + 1:i + 1 + h]
        frames = np.array([person.frame_at(step + 1 + j) for j in range(len(ahead))])
        if step >= busy_until and (at_end or (field_.clearance_along(ahead, frames) <= config.margin).any()):
            window = [person.frame_at(step), person.frame_at(step + h)]
            t = time.perf_counter()
            result = plan(planner_for(window), path[i], scene.goal, config.planner, config.replan_time, config.resolution)
            outcome.replans += 1
            outcome.replan_s.append(time.perf_counter() - t)
            retreating = False
            if result.path is not None:
                path, i = densify(result.path, config.max_step), 0
            else:
                outcome.failed_replans += 1
                clear = lambda q: field_.clearance(q, window)      # noqa: E731
                steps_back = retreat(trail, lambda q: clear(q) > config.margin, 9 * h)
                if steps_back is not None:
                    path, retreating = np.array(trail[::-1][:steps_back + 1]), True
                else:
                    path = densify(np.stack([path[i], evade(path[i], clear, h * config.max_step, rng)]), config.max_step)
                i, busy_until = 0, step + len(path) - 1        # no replanning until the move is done
        if i < len(path) - 1:
            i += 1
            if retreating:
                trail.pop()
            else:
                trail.append(path[i])
        executed.append(path[i])
        clearance = body_clearance(truth, path[i], person.frame_at(step + 1))
        outcome.min_true_clearance = min(outcome.min_true_clearance, float(clearance))
        outcome.collision_steps += int(clearance < 0)
        outcome.steps = step + 1
    q = np.array(executed)
    outcome.executed = q
    outcome.path_length_rad = float(np.abs(np.diff(q, axis=0)).sum())
    outcome.flange_path_m = float(np.linalg.norm(np.diff(flange_positions(q, scene.base), axis=0), axis=1).sum())
    outcome.success = outcome.status == "reached" and outcome.collision_steps == 0
