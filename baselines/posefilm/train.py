"""Training PoseFiLM: AdamW, warm-up then cosine, gradient clipping, validation every N epochs,
early stopping, best and last checkpoints, resumable after a kill, seeded.

The run directory's files, resuming and the guards are :class:`baselines.training.TrainingRun`'s
(``best.pt`` holds the weights with the best validation loss). Training draws depend only on
(seed, epoch), so a resumed run continues exactly as an uninterrupted one would have.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel

from baselines.geometry import fill_missing_keypoints
from baselines.posefilm.data import ShardSamples
from baselines.posefilm.distributed import (Ranks, TrainStep, global_batchnorm, local_slice, mean_over_ranks, setup,
                                            share_of_sum, teardown)
from baselines.posefilm.local_features import frame_cloud, local_features
from baselines.posefilm.losses import LossWeights, training_loss
from baselines.posefilm.model import ModelConfig, PoseFiLM, centre_on_pelvis, parameter_count
from baselines.training import TrainingRun, config_from_dict, read_checkpoint
from core.errors import UserError
from core.metrics import accuracy
from core.seeds import rng_for
from dataset.frames import load_eval_set
from dataset.reader import split_identity

CHECKPOINT_FORMAT = "humansdf-posefilm/1"
LOG_COLUMNS = ("epoch", "step", "lr", "loss", "sdf", "sign", "chamfer", "latent", "val_loss", "val_mae",
               "val_sign_accuracy", "seconds")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (the paper's settings by default; ``configs/``
    holds them and a CPU budget). ``queries`` is P, the queries drawn per sample per step;
    ``max_minutes`` ends training after the epoch that passes it; ``observation`` is the
    profile whose inputs the model trains and validates on (docs/SENSORS.md)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    epochs: int = 1000
    batch_size: int = 128
    queries: int = 1024
    lr: float = 5e-4
    weight_decay: float = 1e-5
    warmup_epochs: int = 5
    min_lr: float = 1e-6
    grad_clip: float = 1.0
    val_every: int = 10
    patience: int = 100
    val_frames: int = 50
    val_queries: int = 1000
    uniform_only: bool = False
    seed: int = 0
    device: str = "cpu"
    amp: bool = False
    cache_shards: int = 64
    max_minutes: float | None = None
    observation: str = "ideal"

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return config_from_dict(cls, d, {"model": ModelConfig, "loss": LossWeights}, "training")

    def to_dict(self) -> dict:
        return asdict(self)


def learning_rate(step: int, steps_per_epoch: int, config: TrainConfig) -> float:
    """Linear warm-up over ``warmup_epochs``, then cosine from ``lr`` to ``min_lr`` at the last epoch."""
    warm = config.warmup_epochs * steps_per_epoch
    total = config.epochs * steps_per_epoch
    if step < warm:
        return config.lr * (step + 1) / warm
    t = min(1.0, (step - warm) / max(1, total - warm))
    return config.min_lr + 0.5 * (config.lr - config.min_lr) * (1 + math.cos(math.pi * t))


def epoch_order(data: ShardSamples, epoch: int, seed: int) -> list[int]:
    """Sample order of one epoch: shards shuffled and taken ``cache_shards`` at a time, samples
    shuffled within each group (random, yet every shard is decoded once per epoch)."""
    rng = rng_for(seed, "train-order", epoch)
    by_shard: dict[str, list[int]] = {}
    for i, (shard, _) in enumerate(data.index):
        by_shard.setdefault(shard, []).append(i)
    shards = [list(by_shard)[k] for k in rng.permutation(len(by_shard))]
    order: list[int] = []
    for g in range(0, len(shards), data.cache_shards):
        group = [i for s in shards[g:g + data.cache_shards] for i in by_shard[s]]
        order += [group[k] for k in rng.permutation(len(group))]
    return order


def _batches(data: ShardSamples, order: list[int], batch_size: int):
    for b in range(0, len(order) - batch_size + 1, batch_size):  # full batches only (BatchNorm)
        items = [data[i] for i in order[b:b + batch_size]]
        yield {k: torch.stack([it[k] for it in items]) for k in items[0]}


def _forward(step: torch.nn.Module, batch: dict, device: str, weights: LossWeights, amp: bool,
             ranks: Ranks = Ranks()):
    """Loss and predictions of a :class:`TrainStep` (or its DDP wrapper) on a batch (this rank's share of it)."""
    kp, surf, q = centre_on_pelvis(*(batch[k].to(device) for k in ("keypoints", "surface", "queries")))
    local = batch["local"].to(device) if "local" in batch else None
    with torch.autocast(device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=amp):
        pred, aux, z = step(kp, surf, q, local)
    gt = batch["sdf"].to(device)
    count = share_of_sum(float((gt.abs() < weights.sign_band).sum()), ranks) if ranks.world > 1 else None
    return training_loss(pred.float(), gt, aux.float(), surf, z.float(), weights, count), pred


def load_checkpoint(path: Path) -> dict:
    """A checkpoint written by :func:`train` or :func:`export_weights`; a clear error otherwise."""
    return read_checkpoint(path, CHECKPOINT_FORMAT, "PoseFiLM")


def model_from_checkpoint(ckpt: dict, path: Path | str = "checkpoint") -> PoseFiLM:
    """The model of a checkpoint, its weights loaded; a mismatch names the offending tensors."""
    model = PoseFiLM(ModelConfig(**ckpt["model_config"]))
    state = {k: v.float() for k, v in ckpt["state_dict"].items()}
    expected = model.state_dict()
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        raise UserError(f"{path}: weights do not fit the {ckpt['model_config']} architecture "
                        f"(missing {missing[:3]}, unexpected {unexpected[:3]}, wrong shape {wrong[:3]})")
    model.load_state_dict(state)
    return model.eval()


def neighbours(model: ModelConfig) -> int:
    """k of the local features a model's decoder takes (0 but for the ``local`` variant)."""
    return model.neighbours if model.variant == "local" else 0


def validation_batches(val, config: TrainConfig) -> list[dict]:
    """The fixed validation frames and queries as batches (with local features where the model takes them)."""
    k = neighbours(config.model)
    keypoints = np.stack([fill_missing_keypoints(kp) for kp in val.keypoints]).astype(np.float32)
    batches = []
    for b in range(0, len(val.sample_ids), config.batch_size):
        sl = slice(b, b + config.batch_size)
        batch = {k: torch.tensor(a[sl]) for k, a in (("keypoints", keypoints), ("surface", val.surface_points),
                                                      ("queries", val.query_points), ("sdf", val.sdf))}
        if k:
            batch["local"] = torch.from_numpy(np.stack([
                local_features(frame_cloud(s, kp), q, k)
                for s, kp, q in zip(val.surface_points[sl], keypoints[sl], val.query_points[sl])]))
        batches.append(batch)
    return batches


@torch.no_grad()
def validate(model: PoseFiLM, batches: list[dict], config: TrainConfig, device: str | None = None) -> dict:
    """Loss, MAE and sign accuracy on the validation batches (:func:`validation_batches`)."""
    model.eval()
    preds, losses = [], []
    for batch in batches:
        (loss, _), pred = _forward(TrainStep(model), batch, device or config.device, config.loss, config.amp)
        preds.append(pred.float().cpu().numpy())
        losses.append(float(loss) * len(batch["sdf"]))
    model.train()
    gt = np.concatenate([b["sdf"].numpy() for b in batches])
    m = accuracy(np.concatenate(preds), gt)
    return {"val_loss": sum(losses) / len(gt), "val_mae": m["mae"], "val_sign_accuracy": m["sign_accuracy"]}


def train(data_root: Path, run: Path, config: TrainConfig, resume: bool = False,
          progress: bool = True, log: Callable[[str], None] = lambda _: None) -> dict:
    """Train on ``data_root``'s train split, validate on its val split; returns the training record.
    Under ``torchrun`` the processes train one model together (:mod:`baselines.posefilm.distributed`)."""
    ranks = setup(config.device)
    try:
        return _train(data_root, run, config, resume, progress and ranks.main, log, ranks)
    finally:
        teardown(ranks)


def _train(data_root: Path, run: Path, config: TrainConfig, resume: bool, progress: bool,
           log: Callable[[str], None], ranks: Ranks) -> dict:
    from tqdm import tqdm

    run = Path(run)
    files = TrainingRun(run, CHECKPOINT_FORMAT, "PoseFiLM", config.to_dict(),
                        {**split_identity(data_root, "train"), "observation": config.observation}, LOG_COLUMNS,
                        {"epoch": 0, "step": 0, "history": [], "best": None, "stale": 0, "seconds": 0.0})
    files.check_start(config.device, resume)
    train_set = ShardSamples(data_root, "train", config.queries, config.seed, config.uniform_only, config.cache_shards,
                             neighbours(config.model), config.observation)
    if len(train_set) < config.batch_size:
        raise UserError(f"{data_root} has {len(train_set)} train samples, fewer than one batch of {config.batch_size}; "
                        "generate more (--sequences) or lower batch_size in the config")
    val = validation_batches(load_eval_set(data_root, split="val", frames=config.val_frames, queries=config.val_queries,
                                           seed=config.seed, check=False, observation=config.observation), config)
    device = ranks.device(config.device)
    if ranks.main:
        run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    model = PoseFiLM(config.model).to(device)
    step_module: torch.nn.Module = TrainStep(model)
    if ranks.world > 1:
        global_batchnorm(model, device)
        step_module = DistributedDataParallel(step_module, device_ids=[ranks.local_rank] if device != "cpu" else None)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    if resume:
        files.resume(model, optimiser, log)
    state, architecture = files.state, {"model_config": config.model.to_dict()}
    steps_per_epoch = len(train_set) // config.batch_size

    started = files.clock()
    bar = tqdm(total=config.epochs, initial=state["epoch"], desc="train", unit="epoch", disable=not progress)
    model.train()
    while state["epoch"] < config.epochs and state["stale"] < config.patience:
        epoch = state["epoch"]
        train_set.set_epoch(epoch)
        sums: dict[str, float] = {}
        for batch in _batches(train_set, epoch_order(train_set, epoch, config.seed), config.batch_size):
            lr = learning_rate(state["step"], steps_per_epoch, config)
            for group in optimiser.param_groups:
                group["lr"] = lr
            (loss, terms), _ = _forward(step_module, local_slice(batch, ranks), device, config.loss, config.amp, ranks)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            values = mean_over_ranks({"loss": float(loss.detach()), **terms}, ranks)
            files.check_finite(values["loss"], epoch)
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimiser.step()
            state["step"] += 1
            for k, v in values.items():
                sums[k] = sums.get(k, 0.0) + v
        state["epoch"] = epoch + 1
        row = {"epoch": epoch + 1, "step": state["step"], "lr": lr, **{k: v / steps_per_epoch for k, v in sums.items()}}
        if (epoch + 1) % config.val_every == 0 or epoch + 1 == config.epochs:
            row.update(validate(model, val, config, device))
            if state["best"] is None or row["val_loss"] < state["best"]["val_loss"]:
                state["best"] = {k: row[k] for k in ("epoch", "val_loss", "val_mae", "val_sign_accuracy")}
                state["stale"] = 0
                if ranks.main:
                    files.save_best(architecture, model)
            else:
                state["stale"] += config.val_every
        state["seconds"] = time.perf_counter() - started
        row["seconds"] = state["seconds"]
        state["history"].append(row)
        if ranks.main:
            files.end_epoch(architecture, model, optimiser)
        bar.update(1)
        bar.set_postfix(loss=f"{row['loss']:.4g}", **({"val_mae": f"{row['val_mae']:.4f}"} if "val_mae" in row else {}))
        if mean_over_ranks({"out": float(files.over_budget(config.max_minutes))}, ranks)["out"] > 0:   # every rank stops at the same epoch
            log(f"stopping after epoch {epoch + 1}: the {config.max_minutes} min budget is spent")
            break
    bar.close()
    record = {"config": config.to_dict(), "dataset": files.dataset, "parameter_count": parameter_count(model),
              "epochs": state["epoch"], "steps": state["step"], "seconds": state["seconds"], "best": state["best"],
              "stopped_early": state["stale"] >= config.patience, "torch": torch.__version__,
              "device": config.device, "threads": torch.get_num_threads(), "processes": ranks.world,
              "history": state["history"]}
    return files.finish(record) if ranks.main else record
