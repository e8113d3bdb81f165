"""Joint-space planning with OMPL (PyPI ``ompl``, the ``robot`` extra): RRTConnect or RRT over
the IRB120's six joints, states and edges checked by a batched validity function.

``valid(q (N, 6)) -> (N,) bool`` is the only thing the planner knows of the world. An edge is
checked in one call on its states ``resolution`` rad apart (a :class:`MotionValidator`), so
a planner's edge costs one batched SDF query, not one per state. OMPL draws from its own
process-wide random generator: plans vary between runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from benchmark.planning.robot import JOINT_LIMITS
from core.errors import UserError

PLANNERS = ("rrtconnect", "rrt")
Validity = Callable[[np.ndarray], np.ndarray]


def _ompl():
    try:
        from ompl import base, geometric, util
    except ImportError:
        raise UserError("planning needs OMPL: pip install 'humansdf-bench[robot]' (PyPI package ompl)") from None
    util.setLogLevel(util.LogLevel.LOG_NONE)   # a failed plan is reported by its status
    return base, geometric


@dataclass(frozen=True)
class PlanResult:
    """``path (K, 6)`` rad from start to goal (None when none was found), wall ``seconds``
    spent planning and simplifying, and OMPL's ``status``."""

    path: np.ndarray | None
    seconds: float
    status: str


def interpolate(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """``(n, 6)`` configurations from ``a`` (excluded) to ``b`` (included), no joint moving more
    than ``step`` rad between two."""
    count = max(1, int(np.ceil(np.abs(b - a).max() / step)))
    return a + np.linspace(0.0, 1.0, count + 1)[1:, None] * (b - a)


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """The path through its waypoints with joint steps of at most ``step`` rad."""
    return np.concatenate([path[:1]] + [interpolate(a, b, step) for a, b in zip(path[:-1], path[1:])])


def plan(valid: Validity, start: np.ndarray, goal: np.ndarray, planner: str = "rrtconnect",
         time_limit: float = 1.0, resolution: float = 0.05, simplify: bool = True) -> PlanResult:
    """A collision-free path from ``start`` to ``goal`` within ``time_limit`` seconds (planning,
    then shortcutting and B-spline smoothing with what is left of it)."""
    ob, og = _ompl()
    t0 = time.perf_counter()
    ends = valid(np.stack([start, goal]))
    if not ends.all():           # OMPL would wait out the time limit for a valid goal
        return PlanResult(None, time.perf_counter() - t0, "invalid_start" if not ends[0] else "invalid_goal")
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for j, (lo, hi) in enumerate(JOINT_LIMITS):
        bounds.setLow(j, float(lo))
        bounds.setHigh(j, float(hi))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def as_array(state) -> np.ndarray:
        return np.array([state[j] for j in range(6)])

    def state_valid(state) -> bool:
        return bool(valid(as_array(state)[None])[0])

    class EdgeValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2, *rest):
            return bool(valid(interpolate(as_array(s1), as_array(s2), resolution)).all())

    si.setStateValidityChecker(state_valid)
    edges = EdgeValidator(si)
    si.setMotionValidator(edges)
    si.setup()
    setup = og.SimpleSetup(si)
    a, b = space.allocState(), space.allocState()
    for j in range(6):
        a[j], b[j] = float(start[j]), float(goal[j])
    setup.setStartAndGoalStates(a, b)
    chosen = {"rrtconnect": og.RRTConnect, "rrt": og.RRT}[planner](si)
    chosen.setRange(0.5)
    setup.setPlanner(chosen)
    status = setup.solve(time_limit)
    name = str(status).split(".")[-1].lower().replace(" ", "_")
    if not setup.haveExactSolutionPath():
        return PlanResult(None, time.perf_counter() - t0, name)
    def current() -> np.ndarray:
        solution = setup.getSolutionPath()
        return np.array([as_array(solution.getState(k)) for k in range(solution.getStateCount())])

    path = current()
    if simplify:
        setup.simplifySolution(max(0.05, time_limit - (time.perf_counter() - t0)))
        simplified = current()
        if valid(densify(simplified, resolution)).all():       # smoothing must not cut a corner
            path = simplified
    return PlanResult(path, time.perf_counter() - t0, name)
