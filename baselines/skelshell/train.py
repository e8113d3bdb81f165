"""Training SkelShell: per-query features computed once from the train split (the method's own
``prepare`` and feature code), then the small network fitted to them with AdamW and a cosine
schedule; validation every epoch on fixed val frames. The run directory's files, resuming and
the guards are :class:`baselines.training.TrainingRun`'s (``best.pt`` holds the weights of the
lowest val MAE). Kill it and rerun with ``--resume``: the features are recomputed (they are
deterministic) and training continues after the last finished epoch, in the same order.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from baselines.skelshell.features import capsule_table, frame_state, query_features
from baselines.skelshell.model import NetConfig, SkelShellNet, parameter_count
from baselines.training import TrainingRun, config_from_dict, read_checkpoint
from core.metrics import accuracy, safety
from core.seeds import rng_for
from dataset.frames import load_eval_set
from dataset.reader import read_manifest, split_identity

CHECKPOINT_FORMAT = "humansdf-skelshell/1"
INPUTS = frozenset({"keypoints", "surface_points", "cameras"})
LOG_COLUMNS = ("epoch", "step", "lr", "loss", "val_mae", "val_sign_accuracy", "val_missed_contact_rate",
               "samples_seen", "queries_seen", "seconds")


@dataclass(frozen=True)
class SkelShellConfig:
    """Everything that decides a run. ``queries`` per train sample (drawn per stratum share by
    ``seed``) of ``train_frames`` samples (all when ``None``); ``miss_weight`` adds that multiple of the overshoot ``max(0, f - g)`` at inside
    points (g < 0) to the L1 loss, trading distance for fewer missed contacts; ``observation``
    is the profile the model sees (docs/SENSORS.md); ``max_minutes`` ends training after the
    epoch that passes it; ``device`` ``"cuda"`` fits the network on a GPU (the features are
    computed on the CPU either way). ``method`` names this trainer in a config file."""

    net: NetConfig = field(default_factory=NetConfig)
    observation: str = "ideal"
    queries: int = 2048
    train_frames: int | None = None
    epochs: int = 20
    batch_size: int = 8192
    lr: float = 2e-3
    weight_decay: float = 1e-5
    min_lr: float = 1e-5
    miss_weight: float = 0.0
    val_frames: int = 100
    val_queries: int = 1000
    seed: int = 0
    device: str = "cpu"
    max_minutes: float | None = None
    method: str = "skelshell"

    @classmethod
    def from_dict(cls, d: dict) -> "SkelShellConfig":
        return config_from_dict(cls, d, {"net": NetConfig}, "SkelShell")

    def to_dict(self) -> dict:
        return {**asdict(self), "net": self.net.to_dict()}


@dataclass(frozen=True)
class FeatureTable:
    """Rows of one split: ``features (M, F)``, ``nearest (M,)``, ``capsule (M,)``, ``sdf (M,)`` float32."""

    features: np.ndarray
    nearest: np.ndarray
    capsule: np.ndarray
    sdf: np.ndarray


def feature_table(data, k: int) -> FeatureTable:
    """The features of every frame and query of an :class:`dataset.frames.EvalSet`, each frame
    seen as the method sees it (:meth:`EvalSet.observation` with :data:`INPUTS`)."""
    features, nearest, prior = [], [], []
    for i in range(len(data.sample_ids)):
        state = frame_state(data.observation(i, INPUTS))
        q = query_features(state, data.query_points[i], k)
        features.append(q.full(capsule_table(state)))
        nearest.append(q.nearest)
        prior.append(q.prior)
    return FeatureTable(np.concatenate(features), np.concatenate(nearest), np.concatenate(prior),
                        np.array(data.sdf, np.float32).reshape(-1))


def split_size(root: Path, split: str) -> int:
    """How many samples the split ``split`` of the dataset at ``root`` holds."""
    return read_manifest(root, ["split"])["split"].count(split)


def learning_rate(step: int, total: int, config: SkelShellConfig) -> float:
    """Cosine from ``lr`` to ``min_lr`` over ``total`` steps (a 2 % linear warm-up first)."""
    warm = max(1, total // 50)
    if step < warm:
        return config.lr * (step + 1) / warm
    t = min(1.0, (step - warm) / max(1, total - warm))
    return config.min_lr + 0.5 * (config.lr - config.min_lr) * (1 + math.cos(math.pi * t))


def loss_of(pred: torch.Tensor, gt: torch.Tensor, miss_weight: float) -> torch.Tensor:
    """Mean |f - g| plus ``miss_weight`` x mean overshoot at inside points."""
    loss = (pred - gt).abs().mean()
    if miss_weight:
        loss = loss + miss_weight * (torch.relu(pred - gt) * (gt < 0)).mean()
    return loss


@torch.no_grad()
def predict(model: SkelShellNet, table: FeatureTable, batch: int = 65536) -> np.ndarray:
    device = model.mean.device
    out = [model(*(torch.from_numpy(a[b:b + batch]).to(device) for a in (table.features, table.nearest, table.capsule)))
           for b in range(0, len(table.sdf), batch)]
    return torch.cat(out).cpu().numpy()


def load_checkpoint(path: Path) -> dict:
    """A SkelShell checkpoint; a clear error for a missing, unreadable or foreign file."""
    return read_checkpoint(path, CHECKPOINT_FORMAT, "SkelShell")


def model_from_checkpoint(ckpt: dict) -> SkelShellNet:
    model = SkelShellNet(NetConfig(**ckpt["net_config"]))
    model.load_state_dict({k: v.float() for k, v in ckpt["state_dict"].items()})
    return model.eval()


def train(data_root: Path, run: Path, config: SkelShellConfig, resume: bool = False,
          log: Callable[[str], None] = lambda _: None) -> dict:
    """Train on ``data_root``'s train split, validate on its val split; returns the training record."""
    run = Path(run)
    files = TrainingRun(run, CHECKPOINT_FORMAT, "SkelShell", config.to_dict(),
                        {**split_identity(data_root, "train"), "observation": config.observation}, LOG_COLUMNS,
                        {"epoch": 0, "step": 0, "history": [], "best": None, "seconds": 0.0})
    files.check_start(config.device, resume)
    started = time.perf_counter()
    frames = config.train_frames or split_size(data_root, "train")
    train_set = load_eval_set(data_root, "train", frames=frames, queries=config.queries, seed=config.seed,
                              check=False, observation=config.observation)
    val_set = load_eval_set(data_root, "val", frames=config.val_frames, queries=config.val_queries, seed=config.seed,
                            check=False, observation=config.observation)
    k = config.net.neighbours
    table, val = feature_table(train_set, k), feature_table(val_set, k)
    feature_seconds = time.perf_counter() - started
    log(f"features of {len(train_set.sample_ids)} train frames x {config.queries} queries in {feature_seconds:.0f} s")
    torch.manual_seed(config.seed)
    model = SkelShellNet(config.net)
    model.set_normalisation(torch.from_numpy(table.features[::7]))
    return fit(model, table, val, config, files, feature_seconds, resume, log)


def fit(model: SkelShellNet, table: FeatureTable, val: FeatureTable, config: SkelShellConfig, files: TrainingRun,
        feature_seconds: float, resume: bool = False, log: Callable[[str], None] = lambda _: None) -> dict:
    """Fit ``model`` to the train ``table`` with AdamW and the cosine schedule, validating on
    ``val`` every epoch, in the run ``files`` keeps (resumed from its last epoch with
    ``resume``); returns the training record."""
    model.to(config.device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    if resume:
        files.resume(model, optimiser, log)
    state, architecture = files.state, {"net_config": model.config.to_dict()}
    files.run.mkdir(parents=True, exist_ok=True)
    rows, steps_per_epoch = len(table.sdf), len(table.sdf) // config.batch_size
    tensors = [torch.from_numpy(a).to(config.device) for a in (table.features, table.nearest, table.capsule, table.sdf)]
    clock = files.clock()

    while state["epoch"] < config.epochs:
        order = torch.from_numpy(rng_for(config.seed, "skelshell-order", state["epoch"]).permutation(rows)).to(config.device)
        total = 0.0
        model.train()
        for b in range(steps_per_epoch):
            pick = order[b * config.batch_size:(b + 1) * config.batch_size]
            lr = learning_rate(state["step"], config.epochs * steps_per_epoch, config)
            for group in optimiser.param_groups:
                group["lr"] = lr
            x, d, s, g = (t[pick] for t in tensors)
            loss = loss_of(model(x, d, s), g, config.miss_weight)
            files.check_finite(float(loss), state["epoch"])
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            state["step"] += 1
            total += float(loss.detach())
        model.eval()
        pred = predict(model, val)
        acc, safe = accuracy(pred, val.sdf), safety(pred, val.sdf)
        state["epoch"] += 1
        state["seconds"] = time.perf_counter() - clock
        row = {"epoch": state["epoch"], "step": state["step"], "lr": lr, "loss": total / steps_per_epoch,
               "val_mae": acc["mae"], "val_sign_accuracy": acc["sign_accuracy"],
               "val_missed_contact_rate": safe["missed_contact_rate"],
               "samples_seen": state["step"] * config.batch_size / config.queries,
               "queries_seen": state["step"] * config.batch_size, "seconds": state["seconds"] + feature_seconds}
        state["history"].append(row)
        if state["best"] is None or row["val_mae"] < state["best"]["val_mae"]:
            state["best"] = {k: row[k] for k in ("epoch", "val_mae", "val_sign_accuracy", "val_missed_contact_rate")}
            files.save_best(architecture, model)
        files.end_epoch(architecture, model, optimiser)
        log(f"epoch {state['epoch']}: loss {row['loss']:.5f}, val MAE {row['val_mae']:.4f} m, sign "
            f"{100 * row['val_sign_accuracy']:.2f} %, missed {100 * row['val_missed_contact_rate']:.2f} %")
        if files.over_budget(config.max_minutes):
            log(f"stopping after epoch {state['epoch']}: the {config.max_minutes} min budget is spent")
            break
    record = {"config": config.to_dict(), "dataset": files.dataset, "parameter_count": parameter_count(model),
              "epochs": state["epoch"], "steps": state["step"], "seconds": state["seconds"] + feature_seconds,
              "feature_seconds": feature_seconds, "best": state["best"], "torch": torch.__version__,
              "threads": torch.get_num_threads(), "history": state["history"]}
    return files.finish(record)
