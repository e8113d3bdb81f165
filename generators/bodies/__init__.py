"""Body models: pose + shape -> closed posed mesh + the 32 keypoints (float32, metres, z up)."""

from core.errors import UserError
from generators.bodies.anny_body import AnnyBody
from generators.bodies.base import BodyBatch, BodyModel
from generators.bodies.smplh_body import SMPLHBody

BODY_MODELS = ("anny", "smplh")


def load_body_model(name: str, smplh_dir: str | None = None) -> BodyModel:
    """The body model registered under ``name`` (``smplh`` from the user's files in ``smplh_dir``)."""
    if name == "anny":
        return AnnyBody()
    if name == "smplh":
        return SMPLHBody(smplh_dir)
    raise UserError(f"unknown body model {name!r}; choose one of: {', '.join(BODY_MODELS)}")


__all__ = ["BodyBatch", "BodyModel", "BODY_MODELS", "load_body_model"]
