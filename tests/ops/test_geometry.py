"""The maths of build-objaverse on real files: colours as glTF defines them, sampling, normalising."""

import numpy as np
import pytest
import trimesh
from meshes import quad, write_glb, write_textured_obj

from mvpdata import contract
from mvpdata.ops import geometry
from mvpdata.sources.base import load_mesh_file


def _lin(c):
    return geometry.srgb_to_linear_u8(np.array(c, np.uint8))


def test_srgb_round_trip_is_exact_for_every_byte():
    c = np.arange(256, dtype=np.uint8)
    assert np.array_equal(geometry.linear_to_srgb_u8(geometry.srgb_to_linear_u8(c)), c)


def test_glb_texture_times_factor_times_color0(tmp_path):
    v, f, uv = quad()
    tex = np.full((4, 4, 3), (200, 100, 50), np.uint8)
    colors = np.tile([0.5, 1.0, 0.25, 1.0], (4, 1))
    path = write_glb(tmp_path / "a.glb", vertices=v, faces=f, uv=uv, texture=tex, factor=(1.0, 0.5, 1.0, 1.0), colors=colors)
    subs, records = load_mesh_file(path)
    pc = geometry.sample_surface(subs, 500, np.random.default_rng(0))
    expected = geometry.linear_to_srgb_u8(_lin((200, 100, 50)) * np.array([1.0, 0.5, 1.0]) * np.array([0.5, 1.0, 0.25]))
    assert np.all(np.abs(pc.rgb.astype(int) - expected.astype(int)) <= 1)
    assert records[0]["size"] == path.stat().st_size and len(records[0]["sha256"]) == 64


def test_glb_factor_only_gives_the_factor_colour(tmp_path):
    v, f, _ = quad()
    path = write_glb(tmp_path / "f.glb", vertices=v, faces=f, factor=(1.0, 0.0, 0.0, 1.0))
    subs, _ = load_mesh_file(path)
    pc = geometry.sample_surface(subs, 200, np.random.default_rng(0))
    assert np.all(pc.rgb == [255, 0, 0])


def test_texture_lookup_follows_uv_orientation(tmp_path):
    # left half of the image red, right half blue: points with x < 0.5 (u < 0.5) must be red
    v, f, uv = quad()
    tex = np.zeros((16, 16, 3), np.uint8)
    tex[:, :8] = (255, 0, 0)
    tex[:, 8:] = (0, 0, 255)
    tex[:8, :, 1] = 255  # top rows of the image (v near 1) get green as well
    subs, _ = load_mesh_file(write_glb(tmp_path / "t.glb", vertices=v, faces=f, uv=uv, texture=tex))
    pc = geometry.sample_surface(subs, 4000, np.random.default_rng(1))
    x, y = pc.xyz[:, 0], pc.xyz[:, 1]
    # away from the colour edges and from the borders (REPEAT wrapping blends opposite edges there)
    inner = (np.abs(x - 0.5) > 0.1) & (np.abs(y - 0.5) > 0.1) & (np.abs(x - 0.5) < 0.4) & (np.abs(y - 0.5) < 0.4)
    left, top = x < 0.5, y > 0.5
    assert np.all(pc.rgb[inner & left, 0] == 255) and np.all(pc.rgb[inner & ~left, 2] == 255)
    # glTF's uv origin is the image's top-left: v = 0 (here y = 0) samples the top rows
    assert np.all(pc.rgb[inner & ~top, 1] == 255) and np.all(pc.rgb[inner & top, 1] == 0)


def test_obj_map_kd_else_kd(tmp_path):
    subs, records = load_mesh_file(write_textured_obj(tmp_path / "a", "tex", (30, 60, 90), kd=(0.2, 0.2, 0.2)))
    pc = geometry.sample_surface(subs, 300, np.random.default_rng(0))
    assert np.all(np.abs(pc.rgb.astype(int) - [30, 60, 90]) <= 1)  # map_Kd wins over Kd
    assert {r["path"].rsplit("/", 1)[-1] for r in records} == {"tex.obj", "tex.mtl", "tex.png"}
    subs, _ = load_mesh_file(write_textured_obj(tmp_path / "b", "plain", None, kd=(1.0, 0.0, 0.0), with_texture=False))
    pc = geometry.sample_surface(subs, 300, np.random.default_rng(0))
    assert np.all(pc.rgb == [255, 0, 0])


def test_ply_vertex_colours(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=1)
    mesh.visual.vertex_colors = np.tile([10, 200, 30, 255], (len(mesh.vertices), 1))
    mesh.export(tmp_path / "s.ply")
    subs, _ = load_mesh_file(tmp_path / "s.ply")
    pc = geometry.sample_surface(subs, 300, np.random.default_rng(0))
    assert np.all(np.abs(pc.rgb.astype(int) - [10, 200, 30]) <= 1)


def test_multi_node_scene_keeps_every_submesh_with_its_transform(tmp_path):
    scene = trimesh.Scene()
    a = trimesh.creation.box(extents=(1, 1, 1))
    a.visual.face_colors = [255, 0, 0, 255]
    b = trimesh.creation.box(extents=(1, 1, 1))
    b.visual.face_colors = [0, 0, 255, 255]
    scene.add_geometry(a, node_name="a", transform=trimesh.transformations.translation_matrix([10, 0, 0]))
    scene.add_geometry(b, node_name="b", transform=trimesh.transformations.translation_matrix([0, 0, -10]))
    scene.export(tmp_path / "two.glb")
    subs, _ = load_mesh_file(tmp_path / "two.glb")
    assert len(subs) == 2
    pc = geometry.sample_surface(subs, 2000, np.random.default_rng(0))
    near_a = np.linalg.norm(pc.xyz - [10, 0, 0], axis=1) < 1
    near_b = np.linalg.norm(pc.xyz - [0, 0, -10], axis=1) < 1
    assert np.all(near_a | near_b) and 800 < near_a.sum() < 1200  # equal areas: half each
    assert np.all(pc.rgb[near_a] == [255, 0, 0]) and np.all(pc.rgb[near_b] == [0, 0, 255])


def test_sampling_is_area_weighted_exact_count_unit_normals():
    v1, f1, _ = quad(1.0)
    v2, f2, _ = quad(np.sqrt(3.0), z=5.0)
    subs = [geometry.SubMesh(v1.astype(float), f1.astype(np.int64)), geometry.SubMesh(v2.astype(float), f2.astype(np.int64))]
    pc = geometry.sample_surface(subs, 40000, np.random.default_rng(0))
    assert len(pc) == 40000 and pc.xyz.dtype == np.float32 and pc.rgb.dtype == np.uint8
    share = (pc.xyz[:, 2] > 2.5).mean()
    assert abs(share - 0.75) < 0.01
    assert np.allclose(np.linalg.norm(pc.normals, axis=1), 1.0, atol=1e-5)
    assert np.allclose(np.abs(pc.normals[:, 2]), 1.0)
    # points lie on the squares, spread over them
    lo = pc.xyz[pc.xyz[:, 2] < 2.5]
    assert lo[:, :2].min() >= 0 and lo[:, :2].max() <= 1 and abs(lo[:, 0].mean() - 0.5) < 0.02


def test_same_seed_same_points_other_seed_other_points():
    v, f, _ = quad()
    subs = [geometry.SubMesh(v.astype(float), f.astype(np.int64))]
    a = geometry.sample_surface(subs, 100, np.random.default_rng(3))
    b = geometry.sample_surface(subs, 100, np.random.default_rng(3))
    c = geometry.sample_surface(subs, 100, np.random.default_rng(4))
    assert np.array_equal(a.xyz, b.xyz) and not np.array_equal(a.xyz, c.xyz)


def test_normalise_centres_and_fills_the_workspace():
    pc = geometry.PointCloud(xyz=np.array([[0, 0, 0], [4, 2, 1], [1, 1, 1]], np.float32),
                             rgb=np.zeros((3, 3), np.uint8), normals=np.tile([0, 0, 1], (3, 1)).astype(np.float32))
    out, tf = geometry.normalise_into_workspace(pc, fill=0.5)
    lo, hi = out.xyz.min(0), out.xyz.max(0)
    assert np.allclose((lo + hi) / 2, contract.SCENE_CENTER, atol=1e-6)
    assert np.isclose((hi - lo).max(), 0.5 * contract.SCENE_SIZE)
    assert contract.in_bounds(out.xyz).all()


def test_y_up_files_stand_upright():
    # a glTF's +y must become the workspace's +z
    assert np.allclose(geometry.Y_UP_TO_Z_UP @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(geometry.Y_UP_TO_Z_UP @ [0, 0, 1], [0, -1, 0])


@pytest.mark.parametrize("reason,kwargs", [("too many faces", {"max_faces": 10}), ("too few faces", {"min_faces": 10**6}),
                                           ("untextured", {"require_texture": True})])
def test_quality_filter_reasons(reason, kwargs):
    m = trimesh.creation.icosphere(subdivisions=1)
    subs = [geometry.SubMesh(np.asarray(m.vertices), np.asarray(m.faces))]
    with pytest.raises(geometry.GeometryError, match=reason):
        geometry.check_quality(subs, **kwargs)


def test_zero_area_is_rejected():
    subs = [geometry.SubMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]))]
    with pytest.raises(geometry.GeometryError, match="zero surface area"):
        geometry.sample_surface(subs, 10, np.random.default_rng(0))


def test_open3d_voxel_downsampling_evens_density():
    rng = np.random.default_rng(0)
    xyz = np.concatenate([rng.random((5000, 3)) * 0.1, rng.random((500, 3)) * 0.1 + 1.0]).astype(np.float32)
    pc = geometry.PointCloud(xyz=xyz, rgb=np.full((5500, 3), 7, np.uint8), normals=np.tile([0, 0, 1], (5500, 1)).astype(np.float32))
    down = geometry.voxel_downsample(pc, 0.05)
    dense = (down.xyz < 0.5).all(axis=1).sum()
    sparse = (down.xyz > 0.5).all(axis=1).sum()
    # one point per occupied 5 cm voxel: 8 to 27 in each 10 cm cube, whatever its input density (10:1)
    assert 8 <= dense <= 27 and 8 <= sparse <= 27 and dense + sparse == len(down)
    assert np.all(down.rgb == 7) and np.allclose(down.normals, [0, 0, 1])
