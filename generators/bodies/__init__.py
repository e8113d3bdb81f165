"""Body models: pose + shape -> closed posed mesh + the 32 keypoints (float32, metres, z up).

Each model is named by its class (``module:Class``) and imported when it is built, as the
method registry does (:mod:`baselines.registry`): the models need torch, and naming them
needs nothing.
"""

import importlib

from core.errors import UserError
from generators.bodies.base import BodyBatch, BodyModel

BODY_CLASSES = {"anny": "generators.bodies.anny_body:AnnyBody", "smplh": "generators.bodies.smplh_body:SMPLHBody"}
BODY_MODELS = tuple(BODY_CLASSES)
BODY_LICENCES = {"anny": "Anny: Apache-2.0 (code), CC0 (MakeHuman assets)",
                 "smplh": "SMPL-H (MPI non-commercial licence; the user's own copy, never redistributed)"}
"""What a dataset card states of each model's licence (each class's ``licence``)."""


def load_body_model(name: str, smplh_dir: str | None = None) -> BodyModel:
    """The body model registered under ``name`` (``smplh`` from the user's files in ``smplh_dir``)."""
    if name not in BODY_CLASSES:
        raise UserError(f"unknown body model {name!r}; choose one of: {', '.join(BODY_MODELS)}")
    module, cls = BODY_CLASSES[name].split(":")
    model = getattr(importlib.import_module(module), cls)
    return model(smplh_dir) if name == "smplh" else model()


__all__ = ["BodyBatch", "BodyModel", "BODY_LICENCES", "BODY_MODELS", "load_body_model"]
