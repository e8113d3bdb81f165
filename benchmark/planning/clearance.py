"""Robot-to-person clearance through any :class:`SDFMethod`, and to the workbench.

The clearance of a configuration is the smallest ``sdf(sphere centre) - sphere radius`` over
the robot's spheres (metres; negative: a sphere penetrates the body), also taken against the
bench top for the moving links. All spheres of all configurations checked against one person
frame go to the method in one batched call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from baselines.base import SDFMethod
from benchmark.harness.calls import call_method, checked
from benchmark.planning.person import PersonTrack
from benchmark.planning.robot import SphereModel

BENCH_HEIGHT = 0.90            # metres: the robot's base plate, a standing workbench
BENCH_HALF_SIZE = 0.30         # metres: the bench top is the square |x|, |y| <= this around the base


@dataclass
class FieldUsage:
    """What the checks cost: ``points`` queried in ``calls`` batched calls taking ``query_seconds``,
    and ``prepare_seconds`` preparing ``frames`` person frames."""

    points: int = 0
    calls: int = 0
    query_seconds: float = 0.0
    frames: int = 0
    prepare_seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"sdf_points": self.points, "sdf_calls": self.calls, "sdf_query_s": self.query_seconds,
                "sdf_frames_prepared": self.frames, "sdf_prepare_s": self.prepare_seconds}


class FieldClearance:
    """Clearances of robot configurations from the person as ``method`` sees them.

    Args:
        method: the distance field; its state per person frame is prepared once, on first use.
        person: the observed person.
        spheres: the robot's sphere model.
        base: ``(4, 4)`` world from robot base.
    """

    def __init__(self, method: SDFMethod, person: PersonTrack, spheres: SphereModel, base: np.ndarray) -> None:
        self.method, self.person, self.spheres, self.base = method, person, spheres, base
        self.usage = FieldUsage()
        self._states: dict[int, object] = {}
        self._moving = spheres.link >= 2

    def _state(self, frame: int):
        if frame not in self._states:
            t = time.perf_counter()
            obs = self.person.observation(frame, self.method.inputs)
            self._states[frame] = call_method("prepare", f"{frame} of the person", lambda: self.method.prepare(obs))
            self.usage.prepare_seconds += time.perf_counter() - t
            self.usage.frames += 1
        return self._states[frame]

    def sphere_clearance(self, q: np.ndarray, frame: int) -> np.ndarray:
        """``(N, S)`` person clearance of every sphere of configurations ``q`` ``(N, 6)`` at ``frame``."""
        centres = self.spheres.centres(q, self.base)
        state = self._state(frame)
        points = centres.reshape(-1, 3).astype(np.float32)
        points.setflags(write=False)
        t = time.perf_counter()
        sdf = call_method("query", f"{frame} of the person",
                          lambda: checked(self.method.query(state, points), len(points))).astype(np.float64)
        self.usage.query_seconds += time.perf_counter() - t
        self.usage.points += len(points)
        self.usage.calls += 1
        return sdf.reshape(centres.shape[:2]) - self.spheres.radius

    def clearance(self, q: np.ndarray, frames) -> np.ndarray:
        """``(N,)`` clearance of configurations ``q`` ``(N, 6)`` from the bench and from the person
        in each of ``frames`` (the worst of them)."""
        q = np.atleast_2d(q)
        out = self._bench(q)
        for frame in sorted(set(frames)):
            out = np.minimum(out, self.sphere_clearance(q, frame).min(axis=1))
        return out

    def clearance_along(self, q: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """``(N,)`` clearance of configuration ``q[i]`` from the bench and from the person in
        ``frames[i]``: a path against the frames the person will show as it runs."""
        q = np.atleast_2d(q)
        out = self._bench(q)
        for frame in np.unique(frames):
            rows = np.flatnonzero(frames == frame)
            out[rows] = np.minimum(out[rows], self.sphere_clearance(q[rows], int(frame)).min(axis=1))
        return out

    def _bench(self, q: np.ndarray) -> np.ndarray:
        return bench_clearance(self.spheres.centres(q, self.base)[:, self._moving], self.spheres.radius[self._moving])


def bench_clearance(centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``(N,)`` smallest height of spheres ``centres (N, S, 3)`` over the bench top (inf off the bench)."""
    over = (np.abs(centres[..., 0]) <= BENCH_HALF_SIZE) & (np.abs(centres[..., 1]) <= BENCH_HALF_SIZE)
    gap = np.where(over, centres[..., 2] - radius - BENCH_HEIGHT, np.inf)
    return gap.min(axis=1)
