"""What one GPU does with mvpdata, in a few minutes: figures for docs/benchmarks.md.

    python scripts/gpu_check.py [--out DIR] [--device cuda] [--quick]

Writes DIR/gpu-check.json and DIR/gpu-check.md (DIR: $OUT, else ./gpu-check):
1. render: the torch render path on the device against the CPU kernel (numba) on the same
   clouds: samples/s of each and the largest difference of their outputs;
2. train mae and train policy steps (forward, backward, AdamW / LAMB) of RVT's network at the
   small, rvt and 3dmvp sizes in bf16 at 220 px: samples/s, peak memory, model FLOPs per sample
   and model FLOPs utilisation against a 2048^3 bf16 matmul on the same device;
3. a short train mae run of the small size on builtin objects: does the loss fall?
--quick (for a CPU check of the script itself): tiny sizes, few steps.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvpdata.configs.models import arch_config  # noqa: E402
from mvpdata.configs.train import MaeConfig  # noqa: E402
from mvpdata.models.mae import MVTMAE  # noqa: E402
from mvpdata.models.rvt import RVTMVT, model_flops  # noqa: E402
from mvpdata.train.flops import forward_flops, peak_flops  # noqa: E402
from mvpdata.train.optim import Lamb  # noqa: E402


def sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def timed(fn, dev, reps: int) -> float:
    fn()
    sync(dev)
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    sync(dev)
    return (time.perf_counter() - t) / reps


def render_check(dev: torch.device, n_clouds: int, points: int, size: int) -> dict:
    from mvpdata.ops.render import render_views

    g = torch.Generator().manual_seed(0)
    xyz = (torch.rand(n_clouds, points, 3, generator=g) * 0.6 + torch.tensor([-0.1, -0.3, 0.75])).float()
    rgb = (torch.rand(n_clouds, points, 3, generator=g) * 255).to(torch.uint8)
    cpu = render_views(xyz, rgb, image_size=size, backend="numba")
    t_cpu = timed(lambda: render_views(xyz, rgb, image_size=size, backend="numba"), torch.device("cpu"), 2)
    xg, cg = xyz.to(dev), rgb.to(dev)
    out = render_views(xg, cg, image_size=size, backend="torch")
    t_dev = timed(lambda: render_views(xg, cg, image_size=size, backend="torch"), dev, 3)
    diff = (out.cpu() - cpu).abs()
    return {"clouds": n_clouds, "points": points, "image_size": size, "cpu_samples_per_s": n_clouds / t_cpu,
            "device_samples_per_s": n_clouds / t_dev, "max_abs_diff": float(diff.max()),
            "mean_abs_diff": float(diff.mean()), "pixels_differing_over_1e-3": float((diff > 1e-3).float().mean())}


def step_check(kind: str, arch: str, dev: torch.device, size: int, batch: int, reps: int, peak: float) -> dict:
    cfg = arch_config(arch, img_size=size)
    torch.manual_seed(0)
    if kind == "mae":
        model = MVTMAE(cfg, MaeConfig(masking="rgb")).to(dev)
        x = torch.randn(batch, 5, 10, size, size, device=dev)
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        fwd = lambda: model(x)["loss"]  # noqa: E731
        flops = 3 * forward_flops(lambda: model(x[:1]))
    else:
        model = RVTMVT(cfg).to(dev)
        x = torch.randn(batch, 5, 10, size, size, device=dev)
        prop, lang = torch.randn(batch, 4, device=dev), torch.randn(batch, 77, 512, device=dev)
        opt = Lamb(model.parameters(), lr=1e-4)
        fwd = lambda: model(x, prop, lang)["trans"].float().logsumexp((-1, -2)).mean()  # noqa: E731
        flops = 3 * model_flops(cfg)

    def step():
        with torch.autocast(dev.type, dtype=torch.bfloat16):
            loss = fwd()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    t = timed(step, dev, reps)
    rate = batch / t
    row = {"kind": kind, "arch": arch, "image_size": size, "batch": batch, "parameters": sum(p.numel() for p in model.parameters()),
           "samples_per_s": rate, "model_flops_per_sample": flops, "mfu": flops * rate / peak}
    if dev.type == "cuda":
        row["peak_memory_gib"] = torch.cuda.max_memory_allocated(dev) / 2 ** 30
    model = opt = None  # frees them (the closures above hold the names)
    if dev.type == "cuda":
        torch.cuda.empty_cache()
    return row


def short_run(dev: torch.device, tmp: Path, quick: bool) -> dict:
    from mvpdata.configs.stages import PointParams, ViewParams
    from mvpdata.configs.train import MaeParams, TrainConfig
    from mvpdata.stages.build_points import build_points
    from mvpdata.stages.render_views import render_views_stage
    from mvpdata.train.mae import train_mae

    uids = ["duck", "mug", "lego", "teddy", "bunny", "jenga", "cube", "sphere"]
    build_points("builtin:pybullet", tmp / "p.zarr", params=PointParams(points=2000 if quick else 20000), uids=uids,
                 progress=False, workers=0 if quick else 4)
    render_views_stage(tmp / "p.zarr", tmp / "v.zarr", params=ViewParams(image_size=44 if quick else 220, renders=2),
                       progress=False)
    steps = 20 if quick else 300
    man = train_mae(tmp / "v.zarr", tmp / "run", params=MaeParams(arch="small", val_fraction=0.0),
                    train=TrainConfig(steps=steps, batch_size=4, lr=5e-4, warmup=10, log_every=10, precision="bf16"),
                    workers=0 if quick else 4, device=str(dev), progress=False)
    rows = [json.loads(x) for x in (tmp / "run" / "log.jsonl").read_text().splitlines() if '"loss"' in x]
    first, last = rows[0]["loss"], float(np.mean([r["loss"] for r in rows[-3:]]))
    return {"steps": steps, "first_logged_loss": first, "last_loss": last, "falls": last < first,
            "samples_per_s": man["summary"]["train_samples_per_s"], "mfu": man["summary"]["mfu"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.environ.get("OUT") or "gpu-check")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    dev = torch.device(a.device)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else platform.processor() or platform.machine()
    res = {"device": name, "torch": torch.__version__, "quick": a.quick}
    t0 = time.perf_counter()
    res["peak_bf16_flops"] = peak = peak_flops("bf16", dev, n=512 if a.quick else 2048)
    res["peak_fp32_flops"] = peak_flops("fp32", dev, n=512 if a.quick else 2048)
    print(f"{name}: matmul peak bf16 {peak / 1e12:.1f} TFLOP/s", flush=True)
    res["render"] = render_check(dev, 2 if a.quick else 16, 20000 if a.quick else 120000, 66 if a.quick else 220)
    print("render:", json.dumps(res["render"]), flush=True)
    res["steps"] = []
    size = 44 if a.quick else 220
    for kind in ("mae", "policy"):
        for arch in (("small",) if a.quick else ("small", "rvt", "3dmvp")):
            if arch == "3dmvp" and size % 10:
                continue
            try:
                row = step_check(kind, arch, dev, size if arch != "3dmvp" else 220, 2 if a.quick else 8, 2 if a.quick else 10, peak)
            except torch.cuda.OutOfMemoryError as exc:  # pragma: no cover
                row = {"kind": kind, "arch": arch, "error": f"out of memory: {exc}"[:200]}
            res["steps"].append(row)
            print("step:", json.dumps(row), flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="gpu-check-"))
    try:
        res["short_run"] = short_run(dev, tmp, a.quick)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("short run:", json.dumps(res["short_run"]), flush=True)
    res["seconds"] = time.perf_counter() - t0
    (out / "gpu-check.json").write_text(json.dumps(res, indent=1))
    lines = [f"# gpu-check on {name} (torch {torch.__version__})", "",
             f"matmul peak: bf16 {res['peak_bf16_flops'] / 1e12:.2f} TFLOP/s, fp32 {res['peak_fp32_flops'] / 1e12:.2f}", "",
             "| render | samples/s | max abs diff vs CPU kernel |", "|---|---|---|",
             f"| CPU kernel (numba) | {res['render']['cpu_samples_per_s']:.2f} | |",
             f"| torch on {a.device} | {res['render']['device_samples_per_s']:.2f} | {res['render']['max_abs_diff']:.2g} |", "",
             "| step | arch | samples/s | peak GiB | GFLOP/sample | MFU |", "|---|---|---|---|---|---|"]
    for r in res["steps"]:
        if "error" in r:
            lines.append(f"| {r['kind']} | {r['arch']} | {r['error']} | | | |")
        else:
            lines.append(f"| {r['kind']} | {r['arch']} | {r['samples_per_s']:.1f} | {r.get('peak_memory_gib', float('nan')):.1f} | "
                         f"{r['model_flops_per_sample'] / 1e9:.1f} | {100 * r['mfu']:.1f}% |")
    sr = res["short_run"]
    lines += ["", f"short train mae run: {sr['steps']} steps, loss {sr['first_logged_loss']:.4f} -> {sr['last_loss']:.4f} "
              f"({'falls' if sr['falls'] else 'DOES NOT FALL'}), {sr['samples_per_s']:.1f} samples/s",
              f"total {res['seconds']:.0f} s"]
    (out / "gpu-check.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
