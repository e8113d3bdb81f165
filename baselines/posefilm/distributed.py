"""Data-parallel training under ``torchrun``: one process per device, gloo on the CPU, nccl on GPUs.

Every rank walks the same sample order (:func:`baselines.posefilm.train.epoch_order`) and takes
its own equal slice of each global batch (the batch one process would take), so the ranks never
share a sample and together see what one process sees. DDP averages the gradients; BatchNorm
statistics are taken over the whole global batch (torch's ``SyncBatchNorm`` on GPUs,
:class:`GlobalBatchNorm1d` on the CPU, where ``SyncBatchNorm`` does not run). The ranks thus
compute what one process computes, up to float rounding. Only rank 0 writes files.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn

from core.errors import UserError


@dataclass(frozen=True)
class Ranks:
    """This process's place: ``rank`` of ``world`` processes, ``local_rank`` on its machine."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    def device(self, device: str) -> str:
        """The torch device of this rank: its own GPU under torchrun."""
        return f"cuda:{self.local_rank}" if device == "cuda" and self.world > 1 else device


def setup(device: str) -> Ranks:
    """The ranks from torchrun's environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``), with the
    process group started when there are several; one process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Ranks()
    ranks = Ranks(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
    if not dist.is_initialized():
        if device == "cuda":
            torch.cuda.set_device(ranks.local_rank)
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
    return ranks


def teardown(ranks: Ranks) -> None:
    if ranks.world > 1 and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def local_slice(batch: dict[str, torch.Tensor], ranks: Ranks) -> dict[str, torch.Tensor]:
    """This rank's equal share of a global batch."""
    size = len(next(iter(batch.values())))
    if size % ranks.world:
        raise UserError(f"batch_size {size} does not split evenly over {ranks.world} processes")
    share = size // ranks.world
    return {k: v[ranks.rank * share:(ranks.rank + 1) * share] for k, v in batch.items()}


def mean_over_ranks(values: dict[str, float], ranks: Ranks) -> dict[str, float]:
    """The average of each value over the ranks (each a mean over an equal share)."""
    if ranks.world == 1:
        return values
    keys = sorted(values)
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64)
    dist.all_reduce(t)
    return {k: float(v) / ranks.world for k, v in zip(keys, t)}


def share_of_sum(value: float, ranks: Ranks) -> float:
    """The sum of ``value`` over the ranks, divided by their number: the normaliser that makes the
    ranks' mean of a per-rank ``sum / normaliser`` the global ``sum / count``."""
    t = torch.tensor([value], dtype=torch.float64)
    dist.all_reduce(t)
    return float(t) / ranks.world


class _SumOverRanks(torch.autograd.Function):
    """All-reduced sum whose gradient is the all-reduced sum of the ranks' gradients (every
    rank's output depends on every rank's input)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        out = x.clone()
        dist.all_reduce(out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.clone()
        dist.all_reduce(grad)
        return grad


class GlobalBatchNorm1d(nn.BatchNorm1d):
    """``BatchNorm1d`` whose training statistics are those of the batch over all ranks (sums
    all-reduced, with gradients through the reduction). Its state is a ``BatchNorm1d``'s."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_initialized()):
            return super().forward(x)
        dims = [0] + list(range(2, x.dim()))
        count = torch.tensor(float(x.numel() // x.shape[1]), dtype=x.dtype)
        stats = _SumOverRanks.apply(torch.cat([x.sum(dims), (x * x).sum(dims), count.reshape(1)]))
        n = stats[-1]
        mean = stats[:x.shape[1]] / n
        var = stats[x.shape[1]:-1] / n - mean * mean
        with torch.no_grad():
            m = self.momentum
            self.running_mean.mul_(1 - m).add_(m * mean.detach())
            self.running_var.mul_(1 - m).add_(m * var.detach() * n / (n - 1))
            self.num_batches_tracked.add_(1)
        shape = [1, -1] + [1] * (x.dim() - 2)
        out = (x - mean.view(shape)) / torch.sqrt(var.view(shape) + self.eps)
        return out * self.weight.view(shape) + self.bias.view(shape)


def global_batchnorm(model: nn.Module, device: str) -> nn.Module:
    """``model`` with its BatchNorms computing global-batch statistics (in place on the CPU)."""
    if device.startswith("cuda"):
        return nn.SyncBatchNorm.convert_sync_batchnorm(model)
    for module in model.modules():
        if type(module) is nn.BatchNorm1d:
            module.__class__ = GlobalBatchNorm1d
    return model


class TrainStep(nn.Module):
    """The training forward pass as one module call (what DDP wraps): ``(pred, aux, z)``."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, keypoints, surface, queries, local=None):
        c, z = self.model.encode(keypoints, surface)
        return self.model.decode(c, queries, local), self.model.aux_points(z), z
