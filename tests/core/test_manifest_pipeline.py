"""manifest_pipeline: a manifest's `pipeline` field read from the file's head (what run and study
read of every output beside a stage's out, to find an equal one), equal to a full parse."""

import json
import os

from mvpdata.core.manifest import manifest_pipeline, new_manifest, write_manifest


def _write(folder, pipeline, items: int, version: int = 2):
    """A manifest of `items` records; version 1 holds them inline, as manifests before the
    records moved to parquet did (hundreds of MB at 800K objects)."""
    from mvpdata.core.manifest import pipeline_context

    token = pipeline_context.set(pipeline)
    try:
        man = new_manifest("build-objaverse", {"points": 500}, seed=0)
    finally:
        pipeline_context.reset(token)
    man["items"] = [{"uid": f"object-{i:06d}", "status": "ok"} for i in range(items)]
    folder.mkdir()
    if version == 1:
        man["manifest_version"] = 1
        (folder / "manifest.json").write_text(json.dumps(man, indent=1) + "\n")
        return folder / "manifest.json"
    return write_manifest(folder, man)


def test_the_field_is_read_from_the_head_of_a_large_manifest_as_a_full_parse_reads_it(tmp_path):
    small = {"stage": "points", "stage_sha256": "ab" * 32, "settings_hash_version": 3, "changes": []}
    m = _write(tmp_path / "big.zarr", small, items=100_000, version=1)
    assert m.stat().st_size > 5_000_000
    assert manifest_pipeline(m) == json.loads(m.read_text())["pipeline"] == small
    # today's manifest of as many items keeps them beside it, and stays small
    m = _write(tmp_path / "new.zarr", small, items=100_000)
    assert m.stat().st_size < 4_000 and (m.parent / "items.parquet").stat().st_size < 1_000_000
    assert manifest_pipeline(m) == small
    # a field longer than the first read (many changes): read on until it closes
    long = dict(small, changes=[{"stage": "points", "key": f"k{i}", "value": "v" * 50} for i in range(3000)])
    m = _write(tmp_path / "long.zarr", long, items=10)
    assert len(json.dumps(long)) > 1 << 17
    assert manifest_pipeline(m) == long
    assert manifest_pipeline(m, limit=1 << 16) is None  # not closed within the limit: not read


def test_no_field_a_link_or_a_fifo_reads_as_none(tmp_path):
    m = _write(tmp_path / "plain.zarr", None, items=3)  # a stage run outside a pipeline
    assert manifest_pipeline(m) is None
    link = tmp_path / "link.json"
    link.symlink_to(_write(tmp_path / "other.zarr", {"stage_sha256": "cd" * 32}, items=1))
    assert manifest_pipeline(link) is None
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    assert manifest_pipeline(fifo) is None  # not waited on
    assert manifest_pipeline(tmp_path / "missing.json") is None
    (tmp_path / "cut.json").write_text('{\n "pipeline": {"stage_sha256": "ab')
    assert manifest_pipeline(tmp_path / "cut.json") is None
