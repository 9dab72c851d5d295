"""Is rendering on the fly cheap inside a policy training step?

Side by side in one process: a train policy step on close_jar demonstrations (batch 3, 220 px,
small encoder, on this CPU) split into its parts: fusing the four cameras and the SE(3)
augmentation, rendering the five views of each cloud (render_views, numba), and the model's
forward and backward pass with the optimiser step. Prints ms per step and the renderer's share.

    python benchmarks/bench_policy_step.py [--steps 10]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mvpdata import actions
from mvpdata.models.mvt import model_config
from mvpdata.models.policy import PolicyConfig, tokenize
from mvpdata.stages.collect_demos import DemoParams, collect_demos
from mvpdata.store.demos import open_demos
from mvpdata.train.loop import TrainConfig, make_optimizer, seed_for
from mvpdata.train.policy import _collate, build_policy, policy_loss, render_batch, targets


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        collect_demos(["close_jar"], tmp / "d.zarr", params=DemoParams(episodes=2), workers=2, progress=False)
        ds = open_demos(tmp / "d.zarr")
        model = build_policy(model_config("small"), PolicyConfig(heads=4))
        opt = make_optimizer(model, TrainConfig())
        s = model.encoder.cfg.image_size
        parts = {"fuse + augment": 0.0, "render views": 0.0, "model + optimiser": 0.0}
        points = 0
        for step in range(args.steps + 1):  # step 0 warms up (kernels, allocations)
            idx = [(step * args.batch_size + i) % len(ds) for i in range(args.batch_size)]
            items = [ds[i] for i in idx]
            t0 = time.perf_counter()
            batch = _collate(items)
            xyz, acts = [], []
            for i, (x, a) in enumerate(zip(batch["xyz"], batch["action"].numpy())):
                x, a, _ = actions.augment_se3(x, a, np.random.default_rng(seed_for("aug", 0, step, i)))
                xyz.append(x)
                acts.append(a)
            t1 = time.perf_counter()
            views = render_batch(xyz, batch["rgb"], s, "cpu")
            t2 = time.perf_counter()
            out = model(views, batch["proprio"], tokenize(batch["instruction"]))
            loss, _ = policy_loss(out, targets(torch.from_numpy(np.stack(acts)), s))
            opt.zero_grad()
            loss.backward()
            opt.step()
            t3 = time.perf_counter()
            if step:
                parts["fuse + augment"] += t1 - t0
                parts["render views"] += t2 - t1
                parts["model + optimiser"] += t3 - t2
                points += sum(len(x) for x in xyz)
        total = sum(parts.values())
        print(f"train policy step, batch {args.batch_size}, {s} px, small encoder, {torch.get_num_threads()} threads, "
              f"{points / (args.steps * args.batch_size):.0f} points a cloud, mean of {args.steps} steps:")
        for name, t in parts.items():
            print(f"  {name:<18} {1e3 * t / args.steps:8.1f} ms  {100 * t / total:5.1f}%")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
