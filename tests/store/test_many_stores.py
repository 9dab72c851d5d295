"""Many stores as one data set: shards rendered or collected apart, read and trained on together."""

import json

import pytest
import torch
from store_helpers import two_view_stores

from mvpdata.configs.stages import DemoParams, ViewParams
from mvpdata.configs.train import MaeConfig, MaeParams, TrainConfig
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store.common import expand_stores
from mvpdata.store.demos import open_demos
from mvpdata.store.views import open_views
from mvpdata.train.mae import train_mae


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    d = tmp_path_factory.mktemp("shards")
    two_view_stores(d)
    render_views_stage(d / "p-a.zarr", d / "other-size.zarr", params=ViewParams(image_size=33), progress=False)
    return d


def test_a_glob_or_a_list_opens_shards_as_one_views_dataset(shards):
    many = open_views(str(shards / "views-*.zarr"))
    a, b = open_views(shards / "views-a.zarr"), open_views(shards / "views-b.zarr")
    assert len(many) == len(a) + len(b) == 4 and many.uids == a.uids + b.uids
    assert torch.equal(many[len(a)]["views"], b[0]["views"]) and torch.equal(many[-1]["views"], b[-1]["views"])
    assert open_views([shards / "views-a.zarr", shards / "views-b.zarr"]).uids == many.uids
    with pytest.raises(ValueError, match="image_size 33 differs"):
        open_views([shards / "views-a.zarr", shards / "other-size.zarr"])
    with pytest.raises(FileNotFoundError, match="no views store matches"):
        expand_stores(str(shards / "nothing-*.zarr"), "views store")
    with pytest.raises(ValueError, match="given twice"):
        expand_stores([shards / "views-a.zarr", shards / "views-a.zarr"])


def test_train_mae_on_shards_lists_every_store_in_its_manifest(shards, tmp_path, monkeypatch):
    import mvpdata.configs.models as rvt

    monkeypatch.setitem(rvt.ARCHS, "small", rvt.arch_config("small", attn_dim=32, attn_heads=2, attn_dim_head=16,
                                                            im_channels=8, final_dim=8))
    man = train_mae(str(shards / "views-*.zarr"), tmp_path / "run",
                    params=MaeParams(mae=MaeConfig(decoder_dim=16, decoder_heads=2, decoder_depth=1), val_fraction=0.25),
                    train=TrainConfig(steps=2, batch_size=2, warmup=1), workers=0, progress=False)
    assert [i["path"] for i in man["inputs"]] == [str(shards / f"views-{n}.zarr" / "manifest.json") for n in "ab"]
    assert len(man["identity"]["views"]) == 2 and man["summary"]["val_objects"] == 1


def test_demos_of_two_stores_read_as_one(tmp_path):
    for name, task in (("a", "close_jar"), ("b", "push_buttons")):
        collect_demos([task], tmp_path / f"d-{name}.zarr", params=DemoParams(episodes=1, image_size=32, camera_every=40),
                      progress=False)
    a, b = open_demos(tmp_path / "d-a.zarr"), open_demos(tmp_path / "d-b.zarr")
    many = open_demos(str(tmp_path / "d-*.zarr"))
    assert len(many) == len(a) + len(b) and [e["task"] for e in many.episodes] == ["close_jar", "push_buttons"]
    last = many[len(many) - 1]
    assert last["task"] == "push_buttons" and last["episode"] == 1  # episodes count across the stores
    assert torch.equal(last["action"], b[len(b) - 1]["action"])
    json.dumps(many.attrs)  # the first store's attributes
