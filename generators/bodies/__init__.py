"""Body models: pose + shape -> closed posed mesh + the 32 keypoints (float32, metres, z up)."""

from generators.bodies.base import BodyBatch, BodyModel
from generators.errors import UserError

BODY_MODELS = ("anny",)


def load_body_model(name: str) -> BodyModel:
    """The body model registered under ``name``."""
    if name == "anny":
        from generators.bodies.anny_body import AnnyBody

        return AnnyBody()
    raise UserError(f"unknown body model {name!r}; choose one of: {', '.join(BODY_MODELS)}")


__all__ = ["BodyBatch", "BodyModel", "BODY_MODELS", "load_body_model"]
