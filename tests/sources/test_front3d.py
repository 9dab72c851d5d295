"""build-3dfront on a small house written in the 3D-FRONT format from pybullet_data meshes."""

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from mvpdata import contract
from mvpdata.cli import main
from mvpdata.core.manifest import read_manifest
from mvpdata.core.verify import verify
from mvpdata.ops.geometry import Y_UP_TO_Z_UP
from mvpdata.sources import builtin, front3d
from mvpdata.store import open_points


def make_future_model(future, jid, src_obj, src_mtl=None, texture=None):
    d = future / jid
    d.mkdir(parents=True)
    text = src_obj.read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("mtllib")]
    if src_mtl is not None:
        mtl = src_mtl.read_text().replace(texture, "texture.png") if texture else src_mtl.read_text()
        (d / "model.mtl").write_text(mtl)
        shutil.copy(src_mtl.parent / texture, d / "texture.png")
        lines.insert(0, "mtllib model.mtl")
    (d / "raw_model.obj").write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def house(tmp_path_factory):
    return write_house(tmp_path_factory.mktemp("front"))


def write_house(root, copies: int = 1):
    """A 3D-FRONT folder with house-a (and copies-1 more like it) plus a broken JSON; and a
    3D-FUTURE folder made from pybullet_data meshes. Returns (front, future)."""
    data = builtin.data_path()
    future = root / "3D-FUTURE-model"
    make_future_model(future, "cube-jid", data / "cube.obj")  # a 1 m cube, [-0.5, 0.5]^3
    make_future_model(future, "duck-jid", data / "duck.obj", data / "duck.mtl", "duckCM.png")
    front = root / "3D-FRONT"
    front.mkdir()
    q90y = [0.0, np.sin(np.pi / 4), 0.0, np.cos(np.pi / 4)]  # 90 degrees about the vertical y axis
    house = {
        "uid": "house-a",
        "furniture": [{"uid": "f-cube", "jid": "cube-jid", "valid": True},
                      {"uid": "f-duck", "jid": "duck-jid", "valid": True},
                      {"uid": "f-gone", "jid": "no-such-model", "valid": True}],
        "mesh": [{"uid": "m-floor", "type": "Floor", "material": "mat-floor",
                  "xyz": [0, 0, 0, 4, 0, 0, 4, 0, 4, 0, 0, 4], "faces": [0, 2, 1, 0, 3, 2], "uv": [0] * 8},
                 {"uid": "m-ceil", "type": "Ceiling", "material": "mat-floor",
                  "xyz": [0, 3, 0, 4, 3, 0, 4, 3, 4, 0, 3, 4], "faces": [0, 1, 2, 0, 2, 3], "uv": [0] * 8}],
        "material": [{"uid": "mat-floor", "texture": "", "color": [200, 40, 40, 255]}],
        "scene": {"room": [{"type": "LivingRoom", "instanceid": "LivingRoom-1", "children": [
            {"ref": "f-cube", "instanceid": "furniture/1", "pos": [1.0, 0.2, 1.5], "rot": q90y, "scale": [0.2, 0.1, 0.3]},
            {"ref": "f-duck", "instanceid": "furniture/2", "pos": [3.0, 0.0, 3.0], "rot": [0, 0, 0, 1], "scale": [0.1, 0.1, 0.1]},
            {"ref": "f-gone", "instanceid": "furniture/3", "pos": [2.0, 0.0, 2.0], "rot": [0, 0, 0, 1], "scale": [1, 1, 1]},
            {"ref": "m-floor", "instanceid": "mesh/1", "pos": [0, 0, 0], "rot": [0, 0, 0, 1], "scale": [1, 1, 1]},
            {"ref": "m-ceil", "instanceid": "mesh/2", "pos": [0, 0, 0], "rot": [0, 0, 0, 1], "scale": [1, 1, 1]},
        ]}]},
    }
    (front / "house-a.json").write_text(json.dumps(house))
    for i in range(1, copies):
        (front / f"house-a{i}.json").write_text(json.dumps(house))
    (front / "broken.json").write_text("{not json")
    return front, future


def test_furniture_lands_where_the_json_says(house):
    front, future = house
    pieces, arch, records, missing = front3d.load_room(str(front / "house-a.json"), str(future), "LivingRoom-1",
                                                       ("floor", "wall"))
    cube = np.concatenate([s.vertices for s in pieces["furniture/1"]])
    # R(rot) @ (v * scale) + pos in the y-up house frame, then turned z-up
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=float)
    expect = ((corners * [0.2, 0.1, 0.3]) @ front3d.quat_matrix([0, np.sin(np.pi / 4), 0, np.cos(np.pi / 4)]).T
              + [1.0, 0.2, 1.5]) @ Y_UP_TO_Z_UP.T
    assert np.allclose(cube.min(0), expect.min(0), atol=1e-6) and np.allclose(cube.max(0), expect.max(0), atol=1e-6)
    # the turn swaps the x and z extents (0.1 and 0.15) in the house frame; z-up puts height on z
    assert np.allclose(cube.max(0) - cube.min(0), [0.3, 0.2, 0.1], atol=1e-6)
    assert len(arch) == 1  # the floor kept, the ceiling dropped by default
    floor = arch[0].vertices
    assert np.allclose(floor[:, 2], 0) and np.allclose(floor.max(0), [4, 0, 0]) and np.allclose(floor.min(0), [0, -4, 0])
    assert any("no-such-model" in m for m in missing)


def test_build_furniture_crops(house, tmp_path):
    front, future = house
    out = tmp_path / "front.zarr"
    res = CliRunner().invoke(main, ["build-3dfront", "--front", str(front), "--future", str(future), "--out", str(out),
                                    "--points", "3000", "--crop", "furniture", "--quiet"])
    assert res.exit_code == 0, res.output
    man = read_manifest(out)
    items = {it["uid"]: it for it in man["items"]}
    assert items["house-a/LivingRoom-1/furniture/1"]["status"] == "ok"
    assert items["house-a/LivingRoom-1/furniture/2"]["status"] == "ok"
    assert "no-such-model" in items["house-a/LivingRoom-1/furniture/3"]["reason"]
    assert "broken house JSON" in items["broken"]["reason"]
    pts = {uid: (x, c) for uid, x, c in open_points(out)}
    xyz, rgb = pts["house-a/LivingRoom-1/furniture/1"]
    assert contract.in_bounds(xyz).all()
    # the crop is centred on the cube, at real scale (1 m crop -> 1 m workspace): the cube spans
    # 0.3 x 0.2 x 0.1 m around the centre, and the floor shows 0.2 m below the cube's centre
    red = (rgb[:, 0] > 150) & (rgb[:, 1] < 100)
    floor_z = xyz[red, 2]
    assert np.allclose(floor_z, contract.SCENE_CENTER[2] - 0.2, atol=1e-4)
    cube_pts = xyz[~red]
    assert np.allclose(cube_pts.max(0) - cube_pts.min(0), [0.3, 0.2, 0.1], atol=0.02)
    assert verify(out) == []


def test_room_and_random_crops(house, tmp_path):
    front, future = house
    items = front3d.items(front, future, crop="random", crops_per_room=3)
    assert [it.uid for it in items if it.uid.startswith("house-a")] == [f"house-a/LivingRoom-1/random-{k}" for k in range(3)]
    from mvpdata.configs.stages import PointParams
    from mvpdata.stages.build_points import build_points

    man = build_points("3dfront", tmp_path / "r.zarr", params=PointParams(points=2000), items=items,
                       source_info={"kind": "3d-front"}, progress=False, stage="build-3dfront")
    assert man["summary"]["ok"] == 3
    room = front3d.items(front, future, crop="room", arch=("floor", "ceiling"))
    man = build_points("3dfront", tmp_path / "room.zarr", params=PointParams(points=2000), items=room,
                       source_info={"kind": "3d-front"}, progress=False, stage="build-3dfront")
    (uid, xyz, rgb), = list(open_points(tmp_path / "room.zarr"))
    assert uid == "house-a/LivingRoom-1/room"
    assert np.isclose(np.ptp(xyz, axis=0).max(), 0.8, atol=1e-3)  # the whole room scaled into the cube
    assert np.isclose(np.ptp(xyz[:, 2]), 0.8 * 3 / 4, atol=1e-3)  # floor to ceiling: 3 m of a 4 m room
