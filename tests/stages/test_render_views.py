"""render-views end to end: point store -> views store, the reader against the renderer, resume."""

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from mvpdata import contract
from mvpdata.cli import main
from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.core.manifest import read_manifest
from mvpdata.core.seeds import item_rng
from mvpdata.core.verify import verify
from mvpdata.ops.geometry import PointCloud
from mvpdata.ops.render import render_views_and_means
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import augment_object, render_sample, render_views_stage
from mvpdata.store import open_points, open_views
from mvpdata.store.points import create_points_store, finalize_points_store, write_points_group

SMALL = ViewParams(image_size=64, renders=2, samples_per_shard=4)


@pytest.fixture(scope="module")
def points(tmp_path_factory):
    uids = tmp_path_factory.mktemp("u") / "uids.txt"
    uids.write_text("duck\nmug\nlego\nrandom_urdfs/001\nrandom_urdfs/002\nteddy\n")
    out = tmp_path_factory.mktemp("p") / "points.zarr"
    build_points("builtin:pybullet", out, params=PointParams(points=3000, objects_per_shard=4),
                 uids=uids.read_text().split(), progress=False)
    return out


@pytest.fixture(scope="module")
def views(points, tmp_path_factory):
    out = tmp_path_factory.mktemp("v") / "views.zarr"
    man = render_views_stage(points, out, params=SMALL, workers=1, progress=False)
    return out, man


def test_reader_matches_the_renderer(points, views):
    out, man = views
    ds = open_views(out)
    assert len(ds) == 12 and man["summary"] == {"samples": 12, "ok": 12, "failed": 0}
    pts = open_points(points)
    for i in (0, 5, 11):
        item = ds[i]
        assert item["views"].shape == (5, 10, 64, 64) and item["views"].dtype == torch.float32
        rec = man["items"][item["index"]]
        uid, xyz, rgb = pts[rec["members"][0]]
        assert uid == item["uid"]
        placed, aug = augment_object(xyz, item_rng(0, uid, item["render"]), SMALL)
        ref, means, ref_filled = render_views_and_means(placed, rgb, image_size=64)
        got = item["views"]
        filled = ref_filled
        assert torch.equal(got[:, 6] > -1, filled)
        assert (got[:, 3:6] - ref[:, 3:6]).abs().max() <= 0.5 / 255 + 1e-6  # RGB stored as uint8
        assert (got[:, 6] - ref[:, 6]).abs().max() < 2 ** -11  # within float16 rounding
        assert torch.equal(got[:, 7:], ref[:, 7:])
        # xyz (xyz_mode "depth"): the pixel centre at the nearest depth, within float16 rounding
        ref_depth = render_views_and_means(placed, rgb, image_size=64)[0]
        from mvpdata.ops.render import render_views

        ref_xyz = render_views(placed, rgb, image_size=64, xyz_mode="depth")[:, :3]
        assert (got[:, :3] - ref_xyz).abs().max() < 2 ** -11
        assert ref_depth.shape == ref.shape


def test_composite_mode_keeps_rvt_xyz(points, tmp_path):
    out = tmp_path / "c.zarr"
    p = ViewParams(image_size=64, renders=1, samples_per_shard=4, xyz_mode="composite")
    render_views_stage(points, out, params=p, limit=2, progress=False)
    item = open_views(out)[1]
    uid, xyz, rgb = open_points(points)[1]
    placed, _ = augment_object(xyz, item_rng(0, uid, 0), p)
    ref, _, _ = render_views_and_means(placed, rgb, image_size=64)
    assert (item["views"][:, :3] - ref[:, :3]).abs().max() < 2 ** -11


def _killed_after_one_unit(points, out):
    """A render of SMALL into out interrupted (KeyboardInterrupt) once its first unit is done."""
    import mvpdata.stages.render_views as rv

    calls = {"n": 0}
    original = rv._process_group

    def dying(unit):
        calls["n"] += 1
        if calls["n"] > 1:
            raise KeyboardInterrupt
        return original(unit)

    rv._process_group = dying
    try:
        with pytest.raises(KeyboardInterrupt):
            render_views_stage(points, out, params=SMALL, workers=1, progress=False)
    finally:
        rv._process_group = original
    return out


def test_same_bytes_for_any_worker_count_and_resume(points, views, tmp_path):
    out, _ = views
    two = tmp_path / "two.zarr"
    render_views_stage(points, two, params=SMALL, workers=2, progress=False)
    ref = {k: v["sha256"] for k, v in read_manifest(out)["outputs"].items()}
    assert {k: v["sha256"] for k, v in read_manifest(two)["outputs"].items()} == ref
    # a half-finished render (ledger of the first group only) resumes to the same bytes
    partial = _killed_after_one_unit(points, tmp_path / "partial.zarr")
    assert len(list((partial / contract.LEDGER_DIR).glob("*.json"))) == 1
    render_views_stage(points, partial, params=SMALL, workers=1, progress=False)
    assert {k: v["sha256"] for k, v in read_manifest(partial)["outputs"].items()} == ref
    assert verify(partial) == []


def test_bad_clouds_are_recorded_not_fatal(tmp_path):
    store = tmp_path / "bad.zarr"
    create_points_store(store, n_objects=3, points_per_object=10, objects_per_shard=4)
    good = PointCloud(xyz=np.tile(contract.SCENE_CENTER, (10, 1)).astype(np.float32) + np.linspace(0, 0.1, 30).reshape(10, 3).astype(np.float32),
                      rgb=np.full((10, 3), 9, np.uint8), normals=np.zeros((10, 3), np.float32))
    nan = PointCloud(xyz=np.full((10, 3), np.nan, np.float32), rgb=good.rgb, normals=good.normals)
    empty = PointCloud(xyz=np.zeros((0, 3), np.float32), rgb=np.zeros((0, 3), np.uint8), normals=np.zeros((0, 3), np.float32))
    offsets, _ = write_points_group(store, 0, [good, nan, empty])
    finalize_points_store(store, uids=["good", "nan", "empty"], offsets=np.array(offsets), status=np.ones(3))
    import zarr

    from mvpdata.core.manifest import array_hash, new_manifest, output_record, write_manifest

    root = zarr.open_group(str(store), mode="r")  # a finished store's manifest: consumers check it
    outputs = {n: output_record(root[n], array_hash(root[n], 64), 64) for n in root.array_keys()}
    write_manifest(store, dict(new_manifest("test", {}, seed=0), outputs=outputs))
    man = render_views_stage(store, tmp_path / "v.zarr", params=ViewParams(image_size=32, samples_per_shard=2), progress=False)
    status = {it["uid"]: it for it in man["items"]}
    assert status["good"]["status"] == "ok"
    assert "outside the scene bounds" in status["nan"]["reason"]
    assert "empty cloud" in status["empty"]["reason"]
    assert [it["uid"] for it in open_views(tmp_path / "v.zarr")] == ["good"]


def test_scenes_stand_on_the_table(points, tmp_path):
    p = ViewParams(image_size=64, objects_per_scene=3, samples_per_shard=2, table_points=2000)
    pts = open_points(points)
    sample, augs = render_sample([pts[0], pts[1], pts[2]], 0, p)
    assert augs.shape == (3, 5)
    man = render_views_stage(points, tmp_path / "s.zarr", params=p, scenes=3, progress=False)
    assert man["summary"]["samples"] == 3
    item = open_views(tmp_path / "s.zarr")[0]
    assert item["uid"].count("+") == 2
    # the front view sees the table plane as a line of filled pixels at the table's height
    table_b = (0.76 - contract.SCENE_CENTER[2]) * contract.CUBE_SCALE
    row = int(round((1 - table_b) * 32 - 0.5))
    front = item["views"][1]
    assert (front[6, row] > -1).float().mean() > 0.9
    assert (front[6, row + 3:] > -1).sum() == 0  # nothing below the table


def test_dataloader_with_two_workers(views):
    out, _ = views
    loader = torch.utils.data.DataLoader(open_views(out), batch_size=4, num_workers=2)
    batches = list(loader)
    assert sum(len(b["uid"]) for b in batches) == 12
    assert batches[0]["views"].shape == (4, 5, 10, 64, 64)


def test_cli_render_and_preview(points, tmp_path):
    out = tmp_path / "cli.zarr"
    r = CliRunner().invoke(main, ["render-views", "--points", str(points), "--out", str(out), "--image-size", "48",
                                  "--renders", "1", "--limit", "2", "--quiet"])
    assert r.exit_code == 0, r.output
    png = tmp_path / "v.png"
    r = CliRunner().invoke(main, ["preview", str(out), "--index", "1", "--out", str(png)])
    assert r.exit_code == 0, r.output
    from PIL import Image

    img = np.asarray(Image.open(png))
    assert img.shape[0] > 96 and img.shape[1] > 5 * 48 and img.std() > 10
    r = CliRunner().invoke(main, ["manifest", "verify", str(out)])
    assert r.exit_code == 0, r.output


def test_the_compiled_decoder_matches_the_torch_one(views):
    import zarr

    from mvpdata.store.views import decode_sample, decode_stored

    ds = open_views(views[0] if isinstance(views, tuple) else views)
    root = zarr.open_group(str(ds.path), mode="r")
    for j in range(min(3, len(ds))):
        rgb, depth = root["rgb"][j], root["depth"][j]
        a = decode_stored(rgb, depth, ds.views)
        b = decode_sample(torch.from_numpy(rgb), torch.from_numpy(depth.astype(np.int32)), None, ds.views)
        assert (a - b).abs().max() < 1e-6
        assert torch.equal(a[:, 6] == -1, b[:, 6] == -1)


def test_compact_items_batched_and_decoded_equal_the_decoded_items(views):
    from mvpdata.store.views import decode_batch

    out, _ = views
    full, compact = open_views(out), open_views(out, decode=False)
    item = compact[2]
    assert item["rgb"].dtype == torch.uint8 and item["depth"].dtype == torch.uint16 and "views" not in item
    loader = torch.utils.data.DataLoader(compact, batch_size=4, num_workers=2)
    batch = next(iter(loader))
    got = decode_batch(batch, compact.views)
    want = torch.stack([full[i]["views"] for i in range(4)])
    assert got.shape == want.shape and (got - want).abs().max() < 1e-6


def test_the_compiled_encoder_matches_its_numpy_statement():
    from mvpdata.store.views import encode_sample, encode_sample_numpy

    rng = np.random.default_rng(5)
    xyz = rng.uniform(-0.25, 0.25, (6000, 3)).astype(np.float32) + contract.SCENE_CENTER.astype(np.float32)
    rgb = rng.integers(0, 256, (6000, 3), dtype=np.uint8)
    views, means, filled = render_views_and_means(xyz, rgb, image_size=96)
    views = views.numpy()
    views[0, 3, 0, :5] = [-0.2, 1.3, 0.5 / 255, 1.5 / 255, 2.5 / 255]  # clipping, and halves (round to even)
    a = encode_sample(views, means.numpy(), filled.numpy(), "depth")
    b = encode_sample_numpy(views, means.numpy(), filled.numpy())
    assert np.array_equal(a["rgb"], b["rgb"]) and np.array_equal(a["depth"], b["depth"])


def test_the_compiled_augmentation_gives_the_bytes_of_its_numpy_statement(points):
    from mvpdata.stages.render_views import augment_numpy

    p = ViewParams(scale_min=0.5, scale_max=1.2)
    clouds = [(uid, xyz) for uid, xyz, _ in list(open_points(points))[:6]]
    with_nan = clouds[0][1].copy()
    with_nan[5, 1] = np.nan
    clouds.append(("nan", with_nan))
    for uid, xyz in clouds:
        for k in range(3):
            a, aug_a = augment_object(xyz, item_rng(3, uid, k), p)
            b, aug_b = augment_numpy(xyz, item_rng(3, uid, k), p)
            assert a.dtype == np.float32 and np.array_equal(a, b, equal_nan=True)
            assert np.array_equal(aug_a, aug_b, equal_nan=True)


def test_reading_many_objects_at_once_gives_what_reading_them_one_by_one_does(points):
    pts = open_points(points)
    want = [2, 0, 1, 5, 3, 3]
    for (u1, x1, c1), i in zip(pts.get_many(want), want):
        u2, x2, c2 = pts[i]
        assert u1 == u2 and np.array_equal(x1, x2) and np.array_equal(c1, c2)


def test_a_render_unit_reads_its_objects_without_the_store_index(points, tmp_path):
    """render-views hands each unit its objects' rows: a worker reads only those, so a unit of 16
    samples costs the same from a store of 1M objects as from one of 10 (the index, uids and
    offsets of every object, is never decoded in a worker)."""
    import shutil

    from mvpdata.store.points import read_spans

    copy = tmp_path / "points.zarr"
    shutil.copytree(points, copy)
    pts = open_points(copy)
    want = [4, 1, 2, 2]
    spans = pts.spans(want)
    expected = pts.get_many(want)
    for name in ("uids", "offsets", "status"):  # a worker that opened the index would fail now
        shutil.rmtree(copy / name)
    got = read_spans(spans)
    assert [u for u, _, _ in got] == [pts.uids[i] for i in want]
    for (u1, x1, c1), (u2, x2, c2) in zip(got, expected):
        assert u1 == u2 and np.array_equal(x1, x2) and np.array_equal(c1, c2)


def test_a_views_store_is_a_few_files_of_whole_shards(points, views, tmp_path):
    """At scale the views store is files, not folders: flat chunk keys (no folder a shard per
    dimension), one file a shard of samples for each image array, and the small per-sample
    arrays (members, aug, render) written once, whole, not a file of 4 rows a unit. Their values
    are the ones each sample was rendered with."""
    import zarr

    out, man = views
    root = zarr.open_group(str(out), mode="r")
    for name in ("rgb", "depth", "members", "aug", "render", "uid", "status"):
        folder = out / name
        assert all(p.is_file() for p in folder.iterdir()), f"{name} holds a folder"
        data = [p for p in folder.iterdir() if p.name != "zarr.json"]
        assert len(data) == (3 if name in ("rgb", "depth") else 1), (name, sorted(p.name for p in data))
    pts = open_points(points)
    for row, rec in enumerate(man["items"]):
        uid = pts.uids[rec["members"][0]]
        _, aug = augment_object(pts[rec["members"][0]][1], item_rng(0, uid, rec["render"]), SMALL)
        assert list(root["members"][row]) == rec["members"] and int(root["render"][row]) == rec["render"]
        assert np.array_equal(root["aug"][row][0], np.float32(aug))
    padded = root["members"][len(man["items"]):]  # 12 samples in 3 units of 4: no padding here
    assert padded.size == 0 or (padded == -1).all()


def test_a_render_left_half_done_by_the_layout_before_resumes_to_the_same_bytes(points, views, tmp_path):
    # before members, aug and render came back with each unit's result, each unit wrote its own
    # rows of them into the store (16-row chunks) and its ledger entry held no "samples": a store
    # half rendered then must finish with the bytes of one rendered at once
    import json

    import zarr

    from mvpdata.store.common import create_array

    out, _ = views
    ref = {k: v["sha256"] for k, v in read_manifest(out)["outputs"].items()}
    partial = _killed_after_one_unit(points, tmp_path / "old.zarr")
    (entry,) = (partial / contract.LEDGER_DIR).glob("*.json")
    result = json.loads(entry.read_text())
    rows = result.pop("samples")
    entry.write_text(json.dumps(result))  # the ledger entry as the layout before wrote it
    root = zarr.open_group(str(partial), mode="r+")
    n, b = root["rgb"].shape[0], SMALL.samples_per_shard
    g = int(entry.stem)
    for name, dtype, fill in (("members", np.int64, -1), ("aug", np.float32, 0), ("render", np.int32, 0)):
        row = np.asarray(rows[name], dtype)
        arr = create_array(root, name, shape=(-(-n // b) * b, *row.shape[1:]), dtype=dtype,
                           chunks=(b, *row.shape[1:]), fill_value=fill)
        arr[g * b:(g + 1) * b] = row.reshape(b, *row.shape[1:])
    render_views_stage(points, partial, params=SMALL, workers=1, progress=False)
    assert {k: v["sha256"] for k, v in read_manifest(partial)["outputs"].items()} == ref
    assert verify(partial) == []
