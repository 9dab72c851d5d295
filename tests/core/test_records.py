"""A manifest's per-item records in parquet beside it: read back as the dicts they were, checked
against the manifest's sha256, found by verify when damaged, and old manifests that hold them
inline still read."""

import hashlib
import json

import numpy as np
import pytest

from mvpdata.core import records
from mvpdata.core.manifest import manifest_records, new_manifest, read_manifest, write_manifest
from mvpdata.core.verify import verify

ODD = [
    {"uid": "a", "status": "ok", "offsets": [0, 10], "scale": 0.5, "seed": None, "ok": True},
    {"uid": "b", "status": "failed", "reason": "b.glb: KTX2 texture \u2014 no fallback", "seed": 3, "ok": False},
    {"uid": "c", "status": "ok", "offsets": [10, 20], "scale": 1, "nested": {"x": [1, 2], "y": None}},
    {"uid": "d", "status": "ok", "big": 2 ** 70, "tags": [], "mixed": [1, "two"], "reason": None},
    {"uid": "e\x00nul", "status": "ok", "scale": float("nan"), "flag": 1},
    {"uid": "f", "status": "ok", "flag": True, "empty": {}},
]


def _same(a, b) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_records_read_back_as_the_dicts_they_were():
    back = records.read_records(records.to_parquet(ODD))
    assert len(back) == len(ODD)
    for want, got in zip(ODD, back):
        assert _same(want, got), (want, got)
        for k, v in want.items():  # an int stays an int, a bool a bool, a float a float
            assert type(got[k]) is type(v)
    assert records.read_column(records.to_parquet(ODD), "seed") == [None, 3, None, None, None, None]
    assert records.read_records(records.to_parquet(ODD), columns=["uid", "nope"]) == [{"uid": r["uid"]} for r in ODD]
    assert records.read_records(records.to_parquet([])) == []


def test_a_store_keeps_its_records_beside_a_small_manifest(tmp_path):
    store = tmp_path / "s.zarr"
    store.mkdir()
    man = new_manifest("build-objaverse", {"points": 2}, seed=0)
    # Objaverse-shaped: random 32-hex uids, a GLB's path holding its uid, a random sha256
    uids = sorted(hashlib.md5(str(i).encode()).hexdigest() for i in range(2000))
    items = [{"uid": u, "status": "ok", "n_points": 1024, "offsets": [1024 * i, 1024 * (i + 1)], "gltf_extensions": []}
             for i, u in enumerate(uids)]
    inputs = [{"path": f"/data/objaverse/hf-objaverse-v1/glbs/000-{i // 1000:03d}/{u}.glb", "size": 4000 + i * 13 % 977,
               "sha256": hashlib.sha256(u.encode()).hexdigest(), "mtime_ns": 1_700_000_000_000_000_000 + i * 7919,
               "uid": u} for i, u in enumerate(uids)]
    man.update(items=items, inputs=inputs, outputs={"x": {"file": "x.bin", "bytes": 0, "sha256": "0"}})
    write_manifest(store, man)
    assert isinstance(man["items"], list)  # the caller's manifest keeps its lists
    on_disk = json.loads((store / "manifest.json").read_text())
    assert on_disk["manifest_version"] == 2 and on_disk["items"]["rows"] == 2000 and on_disk["inputs"]["file"] == "inputs.parquet"
    per_object = sum(f.stat().st_size for f in store.iterdir()) / 2000
    assert per_object < 100, per_object  # 569 bytes an object as indented JSON (about 93 here)
    assert read_manifest(store)["items"] == items and read_manifest(store)["inputs"] == inputs
    assert read_manifest(store, items=False)["items"]["rows"] == 2000
    header = read_manifest(store, items=False)
    assert manifest_records(header, store, "items", columns=["uid"]) == [{"uid": r["uid"]} for r in items]


def test_damaged_or_missing_record_files_are_named(tmp_path):
    import zarr

    store = tmp_path / "s.zarr"
    root = zarr.open_group(str(store), mode="w", zarr_format=3)
    root.create_array("a", shape=(3,), dtype=np.int64, chunks=(3,))[:] = [1, 2, 3]
    from mvpdata.core.manifest import array_hash, metadata_hashes, output_record

    man = new_manifest("build-objaverse", {}, seed=0)
    man["items"] = [{"uid": "x", "status": "ok"}]
    man["outputs"] = {"a": output_record(root["a"], array_hash(root["a"][:], 3), 3)}
    man["metadata"] = metadata_hashes(store)
    write_manifest(store, man)
    assert verify(store) == []
    (store / "items.parquet").write_bytes(records.to_parquet([{"uid": "y", "status": "ok"}]))
    assert verify(store) == ["items.parquet: sha256 differs from the manifest"]
    with pytest.raises(ValueError, match="items.parquet: sha256 differs"):
        read_manifest(store)
    (store / "items.parquet").unlink()
    assert verify(store) == ["items.parquet: missing from the store (the manifest's items)"]


def test_a_version_1_manifest_holding_its_records_still_reads(tmp_path):
    store = tmp_path / "old.zarr"
    store.mkdir()
    old = {"manifest_version": 1, "stage": "render-views", "items": [{"uid": "duck", "status": "ok"}],
           "inputs": [], "outputs": {}}
    (store / "manifest.json").write_text(json.dumps(old, indent=1))
    assert read_manifest(store) == old
    assert manifest_records(read_manifest(store, items=False), store, "items", columns=["status"]) == [{"status": "ok"}]
