"""RVT's up0 fused (mvpdata.models.rvt.upsample_conv) against as RVT writes it (bilinear
upsampling, then a k x k convolution over the full-resolution image), in one process.

A train policy step of the network alone (forward, a loss over both outputs, backward) on random
views, the same weights both ways, alternating fused and unfused steps so that both see the same
machine; prints the median ms of each, their ratio, and the outputs' largest difference.

    python benchmarks/bench_up0.py [--reps 3] [--sizes small:66:8,rvt:220:3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from mvpdata.configs.models import arch_config
from mvpdata.models.rvt import RVTMVT, model_flops


def step(model: RVTMVT, img, prop, lang) -> float:
    t = time.perf_counter()
    out = model(img, prop, lang)
    (out["trans"].square().mean() + out["feat"].square().mean()).backward()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--sizes", default="small:66:8,rvt:220:3", help="arch:image size:batch, comma-separated")
    a = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| arch | px | batch | GFLOP/sample fwd (as written -> fused) | ms/step as written | ms/step fused | speed-up "
          "| largest difference |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in a.sizes.split(","):
        arch, px, batch = spec.split(":")
        px, batch = int(px), int(batch)
        torch.manual_seed(0)
        cfg = arch_config(arch, img_size=px)
        model = RVTMVT(cfg).train()
        if arch == "rvt":
            model.eval()  # no attention dropout, so that both paths see the same maths
        img, prop, lang = torch.rand(batch, 5, 10, px, px) * 2 - 1, torch.rand(batch, 4), torch.randn(batch, 77, 512)
        with torch.no_grad():
            model.up0.fused = False
            ref = model(img, prop, lang)["trans"]
            model.up0.fused = True
            diff = (model(img, prop, lang)["trans"] - ref).abs().max().item()
        times = {False: [], True: []}
        for fused in (True, False):  # warm-up
            model.up0.fused = fused
            step(model, img, prop, lang)
        for _ in range(a.reps):
            for fused in (False, True):
                model.up0.fused = fused
                times[fused].append(step(model, img, prop, lang))
        plain, fast = statistics.median(times[False]), statistics.median(times[True])
        print(f"| {arch} | {px} | {batch} | {model_flops(cfg, fused=False) / 1e9:.1f} -> {model_flops(cfg) / 1e9:.1f} "
              f"| {1e3 * plain:.0f} | {1e3 * fast:.0f} | {plain / fast:.2f}x | {diff:.1e} (of {ref.abs().max():.1f}) |")


if __name__ == "__main__":
    main()
