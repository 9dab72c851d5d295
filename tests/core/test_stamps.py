"""verify after a clean check rehashes only what changed: a block whose files are the files the
stamp recorded (names, sizes, mtimes; not racily clean) keeps its digest, and damage to any file
is still found."""

import os
import shutil

import pytest

from mvpdata.configs.stages import PointParams
from mvpdata.core import stamps
from mvpdata.core.verify import verify
from mvpdata.stages.build_points import build_points

OLD = 1_600_000_000  # seconds: a time far older than any stamp


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("p") / "points.zarr"
    build_points("builtin:pybullet", out, params=PointParams(points=500, objects_per_shard=2),
                 uids=["duck", "mug", "lego", "teddy", "cube", "random_urdfs/001"], progress=False)
    return out


def _aged(store):
    for root, _, files in os.walk(store):
        for f in files:
            os.utime(os.path.join(root, f), (OLD, OLD))


def test_only_the_changed_block_is_read_again_and_damage_is_found(built, tmp_path):
    store = tmp_path / "points.zarr"
    shutil.copytree(built, store)
    _aged(store)
    first = {}
    assert verify(store, record=True, stats=first) == [] and first["reused"] == 0
    assert stamps.stamp_path(store).is_file() and not (store / ".verified.json").exists()  # beside it, not in it
    again = {}
    assert verify(store, record=True, stats=again) == [] and again == {"hashed": 0, "reused": "all"}
    chunk = sorted(p for p in (store / "xyz").iterdir() if p.name.startswith("c."))[1]
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF  # the same size, a later mtime
    chunk.write_bytes(bytes(data))
    _aged(store)  # even aged, its mtime is not the recorded one
    os.utime(chunk, (OLD + 5, OLD + 5))
    partial = {}
    problems = verify(store, record=True, stats=partial)
    assert any(p.startswith("xyz: content hash") for p in problems)
    assert partial["hashed"] == 1 and partial["reused"] > 0  # one block read, the rest vouched for
    assert verify(store, reuse=False) == problems  # a full check finds the same


def test_a_racily_clean_file_is_hashed_again(built, tmp_path):
    store = tmp_path / "points.zarr"
    shutil.copytree(built, store)
    for root, _, files in os.walk(store):
        for f in files:
            os.utime(os.path.join(root, f))  # written now: within 2 s of the stamp
    assert verify(store, record=True) == []
    st = {}
    assert verify(store, stats=st) == [] and st["reused"] != "all" and st["hashed"] > 0
