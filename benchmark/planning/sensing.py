"""The robot's view of the person: a planning scene's frames observed through an observation
profile (``docs/SENSORS.md``), as a depth camera in the cell would see them.

The rig is the one the datasets use (:mod:`generators.sensors.rig`), drawn from the scene's seed,
with its robot base put where the scene's robot stands: camera A 1 m behind that base at 2 m,
aimed at the torso; camera B to the side. The draws (depth noise, dropouts, keypoint errors,
temporally correlated across the frames) are keyed by the scene, so every method of a run sees
the same measurements. The robot arm itself does not occlude the cameras (a simplification).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from benchmark.planning.person import CONTROL_HZ, PersonTrack
from core.errors import UserError
from core.types import IDEAL
from generators.sensors.observe import SampleKey, observe
from generators.sensors.profiles import PROFILES
from generators.sensors.rig import PELVIS, facing, rig_draw


def scene_rig(seed: int, index: int, keypoints: np.ndarray, base: np.ndarray):
    """The rig of scene ``index`` of family ``seed`` with its robot base at ``base (4, 4)``'s
    position (on the floor), from the first frame's ``keypoints (32, 3)``."""
    pelvis = np.asarray(keypoints[PELVIS], np.float64)
    toward = np.array([base[0, 3] - pelvis[0], base[1, 3] - pelvis[1], 0.0])
    ahead = facing(keypoints)
    bearing = math.atan2(ahead[0] * toward[1] - ahead[1] * toward[0], ahead[0] * toward[0] + ahead[1] * toward[1])
    return dataclasses.replace(rig_draw(seed, f"plan-scene-{index}"), base_distance=float(np.linalg.norm(toward)),
                               bearing=bearing)


def observe_track(person: PersonTrack, profile: str, seed: int, index: int, base: np.ndarray) -> PersonTrack:
    """``person`` as profile ``profile`` sees it (``ideal``: as it is)."""
    if profile == IDEAL:
        return person
    if profile not in PROFILES:
        raise UserError(f"unknown observation profile {profile!r}; choose one of: {', '.join(PROFILES)}")
    draw = scene_rig(seed, index, person.keypoints[0], base)
    fps = 1.0 / person.frame_period if person.frame_period > 0 else CONTROL_HZ
    views = []
    for f in range(person.num_frames):
        key = SampleKey(seed, f"plan-scene-{index}", 0, f, fps, f"plan-{seed}-{index}-{f}")
        try:
            views.append(observe((profile,), person.vertices[f], person.faces, person.keypoints[f], key, draw=draw)[profile])
        except ValueError as exc:
            raise UserError(f"scene {index}: {exc}") from None
    return dataclasses.replace(person, profile=profile,
                               observed_keypoints=np.stack([v["keypoints"] for v in views]),
                               keypoint_confidence=np.stack([v["keypoint_confidence"] for v in views]),
                               observed_points=np.stack([v["surface_points"] for v in views]),
                               camera_poses=np.stack([v["camera_poses"] for v in views]))
