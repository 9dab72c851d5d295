"""The robot's own scenes as a point-cloud source: fused camera point clouds of collected demos.

Each sample is one camera frame of a demos store (its keyframes, or every Nth camera frame):
the four cameras' depth images unprojected to world points, fused, cropped to the scene bounds,
and `points` of them drawn. The scene stays in the world frame: it already is the workspace.
uid: `task/episode/frame`.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.ops.geometry import GeometryError, PointCloud
from mvpdata.sources.base import Item, LoadError


@functools.lru_cache(maxsize=2)
def _open(path: str):
    import zarr

    root = zarr.open_group(path, mode="r")
    if root.attrs.get("schema") != contract.DEMOS_SCHEMA:
        raise LoadError(f"{path}: not a demos store")
    return root


def items(demos: str | Path, *, every: str | int = "keyframe") -> list[Item]:
    """One Item per chosen camera frame of every successful episode of a demos store."""
    from mvpdata.store.common import read_strings

    path = str(Path(demos).resolve())
    root = _open(path)
    metas = [json.loads(m) for m in read_strings(root["episodes"])]
    cam_frame, cam_ends = root["cam_frame"][:], root["cam_ends"][:]
    keyframes = set(root["keyframe"][:].tolist())
    ep_ends = root["episode_ends"][:]
    out = []
    for e, meta in enumerate(metas):
        if not meta.get("success"):
            continue
        start = int(ep_ends[e - 1]) if e else 0
        c0, c1 = (int(cam_ends[e - 1]) if e else 0), int(cam_ends[e])
        for k, c in enumerate(range(c0, c1)):
            f = int(cam_frame[c])
            if (every == "keyframe" and f in keyframes) or (every != "keyframe" and k % int(every) == 0):
                # RLBench's episode numbers restart in each variation folder
                ep = f"v{meta['variation']}-{meta['index']:04d}" if meta.get("origin") == "rlbench" else f"{meta['index']:04d}"
                out.append(Item(uid=f"{meta['task']}/{ep}/{f - start:05d}", path=path, kind="scene",
                                license="generated", extra={"cam_row": c}))
    return sorted(out, key=lambda it: it.uid)


def scene_cloud(item: Item, params, rng) -> tuple[PointCloud, dict, list[dict], dict]:
    """Fuse one camera frame's four point clouds into exactly params.points world points."""
    import open3d as o3d

    from mvpdata.ops.geometry import unproject

    FAR = contract.CAMERA_FAR

    root = _open(item.path)
    c = item.extra["cam_row"]
    depth, rgb = root["depth"][c], root["rgb"][c]
    intr, extr = root["intrinsics"][c], root["extrinsics"][c]
    xyz = np.concatenate([unproject(depth[v], intr[v], extr[v]).reshape(-1, 3) for v in range(len(depth))])
    col = rgb.reshape(-1, 3)
    keep = contract.in_bounds(xyz) & (depth.reshape(-1) < FAR * 0.99)
    xyz, col = xyz[keep], col[keep]
    if len(xyz) == 0:
        raise GeometryError(f"{item.uid}: no point of the cameras lies inside the scene bounds")
    replace = len(xyz) < params.points
    pick = np.sort(rng.choice(len(xyz), size=params.points, replace=replace))
    xyz, col = xyz[pick].astype(np.float32), col[pick]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(16))
    cloud.orient_normals_towards_camera_location(extr[0][:3, 3].astype(np.float64))
    normals = np.asarray(cloud.normals, dtype=np.float32)
    pc = PointCloud(xyz=xyz, rgb=col.astype(np.uint8), normals=normals)
    return pc, {"yaw": 0.0, "scale": 1.0, "translation": [0.0, 0.0, 0.0]}, [], {"fused_points": int(keep.sum()),
                                                                              "resampled": bool(replace)}
