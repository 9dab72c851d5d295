"""Does the views reader keep up with training? train mae's consumption against the reader's supply.

Side by side in one process, on a views store of builtin objects (220 x 220, 5 views):
  * train mae with the "small" configuration (both maskings) on this machine: samples/s of
    optimiser steps, and the share of the step time spent waiting for the loader;
  * the reader alone: 2 DataLoader workers loading the stored form (decode=False) and
    decode_batch in the main process, as the trainer does, batches of 3, shuffled.
Prints supply / consumption (issue 3's goal: at least 10x).

    python benchmarks/bench_train.py [--objects 40] [--steps 30]
"""

from __future__ import annotations

import argparse
import gc
import shutil
import tempfile
import time
from pathlib import Path

import torch

from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.configs.train import MaeConfig, MaeParams, TrainConfig
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store.views import collate_stored, decode_batch, open_views
from mvpdata.train.mae import train_mae


def reader_rate(path: Path, batch: int, rounds: int = 3) -> float:
    ds = open_views(path, decode=False)
    loader = torch.utils.data.DataLoader(ds, batch_size=batch, num_workers=2, shuffle=True, persistent_workers=True,
                                         collate_fn=collate_stored, generator=torch.Generator().manual_seed(0))
    for _ in loader:  # warm the workers and the page cache
        pass
    t = time.perf_counter()
    for _ in range(rounds):
        for b in loader:
            decode_batch(b, ds.views)
    rate = rounds * len(ds) / (time.perf_counter() - t)
    del loader  # its persistent workers stop here, not in a process that training forks later
    gc.collect()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=40)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--batch-size", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        uids = [f"random_urdfs/{i:03d}" for i in range(args.objects - 4)] + ["duck", "teddy", "mug", "lego"]
        build_points("builtin:pybullet", tmp / "p.zarr", params=PointParams(points=20000), uids=uids, progress=False)
        render_views_stage(tmp / "p.zarr", tmp / "v.zarr", params=ViewParams(renders=2), workers=2, progress=False)
        n = len(open_views(tmp / "v.zarr"))
        supply = reader_rate(tmp / "v.zarr", args.batch_size)
        print(f"views store: {n} samples at 220 x 220; reader (2 workers, stored form + decode_batch here, "
              f"batches of {args.batch_size}): {supply:.1f} samples/s")
        for masking, precision in (("rgb", "fp32"), ("all", "fp32"), ("rgb", "bf16")):
            cfg = TrainConfig(steps=args.steps, batch_size=args.batch_size, warmup=5, eval_every=10 ** 6,
                              ckpt_every=10 ** 6, log_every=10, precision=precision)
            man = train_mae(tmp / "v.zarr", tmp / f"run-{masking}-{precision}", params=MaeParams(
                model="small", mae=MaeConfig(masking=masking, decoder_dim=128, decoder_heads=4)),
                train=cfg, workers=2, progress=False)
            s = man["summary"]
            use = s["train_samples_per_s"]
            print(f"train mae, small, masking {masking}, {precision} ({s['parameters'] / 1e6:.1f}M parameters, {torch.get_num_threads()} "
                  f"threads): {use:.2f} samples/s, waiting for data {100 * s['data_wait_fraction']:.1f}% of the time; "
                  f"reader / training = {supply / use:.0f}x")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
