"""Model FLOPs utilisation: the FLOP/s a matmul reaches in a run's dtype on its device (the
peak), the FLOPs a forward spends, and `--precision auto` (bf16 only where it is faster)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import torch


def peak_flops(precision: str = "fp32", device: str | torch.device = "cpu", n: int = 2048,
               budget_s: float = 1.0) -> float:
    """FLOP/s of an n^3 matrix product in the run's dtype on this device and its threads: the
    peak a run's model FLOPs utilisation is measured against (best of 3, after a warm-up).

    The product grows from 256 towards n only while three products of the next size fit in
    budget_s seconds: where the dtype is slow (bf16 on a CPU without AVX-512 BF16 or AMX runs at
    about 1.4 GFLOP/s, one 2048^3 product taking 12 s) measuring still costs about a second."""
    device = torch.device(device)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32

    def timed(a, b) -> float:
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t = time.perf_counter()
        a @ b
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - t

    g = torch.Generator().manual_seed(0)
    size = 256
    while True:  # grow while three products of the next size fit the budget (8x the work each time)
        a = torch.randn(size, size, generator=g).to(device, dtype)
        b = torch.randn(size, size, generator=g).to(device, dtype)
        timed(a, b)  # warm-up
        best = min(timed(a, b) for _ in range(3))
        if size * 2 > n or 3 * 8 * best > budget_s:
            return 2.0 * size ** 3 / best
        size *= 2


#: (precision, device, threads) -> (FLOP/s, when measured), for recent_peak
_PEAKS: dict[tuple, tuple[float, float]] = {}


def recent_peak(precision: str = "fp32", device: str | torch.device = "cpu", max_age_s: float = 60.0) -> float:
    """peak_flops, measured again only when this process's last measurement for the same dtype,
    device and thread count is older than max_age_s: a run's checkpoints minutes apart each
    measure (the highest reading counts, one taken while another process held the cores reads
    low), while many short runs in one process (a test suite, a pipeline of tiny stages) do not pay
    half a second a checkpoint for it."""
    key = (precision, str(torch.device(device)), torch.get_num_threads())
    now = time.monotonic()
    hit = _PEAKS.get(key)
    if hit is not None and now - hit[1] < max_age_s:
        return hit[0]
    value = peak_flops(precision, device)
    _PEAKS[key] = (value, now)
    return value


def pick_precision(device: str | torch.device = "cpu") -> str:
    """"bf16" where a bf16 matrix product runs at least 1.3x faster than fp32 on this device and
    its threads (AMX Xeons, GPUs), else "fp32" (CPUs without bf16 units, where bf16 is emulated
    and 3-40x slower): what `--precision auto` resolves to, measured in about two seconds."""
    if torch.device(device).type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if peak_flops("bf16", device) > 1.3 * peak_flops("fp32", device) else "fp32"


def resolve_precision(spec: str, device: str | torch.device = "cpu") -> str:
    """spec ("fp32", "bf16" or "auto") as the precision a run records and trains in; "auto" is
    pick_precision's measurement. Refused under torchrun, where every process must train alike
    and each would measure on its own: give fp32 or bf16 there."""
    if spec != "auto":
        return spec
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        raise ValueError("--precision auto measures in each process, which could disagree under torchrun: "
                         "give --precision fp32 or bf16")
    return pick_precision(device)


def forward_flops(fn: Callable[[], object]) -> float:
    """FLOPs that fn() spends in torch operators (torch.utils.flop_counter), run without grad."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        fn()
    return float(counter.get_total_flops())
