"""The body-model interface every generator stage relies on."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BodyBatch:
    """Posed bodies of one batch. World frame, z up, metres.

    Attributes:
        vertices: ``(B, V, 3)`` float32.
        keypoints: ``(B, 32, 3)`` float32, the paper's SMPL-H joint set
            (:data:`generators.motion.skeleton.KEYPOINT_JOINTS`).
    """

    vertices: np.ndarray
    keypoints: np.ndarray


class BodyModel(ABC):
    """A parametric body driven by SMPL-H-convention motion (:mod:`generators.motion.base`).

    ``faces`` ``(F, 3)`` int32 is one closed, consistently outward-oriented surface, the same
    for every pose and shape. Shapes are float64 vectors of ``shape_labels``.
    """

    name: str
    licence: str
    shape_labels: tuple[str, ...]
    faces: np.ndarray
    #: True when a sequence's own recorded shape is used (SMPL-H betas of AMASS): shapes are then
    #: drawn per sequence; otherwise one shape per subject.
    uses_motion_shape: bool = False

    @property
    @abstractmethod
    def version(self) -> str:
        """Version string of the model and its data (goes into the dataset card)."""

    @abstractmethod
    def subject_shape(self, rng: np.random.Generator, motion=None) -> np.ndarray:
        """A realistic adult shape ``(S,)`` drawn from ``rng``, or the one the subject's
        ``motion`` (:class:`~generators.motion.base.MotionSequence`) records, where the body
        model can use it (SMPL-H betas of AMASS)."""

    @abstractmethod
    def shape_variants(self, shape: np.ndarray, rng: np.random.Generator, count: int = 5) -> np.ndarray:
        """``(count, S)``: the subject's own shape first, then ``count - 1`` perturbations."""

    @abstractmethod
    def pose(self, poses: np.ndarray, trans: np.ndarray, shapes: np.ndarray,
             pelvis_height: np.ndarray | None = None) -> BodyBatch:
        """Pose a batch.

        Args:
            poses: ``(B, 52, 3)`` SMPL-H axis-angle (radians).
            trans: ``(B, 3)`` metres, world.
            shapes: ``(B, S)``.
            pelvis_height: ``(B,)`` metres, the performer's standing pelvis height above the floor
                (NaN: unknown); a body that does not take the performer's own shape scales
                ``trans`` by its pelvis height over this one.
        """
