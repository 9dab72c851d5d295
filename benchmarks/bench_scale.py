"""How the object pipeline's costs grow with the corpus: per-object CPU, bytes, files and memory.

Builds synthetic Objaverse roots (object-paths.json.gz, Sketchfab-shaped annotation shards,
small GLBs under glbs/000-XXX/) of N objects, then, as a 2-task array would, runs every stage as
the `mvpdata` command in its own process and measures it:

  build   build-objaverse --shard 0/2 and 1/2 (CPU of both tasks, per object)
  merge   merge of the 2 shards (wall beside the build's; issue 70 asks for at most half)
  render  render-views of the merged store (1 render, 66 px)
  verify  manifest verify of the points store; show: manifest show
  browse  a site of the merged points and the views store (--sample 6)
  open    opening the points and views stores in Python (their index read)

plus the render term that grows with the store, not the work: rendering the same K samples from
a points store whose index holds 1M objects and from one that holds K.

`--against REV` runs the same commands from another revision of this repository (git archive,
first on PYTHONPATH), interleaved in one run on one machine. CPU is user + system seconds of the
command and its workers (the host may be loaded; wall is printed beside it); RAM is the largest
resident set of any one process of the command.

    python benchmarks/bench_scale.py [--sizes 1000,4000] [--points 1024] [--big-index 1000000] [--against REV]
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RUN = r"""
import json, os, resource, subprocess, sys, time
t = time.perf_counter()
p = subprocess.run(sys.argv[1:], capture_output=True, text=True)
wall = time.perf_counter() - t
r = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": p.returncode, "wall": wall, "cpu": r.ru_utime + r.ru_stime, "rss_mb": r.ru_maxrss / 1024,
                  "err": p.stderr[-800:]}))
"""


def make_root(root: Path, n: int, seed: int = 0) -> Path:
    """An Objaverse root of n objects: random 32-hex uids, 1,000 GLBs a folder, annotations."""
    import trimesh

    rng = np.random.default_rng(seed)
    base = root / "hf-objaverse-v1"
    paths, shards = {}, {}
    glbs = []
    for k in range(4):  # four shapes, so that objects differ
        mesh = trimesh.creation.icosphere(subdivisions=2) if k % 2 else trimesh.creation.box()
        mesh.apply_scale([1.0 + 0.3 * k, 1.0, 1.0 - 0.1 * k])
        glbs.append(mesh.export(file_type="glb"))
    for i in range(n):
        uid = rng.bytes(16).hex()
        folder = f"000-{i // 1000:03d}"
        rel = f"glbs/{folder}/{uid}.glb"
        (base / "glbs" / folder).mkdir(parents=True, exist_ok=True)
        (base / rel).write_bytes(glbs[i % 4])
        paths[uid] = rel
        shards.setdefault(folder, {})[uid] = {"name": f"object {i}", "license": ["by", "by-sa", "cc0"][i % 3],
                                              "faceCount": 12 + i % 300, "vertexCount": 8 + i % 200,
                                              "likeCount": i % 50, "viewCount": 10 * (i % 97),
                                              "tags": [{"name": "thing"}], "categories": [], "description": "x" * 40}
    (base / "metadata").mkdir(parents=True, exist_ok=True)
    for folder, ann in shards.items():
        with gzip.open(base / "metadata" / f"{folder}.json.gz", "wt") as fh:
            json.dump(ann, fh)
    with gzip.open(base / "object-paths.json.gz", "wt") as fh:
        json.dump(paths, fh)
    return root


REPO = Path(__file__).resolve().parents[1]
NEUTRAL = Path(tempfile.gettempdir())  # the commands' working folder: not a checkout, so sys.path[0] holds no mvpdata


def _env(tree: Path | None) -> dict:
    """The tree's mvpdata first on the path (this checkout's when tree is None)."""
    return dict(os.environ, PYTHONPATH=str(tree or REPO))


def measure(args: list[str], tree: Path | None) -> dict:
    out = subprocess.run([sys.executable, "-c", RUN, *args], capture_output=True, text=True, env=_env(tree),
                         cwd=NEUTRAL, check=True)
    res = json.loads(out.stdout)
    if res["rc"] != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{res['err']}")
    return res


def cli(*a) -> list[str]:
    return [sys.executable, "-m", "mvpdata.cli", *map(str, a)]


def tree_stats(path: Path) -> tuple[int, int, int]:
    """(bytes, files, largest folder's entries) under path."""
    size = files = widest = 0
    for folder, dirs, names in os.walk(path):
        widest = max(widest, len(dirs) + len(names))
        for f in names:
            files += 1
            size += os.path.getsize(os.path.join(folder, f))
    return size, files, widest


def manifest_bytes(store: Path) -> int:
    return sum(f.stat().st_size for f in store.iterdir() if f.name in ("manifest.json", "items.parquet", "inputs.parquet"))


OPEN = r"""
import sys, time
from mvpdata.store.points import open_points
from mvpdata.store.views import open_views
t = time.perf_counter(); p = open_points(sys.argv[1]); a = time.perf_counter() - t
t = time.perf_counter(); v = open_views(sys.argv[2]); b = time.perf_counter() - t
print(a, b)
"""


def pipeline(root: Path, n: int, work: Path, tree: Path | None, points: int, sps: int | None) -> dict:
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    row: dict = {}
    build = [measure(cli("build-objaverse", "--source", root, "--out", work / f"points-{i}.zarr", "--points", points,
                         "--workers", 1, "--shard", f"{i}/2", "--quiet"), tree) for i in range(2)]
    row["build"] = {"cpu": sum(b["cpu"] for b in build), "wall": sum(b["wall"] for b in build),
                    "rss_mb": max(b["rss_mb"] for b in build)}
    row["merge"] = measure(cli("merge", work / "points-0.zarr", work / "points-1.zarr", "--out", work / "points.zarr",
                               "--quiet"), tree)
    row["render"] = measure(cli("render-views", "--points", work / "points.zarr", "--out", work / "views.zarr",
                                "--renders", 1, "--image-size", 66, "--workers", 2, "--quiet",
                                *(["--samples-per-shard", sps] if sps else [])), tree)
    row["verify"] = measure(cli("manifest", "verify", work / "points.zarr"), tree)
    row["show"] = measure(cli("manifest", "show", work / "points.zarr"), tree)
    row["browse"] = measure(cli("browse", work / "points.zarr", work / "views.zarr", "--out", work / "site", "--sample", 6,
                                "--quiet"), tree)
    a, b = map(float, subprocess.run([sys.executable, "-c", OPEN, str(work / "points.zarr"), str(work / "views.zarr")],
                                     capture_output=True, text=True, env=_env(tree), cwd=NEUTRAL, check=True).stdout.split())
    row["open"] = {"points_s": a, "views_s": b}
    row["points_manifest_b"] = manifest_bytes(work / "points.zarr") / n
    vb, vf, vw = tree_stats(work / "views.zarr")
    samples = n  # one render an object
    row["views"] = {"files_per_sample": vf / samples, "widest_folder": vw, "bytes_per_sample": vb / samples}
    return row


BIG = r"""
import sys, numpy as np
from pathlib import Path
from mvpdata.core.manifest import array_hash, metadata_hashes, new_manifest, output_record, write_manifest
from mvpdata.store.points import POINT_ARRAYS, create_points_store, finalize_points_store, write_points_group
from mvpdata.ops.geometry import PointCloud
out, n, k, pts = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
b = 1024
create_points_store(out, n_objects=n, points_per_object=pts, objects_per_shard=b, attrs={"stage": "build-objaverse"})
rng = np.random.default_rng(0)
offsets = []
for g in range(-(-n // b)):
    m = min(b, n - g * b)
    if g * b < k:
        clouds = [PointCloud(rng.uniform(-0.1, 0.1, (pts, 3)).astype(np.float32) + np.float32([0.2, 0, 1.0]),
                             rng.integers(0, 255, (pts, 3), dtype=np.uint8), np.tile(np.float32([0, 0, 1]), (pts, 1)))
                  for _ in range(m)]
        offs, _ = write_points_group(out, g, clouds)
    else:  # listed in the index, never written (fill value): the index is what is measured
        offs = [(g * b * pts + j * pts, g * b * pts + (j + 1) * pts) for j in range(m)]
    offsets += offs
uids = [f"{i:032x}" for i in range(n)]
idx = finalize_points_store(out, uids=uids, offsets=np.array(offsets), status=np.ones(n, np.uint8))
import zarr
root = zarr.open_group(str(out), mode="r")
outs = {a: output_record(root[a], array_hash(root[a], pts * b), pts * b) for a in POINT_ARRAYS}
outs.update({a: output_record(root[a], array_hash(v, len(v)), len(v)) for a, v in idx.items()})
man = new_manifest("build-objaverse", {"points": pts}, seed=0)
man.update(outputs=outs, metadata=metadata_hashes(out), identity={"points": pts, "objects_per_shard": b, "synthetic": n})
write_manifest(out, man)
"""


def render_term(work: Path, big: int, k: int, trees: dict) -> dict:
    """CPU of rendering the same k samples from a store indexing `big` objects and one indexing k."""
    made = {}
    for n in (k, big):
        store = work / f"index-{n}.zarr"
        if not store.exists():
            subprocess.run([sys.executable, "-c", BIG, str(store), str(n), str(k), "32"], check=True, env=_env(None),
                           cwd=NEUTRAL)
            # checked once and stamped, as its writer would have: each render's input check then
            # trusts its unchanged files, and what is measured is the work, not a rehash
            time.sleep(2.5)
            subprocess.run(cli("manifest", "verify", store), check=True, env=_env(None), cwd=NEUTRAL, capture_output=True)
        made[n] = store
    out = {}
    for name, tree in trees.items():
        # a first run of a tree compiles its numba kernels and writes its .pyc files (tens of CPU
        # seconds): a warm-up, not measured
        warm = work / f"views-{name}-warm.zarr"
        measure(cli("render-views", "--points", made[k], "--out", warm, "--renders", 1, "--image-size", 66,
                    "--limit", 16, "--workers", 2, "--quiet"), tree)
        shutil.rmtree(warm, ignore_errors=True)
        for n, store in made.items():
            views = work / f"views-{name}-{n}.zarr"
            shutil.rmtree(views, ignore_errors=True)
            r = measure(cli("render-views", "--points", store, "--out", views, "--renders", 1, "--image-size", 66,
                            "--limit", k, "--workers", 2, "--quiet"), tree)
            out[(name, n)] = r
            shutil.rmtree(views, ignore_errors=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1000,4000")
    ap.add_argument("--samples-per-shard", type=int, default=None,
                    help="render-views' shard of samples (default: each tree's own default)")
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--big-index", type=int, default=1_000_000)
    ap.add_argument("--render-k", type=int, default=320)
    ap.add_argument("--against", default=None, help="a git revision to run beside this tree")
    ap.add_argument("--keep", default=None, help="a folder for the roots (kept between runs) instead of a temporary one")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]  # --sizes "": the render term alone
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep or tmp)
        trees: dict[str, Path | None] = {"this tree": None}
        if args.against:
            t = Path(tmp) / "against"
            t.mkdir()
            archive = subprocess.run(["git", "archive", args.against], check=True, capture_output=True, cwd=REPO).stdout
            subprocess.run(["tar", "-x", "-C", str(t)], input=archive, check=True)
            trees[args.against] = t
        print(f"host: {os.cpu_count()} cores; {args.points} points an object, 66 px, 1 render, "
              f"{args.samples_per_shard or 'default'} samples a shard; 2 shard tasks, 1 worker each",
              flush=True)
        head = (f"{'tree':<12} {'N':>6} {'build us/obj':>12} {'merge':>10} {'merge/build':>11} {'render us/obj':>13} "
                f"{'verify us/obj':>13} {'show s':>7} {'browse CPU s':>12} {'open pts/views s':>17} {'manifest B/obj':>14} "
                f"{'views files/sample':>18} {'widest dir':>10} {'RAM MB':>7}")
        rows = []
        for n in sizes:
            root = base / f"objaverse-{n}"
            if not (root / "hf-objaverse-v1" / "object-paths.json.gz").exists():
                make_root(root, n)
            for name, tree in (list(trees.items()) if n % 2 == 0 else list(trees.items())[::-1]):
                r = pipeline(root, n, Path(tmp) / f"work-{n}", tree, args.points, args.samples_per_shard)
                rows.append((name, n, r))
                print(json.dumps({"tree": name, "n": n, **{k: v for k, v in r.items()}}, default=str), flush=True)
        print()
        print(head)
        for name, n, r in rows:
            ram = max(r[k]["rss_mb"] for k in ("build", "merge", "render", "browse"))
            print(f"{name[:12]:<12} {n:>6} {1e6 * r['build']['cpu'] / n:>12.0f} {r['merge']['wall']:>8.1f} s "
                  f"{r['merge']['wall'] / r['build']['wall']:>11.2f} {1e6 * r['render']['cpu'] / n:>13.0f} "
                  f"{1e6 * r['verify']['cpu'] / n:>13.0f} {r['show']['wall']:>7.2f} {r['browse']['cpu']:>12.1f} "
                  f"{r['open']['points_s']:>8.2f}/{r['open']['views_s']:<8.2f} {r['points_manifest_b']:>14.0f} "
                  f"{r['views']['files_per_sample']:>18.3f} {r['views']['widest_folder']:>10} {ram:>7.0f}")
        if args.big_index:
            term = render_term(Path(tmp), args.big_index, args.render_k, trees)
            print()
            print(f"render-views of {args.render_k} samples (32 points, 66 px, 2 workers), CPU s: "
                  f"from a store indexing {args.render_k} objects | indexing {args.big_index:,}")
            for name in trees:
                a, b = term[(name, args.render_k)], term[(name, args.big_index)]
                print(f"  {name[:12]:<12} {a['cpu']:>7.1f} | {b['cpu']:>7.1f}   (x{b['cpu'] / a['cpu']:.2f}; wall "
                      f"{a['wall']:.1f} | {b['wall']:.1f} s)")


if __name__ == "__main__":
    main()
