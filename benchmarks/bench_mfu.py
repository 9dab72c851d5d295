"""Model FLOPs utilisation of train mae's step, and what stands in its way.

Side by side in one process, on this machine's threads: the peak (a matrix product in each
dtype, 2048^3 unless that dtype is too slow here: mvpdata.train.loop.peak_flops) and train mae's optimiser step (forward, MAE loss,
backward, LAMB; 3D-MVP's batch of 3 at 220 px, 5 views, masking rgb, the paper's decoder) for each
architecture and precision; MFU = model FLOPs a sample (3 x the forward's, FlopCounterMode) x
samples/s / the peak. Then where the step's time goes, by operator family (torch.profiler), for
each architecture in the precision that runs it faster. Random views stand in for a store: the
step's cost does not depend on the pixels. A precision whose peak is under a third of the
other's (bf16 emulated on a CPU without AVX-512 BF16 or AMX) is left out, and said so: its
steps would take hours.

    python benchmarks/bench_mfu.py [--archs small,rvt] [--steps 3] [--batch-size 3] [--size 220]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import torch

from mvpdata.configs.models import arch_config
from mvpdata.configs.train import MaeConfig, TrainConfig
from mvpdata.models.mae import MVTMAE
from mvpdata.train.flops import forward_flops, peak_flops
from mvpdata.train.optim import make_optimizer


def family(name: str) -> str:
    n = name.lower()
    for key, fam in (("conv", "convolution"), ("pad", "padding"), ("attention", "attention"), ("softmax", "attention"),
                     ("mm", "matmul"), ("linear", "matmul"), ("norm", "normalisation"), ("copy", "dtype copies"),
                     ("_to_copy", "dtype copies"), ("relu", "activation"), ("gelu", "activation"), ("lamb", "optimiser"),
                     ("foreach", "optimiser")):
        if key in n:
            return fam
    return "other"


def step_fn(arch: str, size: int, batch: int, precision: str):
    enc = arch_config(arch, img_size=size)
    model = MVTMAE(enc, MaeConfig(masking="rgb"))
    opt = make_optimizer(model, TrainConfig(lr=1e-4, batch_size=batch))
    x = torch.rand(batch, 5, 10, size, size)
    flops = 3 * forward_flops(lambda: model(x[:1]))

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
            loss = model(x)["loss"]
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    return step, flops, sum(p.numel() for p in model.parameters())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--archs", default="small,rvt")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=3)
    ap.add_argument("--size", type=int, default=220)
    a = ap.parse_args()
    peaks = {p: peak_flops(p) for p in ("fp32", "bf16")}
    print(f"{torch.get_num_threads()} threads; peak (matmul): fp32 {peaks['fp32'] / 1e9:.1f} GFLOP/s, "
          f"bf16 {peaks['bf16'] / 1e9:.1f} GFLOP/s")
    precisions = [p for p in ("fp32", "bf16") if peaks[p] * 3 >= max(peaks.values())]
    for p in sorted(set(peaks) - set(precisions)):
        print(f"{p} left out: its matmul runs at {peaks[p] / max(peaks.values()):.3f}x the other's here")
    print("| arch | parameters | GFLOP / sample (step) | precision | s / step | samples / s | GFLOP/s | MFU |")
    print("|---|---|---|---|---|---|---|---|")
    best = {}
    for arch in a.archs.split(","):
        for precision in precisions:
            step, flops, n_par = step_fn(arch, a.size, a.batch_size, precision)
            step()  # warm-up
            t = time.perf_counter()
            for _ in range(a.steps):
                step()
            dt = (time.perf_counter() - t) / a.steps
            rate = a.batch_size / dt
            mfu = flops * rate / peaks[precision]
            print(f"| {arch} | {n_par / 1e6:.1f}M | {flops / 1e9:.0f} | {precision} | {dt:.2f} | {rate:.2f} | "
                  f"{flops * rate / 1e9:.0f} | {100 * mfu:.0f}% |", flush=True)
            if arch not in best or dt < best[arch][1]:
                best[arch] = (precision, dt)
    for arch, (precision, _) in best.items():
        step, _, _ = step_fn(arch, a.size, a.batch_size, precision)
        step()
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            step()
        fams: dict[str, float] = defaultdict(float)
        for ev in prof.key_averages():
            fams[family(ev.key)] += ev.self_cpu_time_total
        total = sum(fams.values())
        shares = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in sorted(fams.items(), key=lambda kv: -kv[1]))
        print(f"{arch} ({precision}), where a step's time goes: {shares}")


if __name__ == "__main__":
    main()
