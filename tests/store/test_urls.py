"""Stores at URLs (fsspec): read where they were uploaded, written only to file systems.

`memory://` is fsspec's in-process file system: like an object store, it has no real folders
and no renames, so it stands for s3:// here (nothing may be downloaded in tests)."""

import json

import fsspec
import pytest
import torch
from click.testing import CliRunner
from store_helpers import two_view_stores

from mvpdata.cli import main
from mvpdata.configs.stages import DemoParams, ViewParams
from mvpdata.configs.train import MaeConfig, MaeParams, TrainConfig
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import read_manifest
from mvpdata.core.verify import verify
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store.demos import open_demos
from mvpdata.store.points import open_points
from mvpdata.store.views import open_views
from mvpdata.train.mae import train_mae


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    d = tmp_path_factory.mktemp("url-stores")
    two_view_stores(d)
    return d


@pytest.fixture()
def bucket(local):
    """The stores uploaded to memory://bucket/ (emptied after each test)."""
    fs = fsspec.filesystem("memory")
    for name in ("p-a", "views-a", "views-b"):
        fs.put(str(local / f"{name}.zarr"), f"/bucket/{name}.zarr", recursive=True)
    yield fs
    fs.rm("/bucket", recursive=True)


def test_a_file_url_reads_as_the_local_path(local):
    url = f"file://{local}/views-a.zarr"
    a, b = open_views(url), open_views(local / "views-a.zarr")
    assert len(a) == len(b) == 2 and a.uids == b.uids
    assert torch.equal(a[1]["views"], b[1]["views"])
    assert open_views(f"file://{local}/views-*.zarr").uids == open_views(str(local / "views-*.zarr")).uids
    assert verify(url) == [] and read_manifest(url) == read_manifest(local / "views-a.zarr")
    pts = open_points(f"file://{local}/p-a.zarr")
    assert pts.uids == ["duck", "mug"] and (pts[0][1] == open_points(local / "p-a.zarr")[0][1]).all()


def test_an_object_store_url_is_read_verified_and_damage_found(local, bucket):
    v = open_views("memory://bucket/views-a.zarr")
    assert v.uids == open_views(local / "views-a.zarr").uids
    assert torch.equal(v[0]["views"], open_views(local / "views-a.zarr")[0]["views"])
    assert len(open_views("memory://bucket/views-*.zarr")) == 4
    assert verify("memory://bucket/views-a.zarr") == []
    chunk = next(p for p in bucket.find("/bucket/views-a.zarr/rgb") if not p.endswith("zarr.json"))
    data = bytearray(bucket.cat_file(chunk))
    data[len(data) // 2] ^= 0xFF
    bucket.pipe_file(chunk, bytes(data))
    assert any(p.startswith("rgb:") for p in verify("memory://bucket/views-a.zarr"))
    r = CliRunner().invoke(main, ["manifest", "verify", "memory://bucket/views-*.zarr"])
    assert r.exit_code == 1 and "memory://bucket/views-a.zarr: rgb:" in r.output
    assert "memory://bucket/views-b.zarr: ok" in r.output


def test_train_mae_reads_shards_at_a_url_and_names_them(local, bucket, tmp_path, monkeypatch):
    import mvpdata.configs.models as rvt

    monkeypatch.setitem(rvt.ARCHS, "small", rvt.arch_config("small", attn_dim=32, attn_heads=2, attn_dim_head=16,
                                                            im_channels=8, final_dim=8))
    kw = dict(params=MaeParams(mae=MaeConfig(decoder_dim=16, decoder_heads=2, decoder_depth=1), val_fraction=0.25),
              train=TrainConfig(steps=2, batch_size=2, warmup=1), workers=0, progress=False)
    man = train_mae("memory://bucket/views-*.zarr", tmp_path / "run", **kw)
    assert man["identity"]["views"] == ["memory://bucket/views-a.zarr", "memory://bucket/views-b.zarr"]
    assert [i["path"] for i in man["inputs"]] == [f"memory://bucket/views-{n}.zarr/manifest.json" for n in "ab"]
    local_man = train_mae(str(local / "views-*.zarr"), tmp_path / "run-local", **kw)
    assert man["summary"]["final_loss"] == local_man["summary"]["final_loss"]  # the same bytes in, the same run


def test_render_views_reads_points_at_a_url(local, bucket, tmp_path):
    man = render_views_stage("memory://bucket/p-a.zarr", tmp_path / "v.zarr", params=ViewParams(image_size=22),
                             workers=0, progress=False)
    assert man["outputs"] == read_manifest(local / "views-a.zarr")["outputs"]
    assert man["source"]["path"] == "memory://bucket/p-a.zarr"


def test_demos_at_a_url_read_as_the_local_store(tmp_path):
    collect_demos(["close_jar"], tmp_path / "d.zarr", params=DemoParams(episodes=1, image_size=32, camera_every=40),
                  progress=False)
    a, b = open_demos(f"file://{tmp_path}/d.zarr"), open_demos(tmp_path / "d.zarr")
    assert len(a) == len(b) > 0
    x, y = a[len(a) - 1], b[len(b) - 1]
    assert torch.equal(x["rgb"], y["rgb"]) and torch.equal(x["points"], y["points"]) and x["instruction"] == y["instruction"]


def test_outputs_at_urls_and_missing_urls_are_refused_clearly(local, bucket):
    with pytest.raises(StageError, match="writes its outputs to a local or shared file system"):
        render_views_stage("memory://bucket/p-a.zarr", "memory://bucket/out.zarr", progress=False)
    r = CliRunner().invoke(main, ["render-views", "--points", str(local / "p-a.zarr"), "--out", "s3://bucket/v.zarr"])
    assert r.exit_code != 0 and "s3:/bucket/v.zarr" in r.output and "local or shared file system" in r.output
    with pytest.raises(FileNotFoundError, match="memory://bucket/none.zarr: no such views store"):
        open_views("memory://bucket/none.zarr")
    with pytest.raises(FileNotFoundError, match="no views store matches"):
        open_views("memory://bucket/none-*.zarr")
    r = CliRunner().invoke(main, ["manifest", "show", "--json", "memory://bucket/views-a.zarr"])
    assert r.exit_code == 0 and json.loads(r.output)["stage"] == "render-views"
