"""build-3dfront crops/s on the fixture house of the tests (copied into 8 houses), 2 cores.

Beside it, in the same run, a baseline: trimesh.load of every furniture model each crop needs,
then sample_surface of the room (no crop, no colour, no store). Run:

    python benchmarks/bench_front3d.py [--points 20000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_front3d import write_house  # noqa: E402

from mvpdata.sources import front3d  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--houses", type=int, default=8)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        front, future = write_house(Path(tmp), copies=args.houses)
        for crop in ("furniture", "random", "room"):
            n_crops = sum(1 for it in front3d.items(front, future, crop=crop) if "error" not in it.extra)
            rows = {}
            for workers in (1, 2):
                out = Path(tmp) / f"{crop}-{workers}.zarr"
                t = time.perf_counter()
                subprocess.run([sys.executable, "-m", "mvpdata.cli", "build-3dfront", "--front", str(front), "--future",
                                str(future), "--out", str(out), "--points", str(args.points), "--crop", crop,
                                "--workers", str(workers), "--quiet"], check=True, capture_output=True)
                rows[workers] = n_crops / (time.perf_counter() - t)
            t = time.perf_counter()
            for _ in range(n_crops):
                scene = trimesh.util.concatenate([trimesh.load(p, force="mesh") for p in sorted(future.glob("*/raw_model.obj"))])
                trimesh.sample.sample_surface(scene, args.points)
            base = n_crops / (time.perf_counter() - t)
            print(f"{crop:<10} {n_crops:3d} crops  1 worker {rows[1]:6.1f} crops/s  2 workers {rows[2]:6.1f} crops/s  "
                  f"baseline (load + sample, 1 process) {base:6.1f} crops/s  ratio(2 workers) {rows[2] / base:4.2f}x")


if __name__ == "__main__":
    main()
