"""Training the temporal SkelShell (:mod:`baselines.skelshell.temporal`) on a contiguous set.

The network starts as its per-frame parent's, widened by the memory features with zero
weights (so, before any step, it answers as the parent does), and is fitted by the parent's
loop (:func:`baselines.skelshell.train.fit`) to features computed as the method computes them
on a stream: every take of the train split (and of the val split, for validation) replayed in
time order through the method's own ``update``, each frame's queries then featurised with what
it remembers. A config names the parent checkpoint and the memory's parameters.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from baselines.skelshell.features import capsule_table, frame_state
from baselines.skelshell.method import WEIGHTS_DIR
from baselines.skelshell.model import NetConfig, SkelShellNet
from baselines.skelshell.temporal import MEMORY_FEATURES, StreamMemory, temporal_features
from baselines.skelshell.train import (CHECKPOINT_FORMAT, INPUTS, LOG_COLUMNS, FeatureTable, SkelShellConfig, fit,
                                       load_checkpoint, model_from_checkpoint)
from baselines.training import TrainingRun, config_from_dict, resolve_checkpoint
from core.errors import UserError
from dataset.reader import split_identity
from dataset.streams import load_stream


@dataclass(frozen=True)
class TemporalConfig(SkelShellConfig):
    """:class:`SkelShellConfig` and the ``parent`` checkpoint the network starts from, with the
    memory's ``memory_s``, ``redundant_m`` and ``free_m`` (:class:`TemporalSkelShell`'s)."""

    parent: str = "skelshell-tof1.pt"
    memory_s: float = 0.5
    redundant_m: float = 0.015
    free_m: float = 0.03
    method: str = "skelshell-temporal"

    @classmethod
    def from_dict(cls, d: dict) -> "TemporalConfig":
        return config_from_dict(cls, d, {"net": NetConfig}, "temporal SkelShell")

    def to_dict(self) -> dict:
        return {**asdict(self), "net": self.net.to_dict()}


def stream_table(root: Path, split: str, config: TemporalConfig, queries: int, frames: int | None = None) -> FeatureTable:
    """The features of every frame of ``split``'s takes (whole takes, until ``frames`` frames
    when given), replayed in time order through the method's memory, ``queries`` stored queries per frame."""
    stream = load_stream(root, split, config.observation, queries, config.seed)
    k = config.net.neighbours
    features, nearest, prior, sdf = [], [], [], []
    for take in stream.takes:
        if frames is not None and len(sdf) >= frames:
            break
        memory = StreamMemory(config.memory_s, config.redundant_m, config.free_m)
        for r, t in zip(take.frames, take.times):
            obs = stream.data.observation(r, INPUTS)
            frame = frame_state(obs)
            remembered = memory.step(obs, float(t), frame)
            q = temporal_features(frame, remembered, stream.data.query_points[r], k, config.memory_s)
            features.append(q.full(capsule_table(frame)))
            nearest.append(q.nearest)
            prior.append(q.prior)
            sdf.append(np.asarray(stream.data.sdf[r], np.float32))
    return FeatureTable(np.concatenate(features), np.concatenate(nearest), np.concatenate(prior), np.concatenate(sdf))


def widened(parent: SkelShellNet, table: FeatureTable) -> SkelShellNet:
    """``parent`` with :data:`MEMORY_FEATURES` inputs inserted after its query features: zero
    weights in the first layer, so that it answers as the parent does, and their normalisation
    from ``table``; every other weight and normalisation is the parent's."""
    cfg = parent.config
    model = SkelShellNet(NetConfig(cfg.neighbours, cfg.hidden, MEMORY_FEATURES))
    nq = cfg.query_inputs
    state = {k: v.clone() for k, v in parent.state_dict().items()}
    first = state["body.0.weight"]
    state["body.0.weight"] = torch.cat([first[:, :nq], torch.zeros(first.shape[0], MEMORY_FEATURES), first[:, nq:]], 1)
    extra = torch.from_numpy(table.features[::7, nq:nq + MEMORY_FEATURES])
    std = extra.std(dim=0)
    state["mean"] = torch.cat([state["mean"][:nq], extra.mean(dim=0), state["mean"][nq:]])
    state["scale"] = torch.cat([state["scale"][:nq], torch.where(std > 1e-6, 1.0 / std, torch.ones_like(std)),
                                state["scale"][nq:]])
    model.load_state_dict(state)
    return model


def train_temporal(data_root: Path, run: Path, config: TemporalConfig, resume: bool = False,
                   log: Callable[[str], None] = lambda _: None) -> dict:
    """Train on the contiguous set ``data_root``'s train takes, validate on its val takes; returns the training record."""
    parent_path = resolve_checkpoint(config.parent, WEIGHTS_DIR, "SkelShell")
    files = TrainingRun(Path(run), CHECKPOINT_FORMAT, "SkelShell", config.to_dict(),
                        {**split_identity(data_root, "train"), "observation": config.observation}, LOG_COLUMNS,
                        {"epoch": 0, "step": 0, "history": [], "best": None, "seconds": 0.0})
    files.check_start(config.device, resume)
    started = time.perf_counter()
    table = stream_table(data_root, "train", config, config.queries, config.train_frames)
    val = stream_table(data_root, "val", config, config.val_queries, config.val_frames)
    feature_seconds = time.perf_counter() - started
    log(f"features of {len(table.sdf) // config.queries} train frames x {config.queries} queries in {feature_seconds:.0f} s")
    torch.manual_seed(config.seed)
    parent = model_from_checkpoint(load_checkpoint(parent_path))
    if (parent.config.neighbours, parent.config.hidden) != (config.net.neighbours, config.net.hidden):
        raise UserError(f"the config's net (neighbours {config.net.neighbours}, hidden {list(config.net.hidden)}) is not "
                        f"its parent's {config.parent} (neighbours {parent.config.neighbours}, hidden "
                        f"{list(parent.config.hidden)}): the network starts from the parent's")
    model = widened(parent, table)
    return fit(model, table, val, config, files, feature_seconds, resume, log)
