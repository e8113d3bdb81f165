"""The person a planning scene holds: their frames as the truth and as the robot sees them, shown
in time at the robot's control rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.types import Mesh, Observation, cameras_at
from generators.sensors.profiles import PROFILES

CONTROL_HZ = 30.0


@dataclass(frozen=True)
class PersonTrack:
    """The observed person: ``F`` frames shown ``frame_period`` seconds each after ``delay``
    seconds of frame 0, the last frame held after. ``vertices (F, V, 3)``, ``keypoints
    (F, 32, 3)``, ``surface_points (F, 2048, 3)`` float32 metres, world; ``faces (Fc, 3)``:
    the truth, and what a method sees under ``ideal``. Under a camera ``profile``
    (:func:`benchmark.planning.sensing.observe_track`) a method sees ``observed_keypoints``
    (NaN where missing), ``keypoint_confidence (F, 32)``, ``observed_points (F, 2048, 3)`` and
    the cameras at ``camera_poses (F, C, 4, 4)``."""

    sequence_id: str
    vertices: np.ndarray
    keypoints: np.ndarray
    surface_points: np.ndarray
    faces: np.ndarray
    frame_period: float
    delay: float
    profile: str = "ideal"
    observed_keypoints: np.ndarray | None = None
    keypoint_confidence: np.ndarray | None = None
    observed_points: np.ndarray | None = None
    camera_poses: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return len(self.vertices)

    def frame_at(self, step: int) -> int:
        """The frame shown at control step ``step`` (zero-order hold)."""
        t = step / CONTROL_HZ - self.delay
        return int(np.clip(np.floor(t / self.frame_period), 0, self.num_frames - 1)) if t > 0 else 0

    def observation(self, frame: int, inputs: frozenset[str]) -> Observation:
        """Frame ``frame`` as a method that declares ``inputs`` sees it under :attr:`profile`."""
        mesh = Mesh(self.vertices[frame], self.faces)
        if self.observed_points is None:
            return Observation.for_inputs(inputs, keypoints=self.keypoints[frame],
                                          surface_points=self.surface_points[frame], mesh=mesh)
        cameras = cameras_at(self.camera_poses[frame], [model for _, model in PROFILES[self.profile].cameras])
        return Observation.for_inputs(inputs, keypoints=self.observed_keypoints[frame],
                                      surface_points=self.observed_points[frame], mesh=mesh,
                                      keypoint_confidence=self.keypoint_confidence[frame], cameras=cameras)
