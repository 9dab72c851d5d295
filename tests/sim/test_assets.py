"""The low-poly Panda: same robot for the physics, far fewer triangles, the same files every build."""

import hashlib

import pybullet as p
import pybullet_data
import pytest

from mvpdata.sim import assets


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    import os

    old = os.environ.get("MVPDATA_CACHE")
    os.environ["MVPDATA_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    try:
        yield assets.panda_urdf()
    finally:
        if old is None:
            del os.environ["MVPDATA_CACHE"]
        else:
            os.environ["MVPDATA_CACHE"] = old


def _load(path):
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(path, useFixedBase=True, physicsClientId=cid)
    return cid, body


def test_same_joints_and_collision_shapes_fewer_triangles(built):
    from pathlib import Path

    import trimesh

    cid_a, a = _load(str(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"))
    cid_b, b = _load(built)
    try:
        n = p.getNumJoints(a, physicsClientId=cid_a)
        assert n == p.getNumJoints(b, physicsClientId=cid_b)
        for j in range(n):
            ia, ib = p.getJointInfo(a, j, physicsClientId=cid_a), p.getJointInfo(b, j, physicsClientId=cid_b)
            assert ia[1:12] == ib[1:12]  # name, type, limits, axis...
            ca = p.getCollisionShapeData(a, j, physicsClientId=cid_a)
            cb = p.getCollisionShapeData(b, j, physicsClientId=cid_b)
            assert [c[2:6] for c in ca] == [c[2:6] for c in cb]
            assert p.getDynamicsInfo(a, j, physicsClientId=cid_a)[:3] == p.getDynamicsInfo(b, j, physicsClientId=cid_b)[:3]
    finally:
        p.disconnect(cid_a)
        p.disconnect(cid_b)
    meshes = sorted((Path(built).parent / "meshes").glob("*.obj"))
    faces = sum(len(trimesh.load(str(m), force="mesh", process=False).faces) for m in meshes)
    assert 5_000 < faces < 102_000 / 4


def test_rebuilding_gives_the_same_files(built, tmp_path):
    from pathlib import Path

    root, _ = assets._source()
    assets._build(root, tmp_path)
    ref = Path(built).parent
    for f in sorted(tmp_path.rglob("*")):
        if f.is_file():
            other = ref / f.relative_to(tmp_path)
            assert hashlib.sha256(f.read_bytes()).digest() == hashlib.sha256(other.read_bytes()).digest(), f.name
