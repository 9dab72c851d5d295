"""Render throughput, bytes on disk, and reader throughput for render-views.

Side by side in one process, on 20K-point clouds of the builtin corpus, 5 views at 220 x 220:
  * mvpdata.ops.render.render_views (numba kernel on CPU: discs, K = 5 compositing, ten channels);
  * baseline (a): a plain per-view torch scatter, one point per pixel (z-buffered with
    scatter_reduce amin), no discs, no compositing, RGB + depth only;
  * baseline (b): Open3D's tensor PointCloud.project_to_rgbd_image (pinhole: Open3D has no
    orthographic camera) for each of the five views.
Then the views store: bytes per sample against the naive float32 layout and a plain float16 copy
of the seven varying channels, and the reader's samples/s with 2 DataLoader workers.

    python benchmarks/bench_render.py [--objects 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mvpdata import contract
from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.ops.render import render_views
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store import open_points, open_views

S = contract.IMAGE_SIZE


def plain_scatter(xyz: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
    """Per view: project each point to its nearest pixel and keep the nearest point of each pixel
    (a z-buffer by scatter_reduce "amin", then the colours of the points that won), RGB-D only.

    xyz, rgb (B, N, 3) or (N, 3); returns (B, 5, 4, S, S) or (5, 4, S, S). (An argsort by depth then
    index_put would be slower and is not a z-buffer: index_put with repeated indices keeps an
    unspecified one of them.)"""
    single = xyz.dim() == 2
    if single:
        xyz, rgb = xyz[None], rgb[None]
    b, n, _ = xyz.shape
    cube = (xyz - torch.as_tensor(contract.SCENE_CENTER, dtype=torch.float32)) * contract.CUBE_SCALE
    out = torch.zeros(b, len(contract.VIEWS), 4, S, S)
    base = (torch.arange(b) * S * S)[:, None]
    flat_rgb = rgb.reshape(-1, 3)
    for v, name in enumerate(contract.VIEWS):
        (ax, asg), (bx, bsg), (dx, dsg) = contract.VIEW_AXES[name]
        col = ((1 + asg * cube[..., ax]) * S / 2 - 0.5).round().long().clamp(0, S - 1)
        row = ((1 - bsg * cube[..., bx]) * S / 2 - 0.5).round().long().clamp(0, S - 1)
        depth = (1 - dsg * cube[..., dx]).reshape(-1)
        pix = (base + row * S + col).reshape(-1)
        z = torch.full((b * S * S,), float("inf")).scatter_reduce_(0, pix, depth, "amin")
        near = depth == z[pix]
        img = torch.zeros(4, b * S * S)
        img[:3, pix[near]] = flat_rgb[near].T
        img[3] = torch.where(torch.isinf(z), torch.zeros(()), z)
        out[:, v] = img.view(4, b, S, S).transpose(0, 1)
    return out[0] if single else out


def open3d_projection(clouds_o3d, cams) -> None:

    for pc in clouds_o3d:
        for intr, extr in cams:
            pc.project_to_rgbd_image(S, S, intr, extr, depth_scale=1.0, depth_max=3.0)


def make_cams():
    import open3d as o3d

    f = S / 2 / np.tan(np.deg2rad(30))
    intr = o3d.core.Tensor([[f, 0, S / 2], [0, f, S / 2], [0, 0, 1]], dtype=o3d.core.Dtype.Float64)
    cams = []
    for eye in ([0.2, 0, 2.8], [0.2, 1.7, 1.1], [0.2, -1.7, 1.1], [1.9, 0, 1.1], [-1.5, 0, 1.1]):
        eye = np.array(eye)
        target = contract.SCENE_CENTER
        z = (target - eye) / np.linalg.norm(target - eye)
        up = np.array([0, 0, 1.0]) if abs(z[2]) < 0.9 else np.array([0, 1.0, 0])
        x = np.cross(z, up)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        r = np.stack([x, y, z])
        extr = np.eye(4)
        extr[:3, :3] = r
        extr[:3, 3] = -r @ eye
        cams.append((intr, o3d.core.Tensor(extr, dtype=o3d.core.Dtype.Float64)))
    return cams


def timed(fn, items, n):
    """Samples per second of fn over items; results are dropped as they come, as a training loop
    or a stage does (so that neither side is timed allocating fresh memory for all of them)."""
    t = time.perf_counter()
    for item in items:
        fn(*item)
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    import open3d as o3d

    tmp = Path(tempfile.mkdtemp())
    try:
        uids = [f"random_urdfs/{i:03d}" for i in range(args.objects - 4)] + ["duck", "teddy", "mug", "lego"]
        build_points("builtin:pybullet", tmp / "p.zarr", params=PointParams(points=20000), uids=uids, progress=False)
        pts = open_points(tmp / "p.zarr")
        clouds = [(torch.from_numpy(x), torch.from_numpy(c)) for _, x, c in pts]
        clouds_f = [(x, c.float() / 255) for x, c in clouds]
        o3d_clouds = []
        for x, c in clouds_f:
            pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(x.numpy()))
            pc.point.colors = o3d.core.Tensor(c.numpy())
            o3d_clouds.append(pc)
        cams = make_cams()
        n = len(clouds)
        render_views(*clouds[0])  # compile / load the kernel cache
        batch = 8
        stacked = [(torch.stack([x for x, _ in clouds[i:i + batch]]), torch.stack([c for _, c in clouds[i:i + batch]]))
                   for i in range(0, n - n % batch, batch)]
        stacked_f = [(x, c.float() / 255) for x, c in stacked]
        nb = len(stacked) * batch
        rows = {"mvpdata render_views": [], "(a) plain torch scatter": [], "(b) open3d projection": [],
                f"mvpdata, batches of {batch}": [], f"(a) plain scatter, batches of {batch}": []}
        for _ in range(args.repeats):
            rows["mvpdata render_views"].append(timed(render_views, clouds, n))
            rows["(a) plain torch scatter"].append(timed(plain_scatter, clouds_f, n))
            rows["(b) open3d projection"].append(timed(open3d_projection, [(o3d_clouds, cams)], n))
            rows[f"mvpdata, batches of {batch}"].append(timed(render_views, stacked, nb))
            rows[f"(a) plain scatter, batches of {batch}"].append(timed(plain_scatter, stacked_f, nb))
        print(f"render: {n} clouds of 20000 points, 5 views at {S}x{S}, {torch.get_num_threads()} threads, median of {args.repeats}")
        for group, base_name in ((list(rows)[:3], "(a) plain torch scatter"), (list(rows)[3:], f"(a) plain scatter, batches of {batch}")):
            base = np.median(rows[base_name])
            for name in group:
                sps = np.median(rows[name])
                print(f"  {name:<34} {sps:7.1f} samples/s  {sps * 20000 / 1e6:6.2f} M points/s  {sps / base:5.2f}x {base_name}")

        # bytes on disk
        render_views_stage(tmp / "p.zarr", tmp / "v.zarr", params=ViewParams(renders=1), workers=2, progress=False)
        size = sum(f.stat().st_size for f in (tmp / "v.zarr").rglob("*") if f.is_file() and f.name != "manifest.json")
        per = size / n
        import zarr

        g = zarr.open_group(str(tmp / "f16.zarr"), mode="w")
        arr = g.create_array("v", shape=(n, 5, 7, S, S), dtype="float16", chunks=(1, 5, 7, S, S))
        for i, (x, c) in enumerate(clouds):
            arr[i] = render_views(x, c)[:, :7].numpy().astype(np.float16)
        f16 = sum(f.stat().st_size for f in (tmp / "f16.zarr").rglob("*") if f.is_file()) / n
        naive = 5 * 10 * S * S * 4
        print(f"storage: {per / 1e6:.3f} MB/sample (naive float32 {naive / 1e6:.2f} MB: {naive / per:.0f}x smaller; "
              f"plain float16 of 7 channels, zarr default codec {f16 / 1e6:.3f} MB: {f16 / per:.1f}x smaller); "
              f"400K samples: {per * 4e5 / 1e9:.0f} GB")

        # reader: float32 views from the workers, or the stored form batched and decoded here
        from mvpdata.store.views import decode_batch

        def rate(ds, decode_here: bool) -> float:
            loader = torch.utils.data.DataLoader(ds, batch_size=8, num_workers=2, shuffle=True, persistent_workers=True,
                                                 generator=torch.Generator().manual_seed(0))
            for _ in loader:  # warm the workers and the page cache
                pass
            t = time.perf_counter()
            for _ in range(3):
                for batch in loader:
                    if decode_here:
                        decode_batch(batch, ds.views)
            return 3 * len(ds) / (time.perf_counter() - t)

        full = rate(open_views(tmp / "v.zarr"), False)
        compact = rate(open_views(tmp / "v.zarr", decode=False), False)
        compact_cpu = rate(open_views(tmp / "v.zarr", decode=False), True)
        print(f"reader, 2 DataLoader workers, batches of 8, shuffled: {full:.0f} samples/s decoded in the workers; "
              f"as stored (decode=False): {compact:.0f} samples/s loaded, {compact_cpu:.0f} samples/s with "
              f"decode_batch on this CPU (on a GPU that decode is part of the training step)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
