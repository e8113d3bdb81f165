"""What a method sees of a frame, and the codes every file of the suite shares (world frame,
metres, z up, floor at z = 0; ``docs/ARCHITECTURE.md``, contracts).

The dataclasses here are the whole of a method's view (:class:`Observation`): the harness
builds them, a method reads them, and nothing else crosses that line.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

IDEAL = "ideal"                              # the observation profile of exact inputs (docs/SENSORS.md)
NEAR, MID, UNIFORM = 0, 1, 2                 # the query strata, as stored in ``query_stratum``
STRATUM_NAMES = ("near", "mid", "uniform")


@dataclass(frozen=True)
class CameraModel:
    """A pinhole depth camera (no lens distortion: the depth pipeline undistorts).

    ``width x height`` pixels, focal lengths ``fx, fy`` and principal point ``cx, cy`` in pixels,
    valid range ``z_min..z_max`` metres along the optical axis. ``kind`` is ``"tof"`` (one ray
    origin) or ``"stereo"`` (a point must be seen from both origins, ``baseline`` metres apart
    along the camera's x axis).
    """

    name: str
    kind: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    z_min: float
    z_max: float
    baseline: float = 0.0

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraModel":
        """The model a dataset card describes (other keys, such as the camera's rig role, ignored)."""
        return cls(**{f.name: d[f.name] for f in fields(cls)})


INPUTS = frozenset({"keypoints", "surface_points", "cameras", "mesh"})


@dataclass(frozen=True)
class Mesh:
    """A closed, outward-oriented triangle mesh: ``vertices (V, 3)`` float32 metres, ``faces (F, 3)`` int."""

    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class Camera:
    """A depth camera that took part in an observation: ``pose (4, 4)`` world-from-camera
    (OpenCV axes: x right, y down, z along the optical axis) and ``model``, its pinhole
    intrinsics in pixels and range in metres (:class:`CameraModel`).
    Every point on the ray from the camera centre to a measured point is outside the body
    (free space)."""

    pose: np.ndarray
    model: CameraModel


@dataclass(frozen=True)
class Observation:
    """What one frame offers under an observation profile (``docs/SENSORS.md``), world frame, metres, z up.

    ``keypoints (32, 3)`` float32 (the SMPL-H joints listed in ``docs/ARCHITECTURE.md``; under
    a camera profile, estimated, and NaN where the estimator gives none), ``keypoint_confidence
    (32,)`` float32 (1 seen, 0.3 occluded, 0 missing; given with the keypoints),
    ``surface_points (2048, 3)`` float32 (no normals: a depth sensor gives none; under
    ``ideal`` area-weighted over the whole surface, under a camera profile drawn from the
    valid pixels, noise, flying points and all), ``cameras`` the cameras that measured them
    (none under ``ideal``). An input the method did not declare is ``None``; ``mesh`` is
    privileged (oracle track only). The arrays are read-only views (:meth:`for_inputs`).
    """

    keypoints: np.ndarray | None = None
    surface_points: np.ndarray | None = None
    mesh: Mesh | None = None
    keypoint_confidence: np.ndarray | None = None
    cameras: tuple[Camera, ...] | None = None

    @classmethod
    def for_inputs(cls, inputs: frozenset[str], keypoints: np.ndarray | None = None,
                   surface_points: np.ndarray | None = None, mesh: Mesh | None = None,
                   keypoint_confidence: np.ndarray | None = None,
                   cameras: tuple[Camera, ...] = ()) -> "Observation":
        """What a method that declares ``inputs`` may see of a frame: the others are ``None``, and
        the given ones read-only views, so a method cannot change what the harness holds."""
        if keypoint_confidence is None and keypoints is not None:
            keypoint_confidence = np.ones(len(keypoints), np.float32)
        return cls(keypoints=read_only(keypoints) if "keypoints" in inputs else None,
                   surface_points=read_only(surface_points) if "surface_points" in inputs else None,
                   mesh=Mesh(read_only(mesh.vertices), read_only(mesh.faces)) if "mesh" in inputs and mesh else None,
                   keypoint_confidence=read_only(keypoint_confidence) if "keypoints" in inputs else None,
                   cameras=tuple(Camera(read_only(c.pose), c.model) for c in cameras) if "cameras" in inputs else None)


def read_only(array: np.ndarray | None) -> np.ndarray | None:
    """A read-only view of ``array`` (the array itself stays writable to its owner)."""
    if array is None:
        return None
    view = np.asarray(array).view()
    view.setflags(write=False)
    return view


def cameras_at(poses: np.ndarray, models) -> tuple[Camera, ...]:
    """The cameras of one frame: ``poses (C, 4, 4)`` world-from-camera (any float dtype; kept
    as read-only float64 copies) paired in order with their ``models`` (:class:`CameraModel`)."""
    return tuple(Camera(read_only(np.array(pose, np.float64)), model) for pose, model in zip(poses, models))
