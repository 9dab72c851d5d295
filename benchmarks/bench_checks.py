"""What does refusing damaged inputs cost? A consumer checks its input store against the store's
manifest before it reads anything (mvpdata.core.outputs.check_input: every output array's content
hash recomputed, mvpdata.core.verify.verify). Side by side in one process, on builtin objects:

  * the check of a point store against render-views of that store (the stage it guards), and
  * the check of the views store against one pass of the views reader over it (what a training
    epoch reads), with 2 DataLoader workers as train mae reads, and
  * the same check where a full one has already vouched for the store's files
    (mvpdata.core.outputs.record_verified: their sizes and mtimes compared, nothing rehashed).

Prints seconds and the check's share. The reader itself does no per-sample check (a sample that
cannot be decompressed is an error naming the store and the sample, at no cost).

    python benchmarks/bench_checks.py [--objects 64] [--points 20000]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import torch

from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.core.outputs import record_verified, unchanged_since_verified
from mvpdata.core.verify import verify
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store.views import collate_stored, open_views


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=64)
    ap.add_argument("--points", type=int, default=20000)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        uids = [f"random_urdfs/{i:03d}" for i in range(args.objects - 4)] + ["duck", "teddy", "mug", "lego"]
        build_points("builtin:pybullet", tmp / "p.zarr", params=PointParams(points=args.points), uids=uids,
                     workers=2, progress=False)
        t = time.perf_counter()
        assert verify(tmp / "p.zarr") == []
        t_check_p = time.perf_counter() - t
        t = time.perf_counter()
        render_views_stage(tmp / "p.zarr", tmp / "v.zarr", params=ViewParams(renders=2), workers=2, progress=False)
        t_render = time.perf_counter() - t - t_check_p  # render_views_stage checks its input itself
        t = time.perf_counter()
        assert verify(tmp / "v.zarr") == []
        t_check_v = time.perf_counter() - t
        time.sleep(2.1)  # a record taken within 2 s of a file's mtime vouches for nothing (racily clean)
        record_verified(tmp / "v.zarr")
        t = time.perf_counter()
        assert unchanged_since_verified(tmp / "v.zarr")
        t_stamp_v = time.perf_counter() - t
        ds = open_views(tmp / "v.zarr", decode=False)
        loader = torch.utils.data.DataLoader(ds, batch_size=3, num_workers=2, collate_fn=collate_stored)
        t = time.perf_counter()
        for _ in loader:
            pass
        t_read = time.perf_counter() - t
        print(f"{args.objects} objects of {args.points} points, 2 renders each ({len(ds)} samples), {torch.get_num_threads()} threads:")
        print(f"  check the point store   {t_check_p:7.2f} s   render-views of it {t_render:7.2f} s   "
              f"check / stage {100 * t_check_p / t_render:5.1f}%")
        print(f"  check the views store   {t_check_v:7.2f} s   one pass of the reader {t_read:7.2f} s   "
              f"check / pass {100 * t_check_v / t_read:5.1f}%")
        print(f"  the same, recorded      {t_stamp_v:7.3f} s   full check {t_check_v:7.2f} s   "
              f"{t_check_v / t_stamp_v:5.0f}x")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
