"""--shard I/N on every stage that makes data, and merge: three shards, merged, equal the build one
machine makes, hash for hash; incomplete, damaged, missing or foreign shards are refused by name."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from mvpdata.configs.stages import DemoParams, PointParams, ViewParams
from mvpdata.core.errors import StageError
from mvpdata.core.verify import verify
from mvpdata.stages.build_points import build_points
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.merge import merge
from mvpdata.stages.render_views import render_views_stage

UIDS = [f"random_urdfs/{i:03d}" for i in range(9)]  # 2, 3 and 4 in the three slices


def _hashes(path) -> dict:
    return {k: v["sha256"] for k, v in json.loads((path / "manifest.json").read_text())["outputs"].items()}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("merge")
    p = PointParams(points=300, objects_per_shard=2)
    build_points("builtin:pybullet", d / "points.zarr", params=p, uids=UIDS, progress=False)
    for i in range(3):
        build_points("builtin:pybullet", d / f"points-{i}.zarr", params=p, uids=UIDS, shard=(i, 3), progress=False)
    v = ViewParams(image_size=22, renders=2, samples_per_shard=4)
    render_views_stage(d / "points.zarr", d / "views.zarr", params=v, progress=False)
    for i in range(3):
        render_views_stage(d / "points.zarr", d / f"views-{i}.zarr", params=v, shard=(i, 3), progress=False)
    return d


def test_sharded_points_merge_into_the_unsharded_build(built, tmp_path):
    sizes = [json.loads((built / f"points-{i}.zarr/manifest.json").read_text())["summary"]["objects"] for i in range(3)]
    assert sum(sizes) == len(UIDS) and all(sizes)  # disjoint slices that cover everything
    man = merge(str(built / "points-*.zarr"), tmp_path / "merged.zarr", progress=False)
    assert _hashes(tmp_path / "merged.zarr") == _hashes(built / "points.zarr")
    assert man["identity"] == json.loads((built / "points.zarr/manifest.json").read_text())["identity"]
    assert verify(tmp_path / "merged.zarr") == []
    # the unsharded command finds the merged store up to date
    again = build_points("builtin:pybullet", tmp_path / "merged.zarr", params=PointParams(points=300, objects_per_shard=2),
                         uids=UIDS, progress=False)
    assert again["created"] == man["created"]


def test_sharded_views_merge_into_the_unsharded_render(built, tmp_path):
    merge([built / f"views-{i}.zarr" for i in (2, 0, 1)], tmp_path / "views.zarr", progress=False)
    assert _hashes(tmp_path / "views.zarr") == _hashes(built / "views.zarr")


def test_sharded_demos_merge_into_the_unsharded_collection(tmp_path):
    p = DemoParams(episodes=3, image_size=32, camera_every=20)
    tasks = ["push_buttons", "close_jar"]  # 6 episodes: 3, 2 and 1 in the three slices
    collect_demos(tasks, tmp_path / "demos.zarr", params=p, progress=False)
    sizes = []
    for i in range(3):
        man = collect_demos(tasks, tmp_path / f"demos-{i}.zarr", params=p, shard=(i, 3), progress=False)
        sizes.append(man["summary"]["episodes"])
    assert sorted(sizes) == [1, 2, 3]
    merge(str(tmp_path / "demos-*.zarr"), tmp_path / "merged.zarr", progress=False)
    assert _hashes(tmp_path / "merged.zarr") == _hashes(tmp_path / "demos.zarr")


def test_refusals_name_the_shard(built, tmp_path):
    parts = [built / f"points-{i}.zarr" for i in range(3)]
    with pytest.raises(StageError, match=r"slices 2/3 missing"):
        merge(parts[:2], tmp_path / "a.zarr", progress=False)
    with pytest.raises(ValueError, match=r"given twice"):
        merge(parts + [parts[0]], tmp_path / "b.zarr", progress=False)
    with pytest.raises(StageError, match=r"different stages"):
        merge(parts + [built / "views-0.zarr"], tmp_path / "c.zarr", progress=False)
    damaged = tmp_path / "points-1.zarr"
    shutil.copytree(parts[1], damaged)
    chunk = next(p for p in sorted((damaged / "xyz").rglob("*")) if p.is_file() and p.name != "zarr.json")
    chunk.write_bytes(b"\0" * chunk.stat().st_size)
    with pytest.raises(StageError, match=rf"{damaged}: damaged shard"):
        merge([parts[0], damaged, parts[2]], tmp_path / "d.zarr", progress=False)
    unfinished = tmp_path / "points-u.zarr"
    shutil.copytree(parts[2], unfinished)
    (unfinished / "manifest.json").unlink()
    with pytest.raises(StageError, match=rf"{unfinished}: unfinished shard"):
        merge([parts[0], parts[1], unfinished], tmp_path / "e.zarr", progress=False)
    other = tmp_path / "other.zarr"
    build_points("builtin:pybullet", other, params=PointParams(points=200, objects_per_shard=2), uids=UIDS,
                 shard=(2, 3), progress=False)
    with pytest.raises(StageError, match=r"not a shard of the same build .* \(differs in points\)"):
        merge([parts[0], parts[1], other], tmp_path / "f.zarr", progress=False)
    r = subprocess.run([sys.executable, "-m", "mvpdata", "merge", str(parts[0]), "--out", str(tmp_path / "g.zarr")],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "slices 1/3, 2/3 missing" in r.stderr


def test_manifest_verify_takes_a_glob(built):
    r = subprocess.run([sys.executable, "-m", "mvpdata", "manifest", "verify", str(built / "points-*.zarr")],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.count("ok, every output matches") == 3
    r = subprocess.run([sys.executable, "-m", "mvpdata", "manifest", "verify", str(built / "nothing-*.zarr")],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "no store matches" in r.stderr
