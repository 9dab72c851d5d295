"""build-objaverse throughput on the 1000 pybullet random_urdfs meshes, beside a baseline.

Baseline (in this process): trimesh.load + trimesh.sample.sample_surface, no colours, no store.
Project: the whole `mvpdata build-objaverse` command as a subprocess (start-up, colours, normals,
filter, normalisation, zarr store, hashes, manifest), with 1 and 2 workers. `--against REV` adds
the same command from another revision of this repository (extracted with git archive, imported
first through PYTHONPATH), interleaved in the same run: is a change slower than what it replaces?

    python benchmarks/bench_build_objaverse.py [--points 20000] [--repeats 2] [--against REV]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from mvpdata.sources import builtin


def baseline(files: list[Path], points: int) -> float:
    t = time.perf_counter()
    for f in files:
        mesh = trimesh.load(f, force="mesh")
        try:
            trimesh.sample.sample_surface(mesh, points)
        except IndexError:  # 168.obj has NaN vertices: nothing to sample
            pass
    return time.perf_counter() - t


def project(n_workers: int, points: int, tmp: Path, tree: Path | None = None) -> float:
    out = tmp / f"bench-{n_workers}.zarr"
    shutil.rmtree(out, ignore_errors=True)
    uids = tmp / "uids.txt"
    uids.write_text("\n".join(f"random_urdfs/{i:03d}" for i in range(1000)))
    cmd = [sys.executable, "-m", "mvpdata.cli", "build-objaverse", "--source", "builtin:pybullet", "--out", str(out),
           "--points", str(points), "--workers", str(n_workers), "--uids", str(uids), "--quiet"]
    # the tree's mvpdata first on the path, run from a folder that is no checkout: `python -m` puts
    # its working folder first on sys.path, ahead of PYTHONPATH, so a run from this repository
    # would import this tree's mvpdata for both sides (as this benchmark did until 2026-12-25)
    env = dict(os.environ, PYTHONPATH=str(tree or Path(__file__).resolve().parents[1]))
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=tmp)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--against", default=None, help="a git revision to time beside this tree")
    args = ap.parse_args()
    root = builtin.data_path() / "random_urdfs"
    files = [root / f"{i:03d}" / f"{i:03d}.obj" for i in range(1000)]
    n = len(files)
    with tempfile.TemporaryDirectory() as tmp:
        rows = {"baseline": [], "mvpdata 1 worker": [], "mvpdata 2 workers": []}
        tree = None
        if args.against:
            tree = Path(tmp) / "against"
            tree.mkdir()
            archive = subprocess.run(["git", "archive", args.against], check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
            rows.update({f"{args.against} 1 worker": [], f"{args.against} 2 workers": []})
        for r in range(args.repeats):  # interleaved, so drifts in machine load hit all alike
            rows["baseline"].append(baseline(files, args.points))
            # the two trees take turns at going first: a warm page cache favours the second
            for t in ([None, tree] if r % 2 == 0 else [tree, None]):
                if t is None:
                    rows["mvpdata 1 worker"].append(project(1, args.points, Path(tmp)))
                    rows["mvpdata 2 workers"].append(project(2, args.points, Path(tmp)))
                elif tree:
                    rows[f"{args.against} 1 worker"].append(project(1, args.points, Path(tmp), tree))
                    rows[f"{args.against} 2 workers"].append(project(2, args.points, Path(tmp), tree))
    base = n / np.median(rows["baseline"])
    print(f"{n} objects, {args.points} points each, median of {args.repeats}")
    for name, times in rows.items():
        ops = n / np.median(times)
        print(f"{name:<20} {ops:7.1f} objects/s  {ops * args.points / 1e6:6.2f} M points/s  ratio {ops / base:4.2f}x")


if __name__ == "__main__":
    main()
