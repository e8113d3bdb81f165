"""The open Anny body (NAVER, Apache-2.0 code, CC0 MakeHuman assets) behind :class:`BodyModel`.

* Topology ``anny-noeyes-notongue``: one watertight body (13,348 vertices). Its mouth and eye
  sockets are open pockets (they would count as outside); the faces listed in Anny's
  ``template_mesh_internal_cavities.pth`` are dropped and the 3 loops left are fan-filled
  (:mod:`generators.bodies.mesh_closing`).
* Motion in the SMPL-H convention is retargeted by world-orientation transfer
  (pose parameterization ``world-orient``): each mapped Anny bone gets the world
  orientation D_b = G_j C^T A_b R_b, where G_j is the SMPL-H joint's global rotation,
  C = R_x(+90 deg) maps SMPL's canonical axes to Anny's (no mirror), R_b is the bone's rest
  orientation and A_b, computed per shape, rotates Anny's A-pose rest chord of a limb onto
  the SMPL T-pose direction of that limb (legs down, arms sideways). Bones that are not
  limbs take their parent's A_b; unmapped bones (twist segments, metacarpals, eyes) follow
  their parent rigidly.
* Keypoints are posed bone heads (:data:`KEYPOINT_BONES`).
* Shape: Anny's 6 phenotypes in [0, 1]; see :meth:`AnnyBody.subject_shape` and
  :meth:`AnnyBody.shape_variants`.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import numpy as np
import torch

from generators.backends import init_warp
from generators.bodies import BODY_LICENCES
from generators.bodies.base import BodyBatch, BodyModel
from generators.bodies.mesh_closing import ClosedMesh, close_pockets
from generators.motion.skeleton import (JOINT_INDEX, KEYPOINT_JOINTS, NUM_JOINTS, SMPLH_JOINTS, align_directions,
                                        global_rotations)

TOPOLOGY = "anny-noeyes-notongue"
DEFAULT_CACHE = Path(__file__).resolve().parents[2] / ".cache" / "anny"

# SMPL-H joint -> the Anny bone whose posed head is the keypoint.
KEYPOINT_BONES: dict[str, str] = {
    "pelvis": "root", "left_hip": "upperleg01.L", "right_hip": "upperleg01.R",
    "spine1": "spine04", "left_knee": "lowerleg01.L", "right_knee": "lowerleg01.R",
    "spine2": "spine03", "left_ankle": "foot.L", "right_ankle": "foot.R",
    "spine3": "spine02", "left_foot": "toe3-1.L", "right_foot": "toe3-1.R",
    "neck": "neck01", "left_collar": "clavicle.L", "right_collar": "clavicle.R",
    "head": "head", "left_shoulder": "upperarm01.L", "right_shoulder": "upperarm01.R",
    "left_elbow": "lowerarm01.L", "right_elbow": "lowerarm01.R",
    "left_wrist": "wrist.L", "right_wrist": "wrist.R",
    "left_middle1": "finger3-1.L", "left_pinky1": "finger5-1.L", "left_ring1": "finger4-1.L",
    "left_thumb1": "finger1-1.L", "left_thumb3": "finger1-3.L",
    "right_middle1": "finger3-1.R", "right_pinky1": "finger5-1.R", "right_ring1": "finger4-1.R",
    "right_thumb1": "finger1-1.R", "right_thumb3": "finger1-3.R",
}

_FINGER_BONES = {"thumb": "finger1", "index": "finger2", "middle": "finger3", "ring": "finger4", "pinky": "finger5"}


def _retarget_table() -> dict[str, tuple[str, str | None, tuple[float, float, float] | None]]:
    """Anny bone -> (SMPL-H joint, end bone of the aligned chord or None, SMPL T-pose direction)."""
    table: dict[str, tuple[str, str | None, tuple[float, float, float] | None]] = {
        "root": ("pelvis", None, None),
        "spine05": ("spine1", None, None), "spine04": ("spine1", None, None),
        "spine03": ("spine2", None, None),
        "spine02": ("spine3", None, None), "spine01": ("spine3", None, None),
        "neck01": ("neck", None, None), "head": ("head", None, None),
    }
    for side, s, x in (("left", "L", 1.0), ("right", "R", -1.0)):
        table.update({
            f"upperleg01.{s}": (f"{side}_hip", f"lowerleg01.{s}", (0.0, -1.0, 0.0)),
            f"lowerleg01.{s}": (f"{side}_knee", f"foot.{s}", (0.0, -1.0, 0.0)),
            f"foot.{s}": (f"{side}_ankle", None, None),
            f"clavicle.{s}": (f"{side}_collar", None, None),
            f"upperarm01.{s}": (f"{side}_shoulder", f"lowerarm01.{s}", (x, 0.0, 0.0)),
            f"lowerarm01.{s}": (f"{side}_elbow", f"wrist.{s}", (x, 0.0, 0.0)),
            f"wrist.{s}": (f"{side}_wrist", f"finger3-1.{s}", (x, 0.0, 0.0)),
        })
        for toe in range(1, 6):
            table[f"toe{toe}-1.{s}"] = (f"{side}_foot", None, None)
        for finger, bone in _FINGER_BONES.items():
            for k in (1, 2, 3):
                table[f"{bone}-{k}.{s}"] = (f"{side}_{finger}{k}", None, None)
    return table


_C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # R_x(+90 deg)


class AnnyBody(BodyModel):
    """Anny as a :class:`BodyModel`. Shape vector: ``shape_labels`` phenotypes in [0, 1]."""

    name = "anny"
    licence = BODY_LICENCES["anny"]

    def __init__(self, cache_dir: str | os.PathLike | None = None) -> None:
        init_warp()
        with contextlib.redirect_stdout(sys.stderr):  # under --verbose, warp's lines stay off stdout
            import anny
            import anny.paths

            cache = Path(cache_dir or os.environ.get("ANNY_CACHE_DIR") or DEFAULT_CACHE)
            anny.paths.set_anny_cache_path(cache)
            self._anny_version = anny.__version__
            self.model = anny.Anny(topology=TOPOLOGY, pose_parameterization="world-orient").eval()
        self.shape_labels = tuple(self.model.phenotype_labels)
        labels = list(self.model.bone_labels)
        self._parents = list(self.model.bone_parents)
        self._keypoint_bones = np.array([labels.index(KEYPOINT_BONES[SMPLH_JOINTS[j]]) for j in KEYPOINT_JOINTS])
        table = _retarget_table()
        self._joint_of_bone = np.array([JOINT_INDEX[table[b][0]] if b in table else -1 for b in labels])
        self._chords = [
            (labels.index(b), labels.index(end), np.array(direction))
            for b, (_, end, direction) in table.items() if end is not None
        ]
        self.closing = self._closing()
        self.faces = self.closing.faces

    @property
    def version(self) -> str:
        return f"anny-{self._anny_version}/{TOPOLOGY}"

    def _closing(self) -> ClosedMesh:
        import anny.paths

        path = anny.paths.get_anny_root_dir() / "data" / "template_mesh_internal_cavities.pth"
        cavities = torch.load(path, weights_only=False)
        base_index = self.model.base_mesh_vertex_indices.cpu().numpy()
        in_cavity = np.zeros(int(base_index.max()) + 1, dtype=bool)
        cavity_vertices = np.asarray(cavities["vertex_indices"])
        in_cavity[cavity_vertices[cavity_vertices <= base_index.max()]] = True
        faces = self.model.get_triangular_faces().cpu().numpy()
        pocket = in_cavity[base_index][faces].all(axis=1)
        closed = close_pockets(faces, pocket, len(base_index))
        if len(closed.loops) != 3:
            raise RuntimeError(f"expected 3 pocket loops (mouth, eyes) in Anny {TOPOLOGY}, found {len(closed.loops)}")
        return closed

    # -- shape ---------------------------------------------------------------------------
    _PRIOR_MEAN = {"gender": 0.5, "age": 0.76, "muscle": 0.5, "weight": 0.5, "height": 0.5, "proportions": 0.5}
    _PRIOR_SD = {"gender": 0.29, "age": 0.08, "muscle": 0.15, "weight": 0.15, "height": 0.15, "proportions": 0.15}
    _BOUNDS = {"gender": (0.0, 1.0), "age": (0.62, 0.9), "muscle": (0.05, 0.95), "weight": (0.05, 0.95),
               "height": (0.05, 0.95), "proportions": (0.05, 0.95)}

    def _clip(self, shape: np.ndarray) -> np.ndarray:
        lo = np.array([self._BOUNDS[k][0] for k in self.shape_labels])
        hi = np.array([self._BOUNDS[k][1] for k in self.shape_labels])
        return np.clip(shape, lo, hi)

    def subject_shape(self, rng: np.random.Generator, motion=None) -> np.ndarray:
        """An adult: gender uniform in [0, 1] (0 male, 1 female), age uniform over adulthood
        (Anny age 0.62-0.9, about 20-70 years), the other phenotypes N(0.5, 0.15) clipped.
        ``motion`` is not used: SMPL-H betas do not transfer to Anny."""
        values = [rng.uniform(0, 1) if k == "gender" else rng.uniform(*self._BOUNDS["age"]) if k == "age"
                  else rng.normal(self._PRIOR_MEAN[k], self._PRIOR_SD[k]) for k in self.shape_labels]
        return self._clip(np.array(values))

    def shape_variants(self, shape: np.ndarray, rng: np.random.Generator, count: int = 5) -> np.ndarray:
        """The paper perturbs SMPL-H betas (prior N(0, 1)) by N(0, 0.2): 0.2 prior standard
        deviations. The analogue here: each phenotype + N(0, 0.2 * prior sd), clipped to the prior's range."""
        sd = np.array([self._PRIOR_SD[k] for k in self.shape_labels])
        noise = rng.normal(0.0, 1.0, size=(count - 1, len(sd))) * 0.2 * sd
        return np.concatenate([shape[None], self._clip(shape[None] + noise)])

    # -- pose ----------------------------------------------------------------------------
    def pose(self, poses: np.ndarray, trans: np.ndarray, shapes: np.ndarray,
             pelvis_height: np.ndarray | None = None) -> BodyBatch:
        """See :meth:`BodyModel.pose`; ``trans`` is scaled by this body's rest pelvis height (root
        above the lowest rest vertex) over the performer's ``pelvis_height`` where that is known."""
        if poses.shape[1:] != (NUM_JOINTS, 3) or trans.shape != (len(poses), 3) or shapes.shape != (len(poses), len(self.shape_labels)):
            raise ValueError(f"pose(): shapes {poses.shape}, {trans.shape}, {shapes.shape} do not match")
        m = self.model
        with torch.inference_mode():
            pheno = torch.as_tensor(shapes, dtype=m.dtype)
            zeros = pheno.new_zeros((len(pheno), 0))
            coeffs = m._get_phenotype_blendshape_coefficients(pheno, zeros, zeros)
            rest = m.get_rest_model(coeffs)
            rest_poses = rest["rest_bone_poses"].cpu().numpy()                    # (B, J, 4, 4)
            deltas = self._world_orientations(poses, rest_poses)                   # (B, J, 3, 3)
            scale = np.ones(len(poses))
            if pelvis_height is not None:
                own = rest_poses[:, 0, 2, 3] - rest["rest_vertices"][..., 2].min(dim=1).values.cpu().numpy()
                scale = np.where(np.isfinite(pelvis_height), own / pelvis_height, 1.0)
            root = rest_poses[:, 0, :3, 3] + trans * scale[:, None]
            pose_params = np.tile(np.eye(4), deltas.shape[:2] + (1, 1))
            pose_params[..., :3, :3] = deltas
            pose_params[:, 0, :3, 3] = root
            transforms, bone_poses = m.get_bone_transforms(
                torch.as_tensor(pose_params, dtype=m.dtype), rest["rest_bone_poses"], "world-orient")
            with contextlib.redirect_stdout(sys.stderr):  # warp reports its kernel loads on stdout
                verts = m.get_skinned_vertices(rest["rest_vertices"], transforms).cpu().numpy()
            heads = bone_poses[..., :3, 3].cpu().numpy()
        vertices = self.closing.apply(verts).astype(np.float32)
        return BodyBatch(vertices=vertices, keypoints=heads[:, self._keypoint_bones].astype(np.float32))

    def _world_orientations(self, poses: np.ndarray, rest_poses: np.ndarray) -> np.ndarray:
        """D_b for every bone, ``(B, J, 3, 3)``, as described in the module docstring."""
        rest_rot = rest_poses[..., :3, :3]
        heads = rest_poses[..., :3, 3]
        batch, bones = rest_rot.shape[:2]
        corrections = np.tile(np.eye(3), (batch, bones, 1, 1))
        aligned = np.zeros(bones, dtype=bool)
        for bone, end, direction in self._chords:
            target = np.broadcast_to(_C @ direction, (batch, 3))
            corrections[:, bone] = align_directions(heads[:, end] - heads[:, bone], target)
            aligned[bone] = True
        g = global_rotations(poses) @ _C.T                                        # (B, 52, 3, 3)
        delta = np.empty_like(rest_rot)
        for b, parent in enumerate(self._parents):
            j = self._joint_of_bone[b]
            if not aligned[b] and parent >= 0:
                corrections[:, b] = corrections[:, parent]
            if j >= 0:
                delta[:, b] = g[:, j] @ corrections[:, b]
            else:
                delta[:, b] = delta[:, parent]
        return delta @ rest_rot
