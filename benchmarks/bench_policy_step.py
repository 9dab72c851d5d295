"""What does exactness cost? A train policy step of RVT's network at each size, beside the earlier
RVT-like policy, in one process on this machine.

Side by side, on the same batches of rendered close_jar views (batch 3, 220 px): the model's
forward and backward pass with the optimiser step (LAMB, RVT's loss), for the `small` and `rvt`
sizes of RVT's network and, when the repository's history is at hand, the RVT-like policy mvpdata
had before (its "small" encoder plus a 2-layer decoder, AdamW; loaded from git commit 358d138 into
a temporary package), each in fp32 and bf16. Also: rendering the views (render_views) and fusing
plus augmenting, once per batch. Prints ms per step, samples/s, model FLOPs per sample (forward,
mvpdata.models.rvt.model_flops; times 3 for a training step) and the achieved GFLOP/s, next to a
2048^3 matmul's GFLOP/s in the same dtype on the same threads (the peak to compare with).

    python benchmarks/bench_policy_step.py [--steps 3] [--sizes small,rvt] [--no-old]
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mvpdata.configs.models import arch_config
from mvpdata.configs.stages import DemoParams
from mvpdata.configs.train import rvt_train_config
from mvpdata.core.seeds import seed_for
from mvpdata.models.language import hashed_embeddings
from mvpdata.models.rvt import RVTMVT, count_parameters, model_flops
from mvpdata.ops import actions
from mvpdata.policies.rvt.heads import policy_loss, targets
from mvpdata.policies.rvt.inputs import collate, render_batch
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.store.demos import open_demos
from mvpdata.train.optim import make_optimizer

OLD_COMMIT = "358d138"


def matmul_peak(dtype: torch.dtype, n: int = 2048, reps: int = 5) -> float:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    t = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n ** 3 * reps / (time.perf_counter() - t) / 1e9


def old_policy(tmp: Path):
    """The RVT-like policy of commit OLD_COMMIT (models/mvt.py, models/policy.py) as a package."""
    root = Path(__file__).resolve().parents[1]
    pkg = tmp / "oldpolicy"
    pkg.mkdir()
    try:
        for name in ("mvt", "policy"):
            src = subprocess.run(["git", "-C", str(root), "show", f"{OLD_COMMIT}:mvpdata/models/{name}.py"],
                                 capture_output=True, text=True, check=True).stdout
            (pkg / f"{name}.py").write_text(src.replace("from mvpdata.models.mvt import", "from oldpolicy.mvt import")
                                            .replace("from mvpdata.ops.actions import ROT_BINS", "ROT_BINS = 72"))
    except (subprocess.CalledProcessError, FileNotFoundError):
        return None
    (pkg / "__init__.py").write_text("")
    sys.path.insert(0, str(tmp))
    return importlib.import_module("oldpolicy.mvt"), importlib.import_module("oldpolicy.policy")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=3)
    ap.add_argument("--sizes", default="small,rvt")
    ap.add_argument("--no-old", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    b = args.batch_size
    try:
        collect_demos(["close_jar"], tmp / "d.zarr", params=DemoParams(episodes=2), workers=2, progress=False)
        ds = open_demos(tmp / "d.zarr")
        batches, t_fuse, t_render = [], 0.0, 0.0
        for step in range(args.steps + 1):
            items = [ds[(step * b + i) % len(ds)] for i in range(b)]
            t0 = time.perf_counter()
            batch = collate(items)
            xyz, acts = [], []
            for i, (x, a) in enumerate(zip(batch["xyz"], batch["action"].numpy())):
                x, a, _ = actions.augment_se3(x, a, np.random.default_rng(seed_for("aug", 0, step, i)))
                xyz.append(x)
                acts.append(a)
            t1 = time.perf_counter()
            img = render_batch(xyz, batch["rgb"], 220, "cpu")
            t2 = time.perf_counter()
            if step:
                t_fuse += t1 - t0
                t_render += t2 - t1
            batches.append((img, batch["proprio"], hashed_embeddings(batch["instruction"]), batch["instruction"],
                            torch.from_numpy(np.stack(acts))))
        peaks = {"fp32": matmul_peak(torch.float32), "bf16": matmul_peak(torch.bfloat16)}
        print(f"train policy step, batch {b}, 220 px, {torch.get_num_threads()} threads, mean of {args.steps} steps "
              f"after one warm-up; matmul peak fp32 {peaks['fp32']:.0f} GFLOP/s, bf16 {peaks['bf16']:.0f} GFLOP/s")
        print(f"  fuse + augment {1e3 * t_fuse / args.steps:8.1f} ms/step; render views {1e3 * t_render / args.steps:8.1f} ms/step")
        print(f"  {'network':<30} {'params':>8} {'GFLOP/sample':>12} {'precision':>9} {'ms/step':>9} {'samples/s':>9} "
              f"{'GFLOP/s':>8} {'of peak':>7}")
        runs = []
        for size in args.sizes.split(","):
            runs.append((f"RVT's network, {size}", lambda size=size: RVTMVT(arch_config(size)), "rvt",
                         model_flops(arch_config(size))))
        if not args.no_old:
            old = old_policy(tmp)
            if old is not None:
                mvt, pol = old
                runs.append(("earlier RVT-like policy, small",
                             lambda: pol.RVTPolicy(mvt.model_config("small"), pol.PolicyConfig(heads=4)), "old", None))
        for name, make, kind, flops in runs:
            for prec in ("fp32", "bf16"):
                torch.manual_seed(0)
                model = make().train()
                opt = make_optimizer(model, rvt_train_config() if kind == "rvt" else
                                     rvt_train_config(optimizer="adamw", beta2=0.95, weight_decay=0.01))
                elapsed = 0.0
                for step, (img, prop, lang, text, act) in enumerate(batches):
                    t = time.perf_counter()
                    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=prec == "bf16"):
                        if kind == "rvt":
                            loss, _ = policy_loss(model(img, prop, lang), targets(act, 220))
                        else:
                            out = model(img, prop, pol.tokenize(text))
                            tg = targets(act, 220)
                            f = torch.cat([out["rot"].flatten(1), out["grip"], out["collide"]], 1)
                            loss, _ = policy_loss({"trans": out["heatmap"], "feat": f}, tg)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    if step:
                        elapsed += time.perf_counter() - t
                ms = 1e3 * elapsed / args.steps
                sps = b * args.steps / elapsed
                gf = "" if flops is None else f"{flops / 1e9:12.1f}"
                ach = "" if flops is None else f"{3 * flops * sps / 1e9:8.1f} {100 * 3 * flops * sps / 1e9 / peaks[prec]:6.1f}%"
                print(f"  {name:<30} {count_parameters(model) / 1e6:7.1f}M {gf:>12} {prec:>9} {ms:9.0f} {sps:9.2f} {ach}")
                del model, opt
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
