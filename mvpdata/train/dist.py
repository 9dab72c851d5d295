"""Many processes (torchrun): who this process is, joining the process group, and what rank 0
alone does. One process is the plain case: every helper here is then a no-op."""

from __future__ import annotations

import atexit
import os
from collections.abc import Callable

import torch


def world() -> tuple[int, int]:
    """(rank, number of processes) of this training: torchrun's RANK and WORLD_SIZE, else (0, 1)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def init_distributed(device: str | torch.device) -> torch.device:
    """Join torchrun's process group when there is one (WORLD_SIZE > 1): NCCL for CUDA, gloo for
    CPU. Returns this process's device (cuda:LOCAL_RANK for CUDA)."""
    import torch.distributed as dist

    device = torch.device(device)
    rank, n = world()
    if n <= 1:
        return device
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        # Left to interpreter exit, gloo's threads can be torn down while joinable and the
        # process aborts ("terminate called without an active exception", SIGABRT) after its
        # work is done: leave the group before exit.
        atexit.register(_leave)
    return device


def _leave() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def is_main() -> bool:
    """Whether this process writes outputs (rank 0, or the only process)."""
    return world()[0] == 0


def barrier() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def broadcast(obj):
    """obj as rank 0 has it, on every rank (itself when there is one process)."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized()):
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def on_main(fn: Callable, *args, **kwargs):
    """fn(*args, **kwargs) on rank 0 alone (what writes outputs), its result (or its exception)
    handed to every rank."""
    if world()[1] <= 1:
        return fn(*args, **kwargs)
    res = err = None
    if is_main():
        try:
            res = fn(*args, **kwargs)
        except Exception as exc:  # raised on every rank, not only here
            err = exc
    res, err = broadcast((res, err))
    if err is not None:
        raise err
    return res
