"""Motion sources: each yields :class:`MotionSequence` objects in the SMPL-H/AMASS convention."""

from generators.motion.base import MotionSequence
from generators.motion.procedural import MOTION_TYPES, procedural_sequence, procedural_sequences

__all__ = ["MotionSequence", "MOTION_TYPES", "procedural_sequence", "procedural_sequences"]
