"""Training on several processes: PyTorch DDP under ``torchrun`` (gloo on the CPU, NCCL on CUDA).

``torchrun --nproc_per_node K -m ccdp train RECIPE --out RUN`` starts K processes; each joins torchrun's
process group (:func:`setup`), runs the same seeded pipeline (demonstrations, recovery synthesis) and, in
every optimizer step, computes the gradient of its own disjoint share of the batch (:func:`shard`); DDP
all-reduces the gradients, so every process applies the same update to the same weights. Only rank 0
writes the run and shows progress; its files are those of a one-process training.

Nothing here distributes anything itself: these are thin accessors over ``torch.distributed``.
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from ccdp.errors import CCDPError


def launched() -> bool:
    """Whether this process was started by torchrun with more than one process."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def active() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def setup(device: torch.device | str | None = None) -> torch.device:
    """Join torchrun's process group when launched by it (gloo for the CPU, NCCL for CUDA, where each process
    takes GPU ``LOCAL_RANK``); returns the device this process trains on. Without torchrun: ``device``."""
    device = torch.device(device or "cpu")
    if not launched():
        return device
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return device


def shutdown() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def world_size() -> int:
    return dist.get_world_size() if active() else 1


def rank() -> int:
    return dist.get_rank() if active() else 0


def is_main() -> bool:
    """Rank 0 (or the only process): the one that writes files and shows progress."""
    return rank() == 0


def barrier() -> None:
    if active():
        dist.barrier()


def shard(batch: int) -> tuple[slice, float]:
    """This process's rows of a batch of ``batch`` rows (contiguous, disjoint, covering the batch) and the
    factor that makes DDP's average of the processes' mean losses the mean loss of the whole batch."""
    world, r = world_size(), rank()
    if batch < world:
        raise CCDPError(f"train.batch_size {batch} is smaller than the {world} training processes")
    start, stop = r * batch // world, (r + 1) * batch // world
    return slice(start, stop), (stop - start) * world / batch


def wrap(module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """``module`` in DDP when several processes train, else itself."""
    if not active():
        return module
    return DistributedDataParallel(module, device_ids=[device] if device.type == "cuda" else None)


def batch_mean(shard_loss: torch.Tensor, share: float) -> torch.Tensor:
    """The whole batch's mean loss from every process's shard mean (for the log)."""
    if not active():
        return shard_loss
    total = shard_loss.detach() * share
    dist.all_reduce(total)
    return total / dist.get_world_size()
