"""Data-parallel training across processes (``torchrun``): one batch split between ranks.

Under ``torchrun --nproc-per-node W`` every rank renders its own share of each batch: batch k
is ``objects_per_batch`` per-object blocks, each drawn from its own seed stream (see
:meth:`ove6d.training.triplets.TripletSampler.sample`), and rank r renders blocks
``r·B/W … (r+1)·B/W − 1``. Gradients are averaged by ``DistributedDataParallel``; what
couples the samples of a batch is made global so that W ranks with B/W blocks each compute
the same step as one process with B blocks:

- batch normalisation uses the statistics of the whole batch (:class:`SyncedBatchNorm2d`,
  since ``torch.nn.SyncBatchNorm`` runs on GPUs only);
- the in-batch InfoNCE loss sees every rank's embeddings (:func:`gather_rows`, whose gradient
  flows back to the rank that made them) and the batch's whole ``ignore`` matrix
  (:func:`gather_ignore`).

Backends: gloo on CPU (the trainer trains on CPU today). Rank 0 writes checkpoints and logs;
every rank resumes from them.

Convention: a :class:`World` of size 1 means no process group and no communication.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class World:
    """This process's place among the training processes."""

    rank: int = 0
    size: int = 1
    local_size: int = 1

    def __post_init__(self) -> None:
        if not (self.size >= 1 and 0 <= self.rank < self.size and 1 <= self.local_size
                <= self.size):
            raise ValueError(f"rank {self.rank} of {self.size} ({self.local_size} on this "
                             f"machine) is not a valid world")

    @property
    def main(self) -> bool:
        """Whether this process writes checkpoints, logs and progress bars."""
        return self.rank == 0


ALONE = World()
"""A single process: no process group, no communication."""


def world_from_env() -> World:
    """The world ``torchrun`` describes in ``RANK``/``WORLD_SIZE``/``LOCAL_WORLD_SIZE``
    (a single process when they are absent)."""
    try:
        size = int(os.environ.get("WORLD_SIZE", "1"))
        rank = int(os.environ.get("RANK", "0"))
        local = int(os.environ.get("LOCAL_WORLD_SIZE", str(size)))
    except ValueError as exc:
        raise ValueError(f"torchrun's RANK/WORLD_SIZE/LOCAL_WORLD_SIZE are not integers "
                         f"({exc})") from None
    return World(rank, size, local)


def start(world: World) -> None:
    """Join the process group (gloo; ``MASTER_ADDR``/``MASTER_PORT`` from torchrun)."""
    if world.size > 1 and not dist.is_initialized():
        dist.init_process_group("gloo", rank=world.rank, world_size=world.size)


def stop(world: World) -> None:
    if world.size > 1 and dist.is_initialized():
        dist.destroy_process_group()


def gather_rows(x: torch.Tensor, world: World) -> torch.Tensor:
    """Every rank's (n, ...) tensor stacked in rank order (W·n, ...); gradients flow back to
    the rank each row came from."""
    if world.size == 1:
        return x
    return _AllGather.apply(x, world.size, world.rank)


def gather_ignore(ignore: torch.Tensor, owner: torch.Tensor, world: World) -> torch.Tensor:
    """The whole batch's (W·n, W·n) ``ignore`` matrix from each rank's (n, n) one and its
    rows' object indices (n,): pairs of different ranks are ignored when they show the same
    object (as :func:`~ove6d.training.triplets.assemble_batch` flags different blocks)."""
    if world.size == 1:
        return ignore
    ignores = _gather_plain(ignore.to(torch.uint8), world).bool()
    owners = torch.cat(list(_gather_plain(owner.to(torch.int64), world)))
    n = len(ignore)
    rank_of = torch.arange(world.size).repeat_interleave(n)
    out = (owners[:, None] == owners[None, :]) & (rank_of[:, None] != rank_of[None, :])
    for r in range(world.size):
        out[r * n : (r + 1) * n, r * n : (r + 1) * n] = ignores[r]
    return out


def mean_over_ranks(values: dict[str, float], world: World) -> dict[str, float]:
    """Each value averaged over the ranks (for logs)."""
    if world.size == 1:
        return values
    keys = sorted(values)
    tensor = torch.tensor([values[k] for k in keys], dtype=torch.float64)
    dist.all_reduce(tensor)
    return {k: float(v) / world.size for k, v in zip(keys, tensor)}


def any_rank(flag: bool, world: World) -> bool:
    """Whether any rank raised ``flag`` (all ranks get the same answer: they stop together)."""
    if world.size == 1:
        return flag
    tensor = torch.tensor([int(flag)])
    dist.all_reduce(tensor, op=dist.ReduceOp.MAX)
    return bool(tensor.item())


class SyncedBatchNorm2d(nn.BatchNorm2d):
    """``BatchNorm2d`` whose training statistics are those of the whole batch across ranks
    (one all-reduce of per-channel sums and squared sums; differentiable). Same parameters,
    buffers and state-dict keys as ``BatchNorm2d``; in eval mode, or alone, it is one."""

    world: World = ALONE

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.world.size == 1:
            return super().forward(x)
        x32 = x.float()
        local = torch.stack([x32.sum(dim=(0, 2, 3)), (x32 * x32).sum(dim=(0, 2, 3))])
        count = x.numel() // x.shape[1] * self.world.size  # every rank holds as many rows
        sums = _AllReduce.apply(local)
        mean = sums[0] / count
        var = (sums[1] / count - mean * mean).clamp_min(0.0)
        with torch.no_grad():
            m = self.momentum
            self.running_mean.mul_(1 - m).add_(m * mean)
            self.running_var.mul_(1 - m).add_(m * var * count / max(count - 1, 1))
            self.num_batches_tracked.add_(1)
        scale = self.weight / torch.sqrt(var + self.eps)
        y = (x32 - mean[None, :, None, None]) * scale[None, :, None, None]
        return (y + self.bias[None, :, None, None]).to(x.dtype)


def synchronise_batch_norm(model: nn.Module, world: World) -> nn.Module:
    """Turn every ``BatchNorm2d`` of ``model`` into a :class:`SyncedBatchNorm2d` of ``world``
    in place (parameters and buffers kept); returns ``model``."""
    for module in model.modules():
        if type(module) is nn.BatchNorm2d:
            module.__class__ = SyncedBatchNorm2d
            module.world = world
    return model


class _AllGather(torch.autograd.Function):
    """(n, ...) per rank -> (W·n, ...) in rank order; the gradient of each rank's rows is the
    sum over ranks of the gradients of their copies."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, size: int, rank: int) -> torch.Tensor:
        ctx.rank, ctx.rows = rank, len(x)
        parts = [torch.empty_like(x) for _ in range(size)]
        dist.all_gather(parts, x.contiguous())
        return torch.cat(parts)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        grad = grad.contiguous()
        dist.all_reduce(grad)
        return grad[ctx.rank * ctx.rows : (ctx.rank + 1) * ctx.rows], None, None


class _AllReduce(torch.autograd.Function):
    """The sum over ranks; its gradient is the sum over ranks of the gradients."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        out = x.clone()
        dist.all_reduce(out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.contiguous().clone()
        dist.all_reduce(grad)
        return grad


def _gather_plain(x: torch.Tensor, world: World) -> torch.Tensor:
    """(W, ...) every rank's ``x`` (no gradient)."""
    out = [torch.empty_like(x) for _ in range(world.size)]
    dist.all_gather(out, x.contiguous())
    return torch.stack(out)

