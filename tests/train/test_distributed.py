"""torchrun: 2 processes (gloo, CPU) of batch B train what one process of batch 2B trains."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import render_views_stage


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    d = tmp_path_factory.mktemp("ddp")
    build_points("builtin:pybullet", d / "p.zarr", params=PointParams(points=500),
                 uids=["duck", "mug", "lego", "teddy"], progress=False)
    render_views_stage(d / "p.zarr", d / "v.zarr", params=ViewParams(image_size=22, renders=2), progress=False)
    return d / "v.zarr"


def _mae(views, out, batch, procs):
    args = ["-m", "mvpdata", "train", "mae", "--views", str(views), "--out", str(out), "--arch", "small",
            "--batch-size", str(batch), "--steps", "4", "--warmup", "1", "--lr", "1e-3", "--log-every", "1",
            "--val-fraction", "0", "--workers", "0", "--quiet"]
    if procs > 1:
        args = ["-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={procs}"] + args
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable] + args, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


@pytest.mark.heavy
def test_two_processes_train_as_one_with_the_doubled_batch(views, tmp_path):
    one = _mae(views, tmp_path / "one", batch=4, procs=1)
    two = _mae(views, tmp_path / "two", batch=2, procs=2)
    l1 = [r["loss"] for r in one if "loss" in r]
    l2 = [r["loss"] for r in two if "loss" in r]
    assert len(l1) == len(l2) == 4
    np.testing.assert_allclose(l2, l1, rtol=1e-4)
    assert l1[-1] < l1[0]  # it learns
    w1 = torch.load(tmp_path / "one" / "encoder.pt", weights_only=True)["state_dict"]
    w2 = torch.load(tmp_path / "two" / "encoder.pt", weights_only=True)["state_dict"]
    for k in w1:
        torch.testing.assert_close(w2[k], w1[k], rtol=1e-3, atol=1e-5)
    man = json.loads((tmp_path / "two" / "manifest.json").read_text())
    assert man["summary"]["processes"] == 2 and man["summary"]["samples_seen"] == 16


def test_the_run_logs_model_flops_utilisation(views, tmp_path):
    from mvpdata.configs.train import MaeParams, TrainConfig
    from mvpdata.train.mae import train_mae

    man = train_mae(views, tmp_path / "m", params=MaeParams(arch="small", val_fraction=0.0),
                    train=TrainConfig(steps=3, batch_size=2, warmup=1, log_every=1), workers=0, progress=False)
    s = man["summary"]
    assert s["model_flops_per_sample"] > 1e6 and s["peak_flops"] > 1e8 and 0 < s["mfu"] < 1.5
    rows = [json.loads(x) for x in (tmp_path / "m" / "log.jsonl").read_text().splitlines()]
    assert all(0 < r["mfu"] < 1.5 for r in rows if "loss" in r)
