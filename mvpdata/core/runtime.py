"""What every room that runs torch shares: the device check (seeds: core.seeds)."""

from __future__ import annotations

import torch


def check_device(device: str | torch.device) -> torch.device:
    """The torch device named by `device`, or ValueError saying why it cannot be used here."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"--device {device!r}: not a device name (cpu, cuda, cuda:1, ...): {exc}") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: no CUDA device is available here (torch.cuda.is_available() is False)")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: only {torch.cuda.device_count()} CUDA device(s) here")
    elif dev.type not in ("cpu", "mps", "xpu"):
        raise ValueError(f"--device {device}: choose cpu or cuda")
    return dev
