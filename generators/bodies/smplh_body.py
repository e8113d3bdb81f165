"""SMPL-H (the paper's body) through smplx, from the user's own licensed model files.

``--smplh-dir`` (or ``HSDF_SMPLH_DIR``) holds either the AMASS "extended SMPL+H" layout
``{male,female,neutral}/model.npz`` or the MANO site's ``SMPLH_{MALE,FEMALE}.pkl``. Nothing
is downloaded or copied; no model data is written anywhere but the posed meshes.

* All 16 betas act (smplx caps SMPL-H at 10 unless the class allows 16); hand poses are the
  full 45-D axis-angle of AMASS (``use_pca=False``, flat hand mean); ``trans`` applied.
* Shape vector: ``(gender, beta0..beta15)``, gender 0 male, 1 female, 0.5 neutral; the
  batch is posed per gender with that gender's model. A subject's shape is its AMASS
  sequence's betas and gender; the 4 variants add N(0, 0.2) to every beta, clipped to
  [-3, 3] (our reading of the paper's "N(0, 0.2) perturbations").
* Keypoints: the paper's 32 SMPL-H joint indices of the posed joints.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import torch

from core.errors import UserError
from generators.bodies import BODY_LICENCES
from generators.bodies.base import BodyBatch, BodyModel
from generators.motion.skeleton import KEYPOINT_JOINTS, NUM_JOINTS

GENDERS = {"male": 0.0, "female": 1.0, "neutral": 0.5}
BETAS = 16


def model_files(model_dir: Path) -> dict[str, Path]:
    """gender -> model file found in ``model_dir`` (npz layout first, then the MANO pkl names)."""
    root = Path(model_dir)
    if not root.is_dir():
        raise UserError(f"--smplh-dir {root} is not a directory; point it at your SMPL-H files "
                        "({male,female,neutral}/model.npz or SMPLH_{MALE,FEMALE}.pkl)")
    found = {}
    for gender in GENDERS:
        for candidate in (root / gender / "model.npz", root / f"SMPLH_{gender.upper()}.pkl"):
            if candidate.is_file():
                found[gender] = candidate
                break
    if not found:
        raise UserError(f"{root} holds no SMPL-H model ({{male,female,neutral}}/model.npz or SMPLH_{{MALE,FEMALE}}.pkl)")
    return found


def _load(path: Path) -> dict:
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise UserError(f"{path}: unreadable SMPL-H model ({exc})") from None
    else:
        try:
            with open(path, "rb") as f:
                data = dict(pickle.load(f, encoding="latin1"))
        except ModuleNotFoundError as exc:
            raise UserError(f"{path} needs the {exc.name} package to unpickle; use the AMASS extended SMPL+H "
                            "npz files instead ({male,female,neutral}/model.npz)") from None
        except (OSError, pickle.UnpicklingError, EOFError) as exc:
            raise UserError(f"{path}: unreadable SMPL-H model ({exc})") from None
        data = {k: np.asarray(v) for k, v in data.items()}
    needed = {"v_template", "f", "shapedirs", "posedirs", "J_regressor", "kintree_table", "weights"}
    missing = sorted(needed - set(data))
    if missing:
        raise UserError(f"{path} is not an SMPL-H model: it lacks {', '.join(missing)}")
    if data["J_regressor"].shape[0] != NUM_JOINTS or data["shapedirs"].shape[-1] < BETAS:
        raise UserError(f"{path}: {data['J_regressor'].shape[0]} joints and {data['shapedirs'].shape[-1]} betas; "
                        f"an SMPL-H model has {NUM_JOINTS} joints and {BETAS} betas")
    if hasattr(data["J_regressor"], "toarray"):
        data["J_regressor"] = data["J_regressor"].toarray()
    zeros = np.zeros((45, 45))
    data.setdefault("hands_componentsl", zeros)        # smplx needs these even with use_pca=False
    data.setdefault("hands_componentsr", zeros)
    data.setdefault("hands_meanl", np.zeros(45))
    data.setdefault("hands_meanr", np.zeros(45))
    return data


class _KinematicJoints(torch.nn.Module):
    """Replaces smplx's selector of extra joints at fixed vertices of the real mesh: only the
    52 kinematic joints are used, and a model need not have SMPL's vertex numbering."""

    def forward(self, vertices: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        return joints


class SMPLHBody(BodyModel):
    """SMPL-H as a :class:`BodyModel`."""

    name = "smplh"
    licence = BODY_LICENCES["smplh"]
    uses_motion_shape = True

    def __init__(self, model_dir: str | os.PathLike | None = None) -> None:
        import smplx
        from smplx.utils import Struct

        directory = model_dir or os.environ.get("HSDF_SMPLH_DIR")
        if not directory:
            raise UserError("--body smplh needs your SMPL-H model files: pass --smplh-dir DIR (or set HSDF_SMPLH_DIR)")

        class SMPLH16(smplx.SMPLH):
            SHAPE_SPACE_DIM = BETAS

        self.files = model_files(Path(directory))
        self.models = {}
        for gender, path in self.files.items():
            self.models[gender] = SMPLH16(model_path=str(path), data_struct=Struct(**_load(path)), gender=gender,
                                          num_betas=BETAS, use_pca=False, flat_hand_mean=True, ext=path.suffix[1:],
                                          dtype=torch.float64).eval()
            self.models[gender].vertex_joint_selector = _KinematicJoints()
        faces = {g: np.asarray(m.faces, np.int32) for g, m in self.models.items()}
        first = next(iter(faces.values()))
        if any(f.shape != first.shape or (f != first).any() for f in faces.values()):
            raise UserError(f"the SMPL-H models in {directory} do not share one topology")
        self.faces = first
        self.shape_labels = ("gender",) + tuple(f"beta{i}" for i in range(BETAS))

    @property
    def version(self) -> str:
        return "smplh/" + "+".join(sorted(self.files))

    def _gender(self, code: float) -> str:
        name = min(GENDERS, key=lambda g: abs(GENDERS[g] - code))
        if name not in self.models:
            raise UserError(f"a {name} SMPL-H model is needed but {', '.join(sorted(self.files))} "
                            f"{'is' if len(self.files) == 1 else 'are'} all that was found")
        return name

    def subject_shape(self, rng: np.random.Generator, motion=None) -> np.ndarray:
        """The sequence's own betas and gender (AMASS); betas N(0, 1) clipped to [-3, 3] and the
        neutral model (or the first one found) for motion that records none. A gender whose
        model is missing is an error, found when the dataset is planned, before any shard."""
        gender = getattr(motion, "gender", None)
        if gender in GENDERS and gender not in self.models:
            raise UserError(f"{getattr(motion, 'sequence_id', 'a sequence')} is {gender} but the SMPL-H files found are "
                            f"{', '.join(sorted(self.files))}; add the {gender} model to --smplh-dir")
        if gender not in GENDERS:
            gender = "neutral" if "neutral" in self.models else next(iter(self.models))
        betas = getattr(motion, "betas", None)
        betas = np.clip(rng.normal(size=BETAS), -3, 3) if betas is None else np.resize(np.asarray(betas, float), BETAS)
        return np.concatenate([[GENDERS[gender]], betas])

    def shape_variants(self, shape: np.ndarray, rng: np.random.Generator, count: int = 5) -> np.ndarray:
        noise = rng.normal(0.0, 0.2, size=(count - 1, BETAS))
        variants = np.concatenate([shape[None, 1:], np.clip(shape[None, 1:] + noise, -3, 3)])
        return np.concatenate([np.full((count, 1), shape[0]), variants], axis=1)

    def pose(self, poses: np.ndarray, trans: np.ndarray, shapes: np.ndarray,
             pelvis_height: np.ndarray | None = None) -> BodyBatch:
        """``pelvis_height`` is not used: the body takes the performer's own shape and ``trans``."""
        if poses.shape[1:] != (NUM_JOINTS, 3) or trans.shape != (len(poses), 3) or shapes.shape != (len(poses), 1 + BETAS):
            raise ValueError(f"pose(): shapes {poses.shape}, {trans.shape}, {shapes.shape} do not match")
        vertices = np.empty((len(poses), len(self.models[next(iter(self.models))].v_template), 3))
        joints = np.empty((len(poses), NUM_JOINTS, 3))
        genders = np.array([self._gender(c) for c in shapes[:, 0]])
        for gender in set(genders):
            rows = np.flatnonzero(genders == gender)
            p = torch.as_tensor(poses[rows].reshape(len(rows), -1), dtype=torch.float64)
            with torch.inference_mode():
                out = self.models[gender](global_orient=p[:, :3], body_pose=p[:, 3:66], left_hand_pose=p[:, 66:111],
                                          right_hand_pose=p[:, 111:156],
                                          betas=torch.as_tensor(shapes[rows, 1:], dtype=torch.float64),
                                          transl=torch.as_tensor(trans[rows], dtype=torch.float64))
            vertices[rows] = out.vertices.numpy()
            joints[rows] = out.joints[:, :NUM_JOINTS].numpy()
        return BodyBatch(vertices=vertices.astype(np.float32), keypoints=joints[:, KEYPOINT_JOINTS].astype(np.float32))
