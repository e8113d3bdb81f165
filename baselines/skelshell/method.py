"""``skelshell`` (ours): a keypoint capsule prior, the nearest observed surface points and the
cameras' free space, blended and corrected per query by a small trained network (sensor track).

``prepare`` builds the frame's capsules, body frame, KD-tree and depth maps
(:func:`baselines.skelshell.features.frame_state`) and multiplies the per-capsule features into
the network's first layer once; ``query`` computes each point's features and runs the folded
network (:class:`baselines.skelshell.model.FoldedNet`: its matrix products in torch, the rest in
numpy). One checkpoint per observation
profile: the registry's ``skelshell`` is trained on ``ideal``, ``skelshell-tof1`` on ``tof-1``,
``skelshell-tof2`` on ``tof-2``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baselines.base import SDFMethod
from baselines.skelshell.features import capsule_table, frame_state, query_features, single_threaded_kdtree
from baselines.skelshell.model import FoldedNet, parameter_count
from baselines.skelshell.train import INPUTS, load_checkpoint, model_from_checkpoint
from baselines.training import resolve_checkpoint
from core.types import Observation

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
CHUNK = 4096            # queries per block in query()
SPREAD = (0.01, 0.3, 0.02)   # (choice) the spread's floor (m), per metre to the nearest point, per unit prior weight


class SkelShell(SDFMethod):
    """SkelShell from a checkpoint (``--param checkpoint=PATH`` or a shipped name)."""

    name = "skelshell"
    kernels = ("baselines.camera_kernels", "baselines.skelshell.kernels")
    inputs = INPUTS

    def __init__(self, checkpoint: str = "skelshell-ideal.pt", device: str = "cpu") -> None:
        super().__init__(device)
        self.checkpoint = checkpoint
        ckpt = load_checkpoint(resolve_checkpoint(checkpoint, WEIGHTS_DIR, "SkelShell"))
        model = model_from_checkpoint(ckpt)
        self.neighbours, self._memory_inputs = model.config.neighbours, model.config.memory_features
        if self._memory_inputs and type(self) is SkelShell:
            raise ValueError(f"checkpoint {checkpoint} is a temporal SkelShell's (it reads remembered points): "
                             "run it as skelshell-temporal")
        self._net, self._parameters, self._training_data = FoldedNet(model), parameter_count(model), ckpt["dataset"]
        single_threaded_kdtree()

    def parameter_count(self) -> int:
        return self._parameters

    def training_data(self) -> dict:
        """The checkpoint's training split and the observation profile it trained on."""
        return self._training_data

    def prepare(self, obs: Observation):
        state = frame_state(obs)
        return state, self._net.frame_bias(capsule_table(state))

    def query(self, state, points: np.ndarray) -> np.ndarray:
        """Blocks of :data:`CHUNK` points: each block's per-query arrays stay in the CPU's caches
        (measured: 20K queries in 46 ms instead of 108 ms; the same values)."""
        bias = state[1]
        return np.concatenate([self._net(q, bias) for q in self._blocks(state, points)] or [np.zeros(0, np.float32)])

    def uncertainty(self, state, points: np.ndarray) -> np.ndarray:
        """A spread ``calibrate`` scales into per-point margins (:meth:`FoldedNet.with_spread`, with
        :data:`SPREAD`): its form and constants were picked on 40 val frames of ``tof-1``, where
        its margins within 5 cm of the body came out 35 % under one global margin."""
        return self.query_with_uncertainty(state, points)[1]

    def query_with_uncertainty(self, state, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both from one pass of the features and the network."""
        bias = state[1]
        pairs = [self._net.with_spread(q, bias, *SPREAD) for q in self._blocks(state, points)]
        if not pairs:
            return np.zeros(0, np.float32), np.zeros(0, np.float32)
        return np.concatenate([p[0] for p in pairs]), np.concatenate([p[1] for p in pairs])

    def _blocks(self, state, points: np.ndarray):
        """The features of ``points`` in blocks of :data:`CHUNK` (``state``: what ``prepare`` returned)."""
        frame = state[0]
        points = np.asarray(points, np.float32)
        for b in range(0, len(points), CHUNK):
            yield query_features(frame, points[b:b + CHUNK], self.neighbours)
