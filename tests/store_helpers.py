"""What the store tests share: views stores of builtin meshes built apart, to be read as one."""

from __future__ import annotations

from pathlib import Path

from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import render_views_stage


def two_view_stores(d: Path) -> Path:
    """d with p-a.zarr, p-b.zarr (two meshes each, 500 points) and their views at 22 px."""
    for name, uids in (("a", ["duck", "mug"]), ("b", ["lego", "teddy"])):
        build_points("builtin:pybullet", d / f"p-{name}.zarr", params=PointParams(points=500), uids=uids, progress=False)
        render_views_stage(d / f"p-{name}.zarr", d / f"views-{name}.zarr", params=ViewParams(image_size=22), progress=False)
    return d
