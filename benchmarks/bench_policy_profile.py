"""Where a train policy step goes at Table 1's recipe, and what each lever does to it, side by side
in one process (docs/benchmarks.md, "train policy step").

    python benchmarks/bench_policy_profile.py [--steps 8] [--batch 8] [--image-size 66] [--arch small]
                                              [--levers channels_last,compile,bf16] [--png out.png]

--levers: each comma-separated entry runs alone; "a+b" runs levers a and b together (e.g.
channels_last+bf16), and "fp32" runs the baseline again (the order's own effect on the timing).

The step is train policy's own, piece by piece, on the same batches of a small real demos store
(collected here: close_jar and open_drawer, 2 episodes each): fusing the four cameras (collate),
augmenting, rendering the five views and embedding the instruction (prepare_batch), the forward
and the loss, the backward, LAMB's step. Each piece is timed; torch.profiler then sorts the
network's own time by operator family (convolutions, matrix products, attention, norms, the
rest), and the network's FLOPs a second (model_flops x 3 a sample: forward and backward) are set
against a 2048^3 matmul's in the same dtype on the same threads (MFU).

Each lever then runs alone from the same initial weights on the same batches: its ms a step, its
ratio to the baseline's, and the largest relative difference of its losses from the baseline's
(float noise is about 1e-6 in fp32; bf16 differs more by nature). --png draws the loss curves.
A lever that cannot run on this host (torch.compile without a compiler) is reported as such.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from mvpdata.configs.stages import DemoParams
from mvpdata.configs.train import PolicyParams, rvt_train_config
from mvpdata.models.rvt import model_flops
from mvpdata.policies.rvt.files import build_policy
from mvpdata.policies.rvt.heads import policy_loss, targets
from mvpdata.policies.rvt.inputs import collate, prepare_batch
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.store.demos import open_demos
from mvpdata.train.flops import peak_flops
from mvpdata.train.optim import make_optimizer

FAMILIES = (("convolution", ("conv", "mkldnn_convolution")), ("matrix products", ("mm", "bmm", "addmm", "matmul",
                                                                                    "linear", "einsum", "baddbmm")),
            ("attention", ("attention", "sdpa", "softmax")), ("norms", ("norm",)))


def family(name: str) -> str:
    low = name.lower()
    for fam, keys in FAMILIES:
        if any(k in low for k in keys):
            return fam
    return "the rest (elementwise, copies, reductions)"


def run(model, opt, batches, params, lever: str, times: dict | None = None) -> list[float]:
    """One training step per batch with lever applied; returns the losses."""
    losses = []
    for step, batch in enumerate(batches):
        t0 = time.perf_counter()
        img, prop, lang, act = prepare_batch(batch, step, 0, params, "cpu")
        t1 = time.perf_counter()
        tgt = targets(act, params.image_size)
        if "bf16" in lever.split("+"):
            with torch.autocast("cpu", dtype=torch.bfloat16):
                loss, _ = policy_loss(model(img, prop, lang), tgt)
        else:
            loss, _ = policy_loss(model(img, prop, lang), tgt)
        t2 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        losses.append(loss.item())
        if times is not None and step > 0:  # the first step warms up
            for k, v in (("augment, render the views, embed", t1 - t0), ("forward and loss", t2 - t1),
                         ("backward", t3 - t2), ("LAMB step", t4 - t3)):
                times[k] += v
    return losses


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--image-size", type=int, default=66)
    ap.add_argument("--arch", default="small")
    ap.add_argument("--levers", default="channels_last,compile,bf16")
    ap.add_argument("--demos", default=None, help="a demos store (else two tasks' are collected here)")
    ap.add_argument("--png", default=None)
    a = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    demos = a.demos
    if demos is None:
        demos = Path(tmp.name) / "demos.zarr"
        collect_demos(["close_jar", "open_drawer"], demos, params=DemoParams(episodes=2), progress=False)
    ds = open_demos(demos)
    params = PolicyParams(arch=a.arch, image_size=a.image_size, augment=False, text="context")
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    batches = [collate([ds[int(i)] for i in rng.choice(len(ds), a.batch)]) for _ in range(a.steps)]
    fuse_ms = 1000 * (time.perf_counter() - t) / a.steps
    cfg = params.network()
    base = build_policy(cfg, seed=0)
    train = rvt_train_config(lr=4e-4, batch_size=a.batch)
    print(f"{torch.get_num_threads()} threads; {a.arch} at {a.image_size} px, batch {a.batch}, {a.steps} steps "
          f"(the first a warm-up); torch {torch.__version__}")

    times: dict[str, float] = defaultdict(float)
    model = copy.deepcopy(base)
    opt = make_optimizer(model, train)
    base_losses = run(model, opt, batches, params, "fp32", times)
    n = a.steps - 1
    step_ms = 1000 * sum(times.values()) / n
    print(f"\nbaseline (fp32): {step_ms:.0f} ms a step, {1000 * a.batch / step_ms:.2f} samples/s; and fusing the cameras "
          f"(collate, in the loader's workers) {fuse_ms:.0f} ms a batch")
    print("| part | ms a step | share |\n|---|---|---|")
    for k, v in times.items():
        print(f"| {k} | {1000 * v / n:.0f} | {100 * v / sum(times.values()):.0f}% |")
    net_s = (times["forward and loss"] + times["backward"]) / n
    flops = 3 * model_flops(cfg) * a.batch
    peak = peak_flops("fp32")
    print(f"network: {flops / 1e9:.1f} GFLOP a step in {1000 * net_s:.0f} ms = {flops / net_s / 1e9:.1f} GFLOP/s; "
          f"2048^3 fp32 matmul {peak / 1e9:.1f} GFLOP/s: MFU {100 * flops / net_s / peak:.0f}% of the network's time, "
          f"{100 * flops / (step_ms / 1000) / peak:.0f}% of the whole step's")

    from torch.profiler import ProfilerActivity, profile

    model = copy.deepcopy(base)
    opt = make_optimizer(model, train)
    run(model, opt, batches[:1], params, "fp32")
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        run(model, opt, batches[1:], params, "fp32")
    fam: dict[str, float] = defaultdict(float)
    for ev in prof.key_averages():
        if ev.key.startswith("aten::") or ev.key.startswith("mkldnn"):
            fam[family(ev.key)] += ev.self_cpu_time_total
    total = sum(fam.values())
    print("\nthe step's operators by family (self time, torch.profiler):\n| family | ms a step | share |\n|---|---|---|")
    for k, v in sorted(fam.items(), key=lambda kv: -kv[1]):
        print(f"| {k} | {v / 1000 / n:.0f} | {100 * v / total:.0f}% |")

    curves = {"fp32 (baseline)": base_losses}
    print("\n| lever | ms a step | vs baseline | largest relative loss difference |\n|---|---|---|---|")
    for lever in [x for x in a.levers.split(",") if x]:
        model = copy.deepcopy(base)
        opt = make_optimizer(model, train)
        net = model
        try:
            parts = lever.split("+")
            if "channels_last" in parts:
                model = model.to(memory_format=torch.channels_last)
                net = model
            if "compile" in parts:
                net = torch.compile(model)
            lt: dict[str, float] = defaultdict(float)
            t = time.perf_counter()
            losses = run(net, opt, batches, params, lever, lt)
            first = time.perf_counter() - t - sum(lt.values())
        except Exception as exc:  # a lever this host cannot run is a finding, not a crash
            print(f"| {lever} | cannot run here: {type(exc).__name__}: {str(exc).splitlines()[0][:120]} | | |")
            continue
        ms = 1000 * sum(lt.values()) / n
        diff = max(abs(x - y) / max(abs(y), 1e-12) for x, y in zip(losses, base_losses))
        extra = f" (first step {first:.0f} s: compiling)" if "compile" in lever.split("+") else ""
        print(f"| {lever} | {ms:.0f}{extra} | {step_ms / ms:.2f}x | {diff:.1e} |")
        curves[lever] = losses
    if a.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
        for k, v in curves.items():
            ax.plot(range(1, len(v) + 1), v, marker="o", ms=3, label=k)
        ax.set_xlabel("step")
        ax.set_ylabel("loss")
        ax.set_title(f"train policy, {a.arch} {a.image_size} px, batch {a.batch}: each lever's losses", fontsize=8)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(a.png)
        print(f"\n{a.png}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
