"""Body models: pose + shape -> closed posed mesh + the 32 keypoints (float32, metres, z up)."""

from generators.bodies.base import BodyBatch, BodyModel
from generators.errors import UserError

BODY_MODELS = ("anny", "smplh")


def load_body_model(name: str, smplh_dir: str | None = None) -> BodyModel:
    """The body model registered under ``name`` (``smplh`` from the user's files in ``smplh_dir``)."""
    if name == "anny":
        from generators.bodies.anny_body import AnnyBody

        return AnnyBody()
    if name == "smplh":
        from generators.bodies.smplh_body import SMPLHBody

        return SMPLHBody(smplh_dir)
    raise UserError(f"unknown body model {name!r}; choose one of: {', '.join(BODY_MODELS)}")


__all__ = ["BodyBatch", "BodyModel", "BODY_MODELS", "load_body_model"]
