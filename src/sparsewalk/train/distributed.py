"""Data-parallel PPO with torch.distributed: each rank steps its own envs, gradients (and the statistics
that must agree: the KL of the adaptive learning rate, the observation normalisers) are averaged across
ranks, and only rank 0 logs and writes checkpoints.

Launch: ``torchrun --nproc_per_node K -m sparsewalk train ...`` (gloo on CPU, NCCL on CUDA). Without
torchrun's environment (WORLD_SIZE unset or 1) everything here is a no-op.
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist


def world() -> tuple[int, int]:
    """(rank, world size) of this process; (0, 1) when not distributed."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def local_rank() -> int:
    """This process's rank on its machine (torchrun's LOCAL_RANK; 0 when not distributed): its GPU index."""
    return int(os.environ.get("LOCAL_RANK", "0"))


def is_main() -> bool:
    return world()[0] == 0


def init_from_env(backend: str | None = None) -> bool:
    """Join the process group torchrun describes in the environment; True if distributed."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or not dist.is_available():
        return False
    if not dist.is_initialized():
        backend = backend or ("nccl" if torch.cuda.is_available() else "gloo")
        if backend == "nccl":  # one GPU per rank, the same one MuJoCo Warp picks (sim.mujoco_warp.pick_device)
            torch.cuda.set_device(local_rank() % torch.cuda.device_count())
        dist.init_process_group(backend)
    return True


def broadcast_parameters(module: torch.nn.Module) -> None:
    """Make every rank start from rank 0's parameters and buffers."""
    if world()[1] == 1:
        return
    for t in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(t.data, 0)


def average_gradients(module: torch.nn.Module) -> None:
    """All-reduce the mean of every gradient (one flat buffer)."""
    if world()[1] == 1:
        return
    grads = [p.grad for p in module.parameters() if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world()[1]
    k = 0
    for g in grads:
        n = g.numel()
        g.copy_(flat[k: k + n].view_as(g))
        k += n


def mean_scalar(x: torch.Tensor) -> torch.Tensor:
    """The mean of a scalar over ranks."""
    if world()[1] == 1:
        return x
    y = x.detach().clone().reshape(1).double()
    dist.all_reduce(y)
    return (y / world()[1]).to(x.dtype).reshape(x.shape)


def sum_tensors(*xs: torch.Tensor) -> list[torch.Tensor]:
    """Element-wise sums over ranks (float64), for pooled statistics."""
    if world()[1] == 1:
        return [x.double() for x in xs]
    flat = torch.cat([x.double().reshape(-1) for x in xs])
    dist.all_reduce(flat)
    out, k = [], 0
    for x in xs:
        out.append(flat[k: k + x.numel()].view(x.shape))
        k += x.numel()
    return out


def gather_objects(obj) -> list | None:
    """Every rank's ``obj`` on rank 0 (None elsewhere); [obj] when not distributed."""
    rank, size = world()
    if size == 1:
        return [obj]
    out = [None] * size if rank == 0 else None
    dist.gather_object(obj, out, dst=0)
    return out


def scatter_object(objs: list | None):
    """Rank r receives ``objs[r]`` from rank 0."""
    rank, size = world()
    if size == 1:
        return objs[0]
    got = [None]
    dist.scatter_object_list(got, objs if rank == 0 else None, src=0)
    return got[0]
