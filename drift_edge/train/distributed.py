"""Training under ``torchrun``: the process group (gloo on CPU), the rank, and what ranks share."""
from __future__ import annotations

import os

import torch


def dist_info() -> tuple[int, int]:
    """``(world_size, rank)``; initialises the gloo process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 1, 0
    import torch.distributed as dist
    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return dist.get_world_size(), dist.get_rank()


def is_main_process() -> bool:
    return dist_info()[1] == 0


def _sync_buffers(model) -> None:
    import torch.distributed as dist
    for b in model.buffers():
        dist.broadcast(b, 0)


def _broadcast_flags(*flags: bool) -> list[bool]:
    import torch.distributed as dist
    t = torch.tensor([float(f) for f in flags])
    dist.broadcast(t, 0)
    return [bool(v) for v in t.tolist()]
