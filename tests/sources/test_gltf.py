"""glTF 2.0 read as the specification says: each feature on a small file written here whose right
answer the test computes from the specification (not from the reader), and on real files from the
Khronos glTF sample assets (tests/data/gltf, CC0 / CC-BY 4.0, see LICENSE.md there)."""

from __future__ import annotations

import base64
import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from gltf_writer import Gltf
from PIL import Image

from mvpdata.ops.geometry import sample_surface
from mvpdata.sources.base import LoadError, load_mesh_file

DATA = Path(__file__).parent.parent / "data" / "gltf"
N = 4000

# Four 32x32 blocks of a 64x64 texture, as glTF addresses it: row 0 at the top (v = 0).
BLOCKS = np.array([[[220, 30, 30], [30, 200, 40]], [[40, 60, 230], [240, 220, 20]]], np.uint8)  # [row][col]


def png(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()


def block_texture(alpha_left: int | None = None) -> np.ndarray:
    tex = np.repeat(np.repeat(BLOCKS, 32, axis=0), 32, axis=1)
    if alpha_left is not None:
        a = np.full((64, 64, 1), 255, np.uint8)
        a[:, :32] = alpha_left
        tex = np.concatenate([tex, a], axis=2)
    return tex


def srgb_decode(c):
    c = np.asarray(c, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def srgb_encode(x):
    x = np.clip(np.asarray(x, np.float64), 0, 1)
    return np.rint(255 * np.where(x <= 0.0031308, x * 12.92, 1.055 * x ** (1 / 2.4) - 0.055))


def wrap(t, mode):
    """glTF 2.0 5.26 wrap of a texture coordinate into [0, 1]."""
    if mode == 33071:
        return np.clip(t, 0, 1)
    if mode == 33648:
        m = np.mod(t, 2.0)
        return np.where(m > 1, 2 - m, m)
    return np.mod(t, 1.0)


def quad(g: Gltf, uv_sets: list[np.ndarray], material: int | None, **prim) -> int:
    """A unit quad in z = 0 whose vertex i is at corners[i] (x, y), with the given TEXCOORD_n."""
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    pos = np.concatenate([corners, np.zeros((4, 1), np.float32)], axis=1)
    attrs = {"POSITION": g.accessor(pos)}
    for k, uv in enumerate(uv_sets):
        attrs[f"TEXCOORD_{k}"] = g.accessor(np.asarray(uv, np.float32))
    p = {"attributes": attrs, "indices": g.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint16))}
    if material is not None:
        p["material"] = material
    p.update(prim)
    return g.node(mesh=g.mesh([p]))


def cloud(path: Path, n: int = N):
    subs, records = load_mesh_file(path)
    return sample_surface(subs, n, np.random.default_rng(0)), subs, records


def expected_block_colour(u, v, wrap_s=10497, wrap_t=10497):
    """The block colour at glTF uv (any reals), or None within 2 texels of a block edge."""
    u, v = wrap(u, wrap_s), wrap(v, wrap_t)
    col, row = np.minimum((u * 64).astype(int) // 32, 1), np.minimum((v * 64).astype(int) // 32, 1)
    near = lambda t: np.minimum(np.abs(t * 64 - 32), np.minimum(np.abs(t * 64), np.abs(t * 64 - 64)))  # noqa: E731
    ok = (near(u) > 2) & (near(v) > 2)
    return BLOCKS[row, col], ok


def corner_uv(transform):
    """The uv the quad's corners carry, and a function from a point's (x, y) to its glTF uv."""
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32) * 1.0
    return uv, lambda xy: transform(xy)


# --------------------------------------------------------------------------- textures
@pytest.mark.parametrize("tt", [
    {"offset": [0.5, 0.0]},
    {"scale": [2.0, 3.0]},
    {"rotation": 0.7, "offset": [0.1, 0.2], "scale": [1.5, 0.5]},
])
def test_khr_texture_transform_moves_the_colours_as_the_spec_says(tmp_path, tt):
    g = Gltf()
    tex = g.texture(png(block_texture()))
    mat = g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {
        "index": tex, "extensions": {"KHR_texture_transform": tt}}}})
    quad(g, [np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)], mat)
    g.use("KHR_texture_transform")
    pc, _, records = cloud(g.write(tmp_path / "tt.gltf"))
    # the extension's matrix T x R x S (KHR_texture_transform README), applied to uv = (x, y)
    ox, oy = tt.get("offset", [0, 0])
    r = tt.get("rotation", 0.0)
    sx, sy = tt.get("scale", [1, 1])
    x, y = pc.xyz[:, 0].astype(np.float64), pc.xyz[:, 1].astype(np.float64)
    u = np.cos(r) * sx * x + np.sin(r) * sy * y + ox
    v = -np.sin(r) * sx * x + np.cos(r) * sy * y + oy
    want, ok = expected_block_colour(u, v)
    assert ok.sum() > N / 3
    assert np.abs(pc.rgb[ok].astype(int) - want[ok]).max() <= 1
    assert records[0]["gltf_extensions"] == ["KHR_texture_transform"]


@pytest.mark.parametrize("how", ["texCoord", "transform-texCoord"])
def test_the_texture_reads_the_uv_set_its_texcoord_names(tmp_path, how):
    g = Gltf()
    tex = g.texture(png(block_texture()))
    info = {"index": tex, "texCoord": 1} if how == "texCoord" else \
        {"index": tex, "extensions": {"KHR_texture_transform": {"texCoord": 1}}}
    mat = g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": info}})
    uv0 = np.full((4, 2), 0.25, np.float32)  # all one block: wrong if read
    uv1 = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    quad(g, [uv0, uv1], mat)
    pc, _, _ = cloud(g.write(tmp_path / "uv1.gltf"))
    want, ok = expected_block_colour(pc.xyz[:, 0], pc.xyz[:, 1])
    assert np.abs(pc.rgb[ok].astype(int) - want[ok]).max() <= 1
    assert len({tuple(c) for c in pc.rgb[ok]}) == 4


@pytest.mark.parametrize("wrap_s,wrap_t", [(33648, 33648), (33071, 33071), (33071, 33648), (10497, 33648)])
def test_sampler_wrap_modes(tmp_path, wrap_s, wrap_t):
    g = Gltf()
    tex = g.texture(png(block_texture()), sampler={"wrapS": wrap_s, "wrapT": wrap_t})
    mat = g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}})
    lo, hi = -1.3, 2.1  # uv spans [-1.3, 2.1] across the quad
    uv = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], np.float32)
    quad(g, [uv], mat)
    pc, _, _ = cloud(g.write(tmp_path / "wrap.gltf"))
    u = lo + (hi - lo) * pc.xyz[:, 0].astype(np.float64)
    v = lo + (hi - lo) * pc.xyz[:, 1].astype(np.float64)
    want, ok = expected_block_colour(u, v, wrap_s, wrap_t)
    # clamp's edge texels are exact at any distance: keep the points clamped there too
    assert np.abs(pc.rgb[ok].astype(int) - want[ok]).max() <= 1


def test_texture_times_factor_times_color0_in_linear_light_and_default_white(tmp_path):
    g = Gltf()
    tex = g.texture(png(np.full((4, 4, 3), (200, 100, 50), np.uint8)))
    mat = g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex},
                                                        "baseColorFactor": [0.5, 1.0, 0.25, 1.0]}})
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], np.float32)
    color = np.array([[65535, 32768, 65535, 65535]] * 3, np.uint16)  # normalized uint16 COLOR_0
    p1 = {"attributes": {"POSITION": g.accessor(pos), "TEXCOORD_0": g.accessor(np.zeros((3, 2), np.float32)),
                         "COLOR_0": g.accessor(color, normalized=True)}, "material": mat}
    p2 = {"attributes": {"POSITION": g.accessor((pos + [0, 0, 1]).astype(np.float32))}}  # no material: glTF's default, white
    g.node(mesh=g.mesh([p1, p2]))
    pc, _, _ = cloud(g.write(tmp_path / "c.glb"))
    lit = pc.xyz[:, 2] < 0.5
    want = srgb_encode(srgb_decode([200, 100, 50]) * [0.5, 1.0, 0.25] * [1.0, 32768 / 65535, 1.0])
    assert np.abs(pc.rgb[lit].astype(int) - want).max() <= 1
    assert (pc.rgb[~lit] == 255).all()


def test_spec_gloss_diffuse_is_the_base_colour(tmp_path):
    g = Gltf()
    tex = g.texture(png(np.full((4, 4, 3), (10, 200, 120), np.uint8)))
    mat = g.add("materials", {"extensions": {"KHR_materials_pbrSpecularGlossiness": {
        "diffuseFactor": [1.0, 0.5, 1.0, 1.0], "diffuseTexture": {"index": tex}}}})
    quad(g, [np.zeros((4, 2), np.float32)], mat)
    g.use("KHR_materials_pbrSpecularGlossiness", required=True)
    pc, _, _ = cloud(g.write(tmp_path / "sg.gltf"))
    want = srgb_encode(srgb_decode([10, 200, 120]) * [1.0, 0.5, 1.0])
    assert np.abs(pc.rgb.astype(int) - want).max() <= 1


@pytest.mark.parametrize("mode,cutoff,left", [("MASK", None, 100), ("MASK", 0.2, 0), ("BLEND", None, 0)])
def test_alpha_cut_away_surface_has_no_points(tmp_path, mode, cutoff, left):
    g = Gltf()
    # clamped: with REPEAT, bilinear filtering at u = 0 would blend in the right edge's alpha
    tex = g.texture(png(block_texture(alpha_left=left)), sampler={"wrapS": 33071, "wrapT": 33071})
    m = {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}, "alphaMode": mode}
    if cutoff is not None:
        m["alphaCutoff"] = cutoff
    quad(g, [np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)], g.add("materials", m))
    pc, _, _ = cloud(g.write(tmp_path / "mask.gltf"))
    assert len(pc) == N
    x = pc.xyz[:, 0]
    assert (x > 0.5 - 1 / 64).all()  # the left half's alpha (100/255 or 0) is below the cutoff
    # the kept half is sampled evenly: about half the points in each quarter of it
    assert 0.4 < np.mean(x < 0.75) < 0.6


def test_blend_keeps_translucent_surface(tmp_path):
    g = Gltf()
    tex = g.texture(png(block_texture(alpha_left=60)))
    m = {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}, "alphaMode": "BLEND"}
    quad(g, [np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)], g.add("materials", m))
    pc, _, _ = cloud(g.write(tmp_path / "blend.gltf"))
    assert 0.45 < np.mean(pc.xyz[:, 0] < 0.5) < 0.55


def test_percent_encoded_uri_is_decoded_and_the_texture_is_an_input(tmp_path):
    (tmp_path / "my tex.png").write_bytes(png(np.full((4, 4, 3), (0, 128, 255), np.uint8)))
    g = Gltf()
    tex = g.texture(uri="my%20tex.png")
    quad(g, [np.zeros((4, 2), np.float32)], g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}}))
    pc, _, records = cloud(g.write(tmp_path / "uri.gltf"))
    assert (np.abs(pc.rgb.astype(int) - [0, 128, 255]) <= 1).all()
    assert [Path(r["path"]).name for r in records] == ["uri.gltf", "my tex.png"]


# --------------------------------------------------------------------------- refusals
def _textured(tmp_path, **tex_fields) -> Gltf:
    g = Gltf()
    tex = g.add("textures", tex_fields)
    quad(g, [np.zeros((4, 2), np.float32)], g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}}))
    return g


def test_a_missing_texture_is_refused_not_built_white(tmp_path):
    g = _textured(tmp_path, source=0)
    g.doc["images"] = [{"uri": "gone.png"}]
    path = g.write(tmp_path / "m.gltf")
    with pytest.raises(LoadError, match=r"m\.gltf: missing file .*gone\.png \(named by image 0\)"):
        load_mesh_file(path)


def test_an_undecodable_texture_is_refused(tmp_path):
    g = _textured(tmp_path, source=0)
    g.doc["images"] = [{"uri": "data:image/png;base64," + base64.b64encode(b"not a png").decode()}]
    with pytest.raises(LoadError, match="image 0: cannot decode the texture"):
        load_mesh_file(g.write(tmp_path / "bad.gltf"))


def test_ktx2_without_fallback_is_refused_and_with_one_the_fallback_is_read(tmp_path):
    ktx = b"\xabKTX 20\xbb\r\n\x1a\n" + b"\0" * 64
    g = _textured(tmp_path, extensions={"KHR_texture_basisu": {"source": 0}})
    g.doc["images"] = [{"uri": "data:image/ktx2;base64," + base64.b64encode(ktx).decode()}]
    g.use("KHR_texture_basisu", required=True)
    with pytest.raises(LoadError, match="KHR_texture_basisu"):
        load_mesh_file(g.write(tmp_path / "k.gltf"))
    g = _textured(tmp_path, source=1, extensions={"KHR_texture_basisu": {"source": 0}})
    g.doc["images"] = [{"uri": "data:image/ktx2;base64," + base64.b64encode(ktx).decode()},
                       {"uri": "data:image/png;base64," + base64.b64encode(png(np.full((2, 2, 3), 77, np.uint8))).decode()}]
    g.use("KHR_texture_basisu")
    pc, _, _ = cloud(g.write(tmp_path / "k2.gltf"))
    assert (np.abs(pc.rgb.astype(int) - 77) <= 1).all()


def test_an_unsupported_required_extension_is_refused_by_name(tmp_path):
    g = Gltf()
    quad(g, [], None)
    g.use("EXT_mesh_gpu_instancing", "KHR_texture_transform", required=True)
    with pytest.raises(LoadError, match="requires the unsupported extension EXT_mesh_gpu_instancing"):
        load_mesh_file(g.write(tmp_path / "inst.gltf"))


def test_a_url_is_never_fetched(tmp_path):
    g = _textured(tmp_path, source=0)
    g.doc["images"] = [{"uri": "http://example.invalid/t.png"}]
    with pytest.raises(LoadError, match="names an outside resource"):
        load_mesh_file(g.write(tmp_path / "url.gltf"))


# --------------------------------------------------------------------------- geometry
def test_quantized_positions_and_normalized_uvs(tmp_path):
    """KHR_mesh_quantization: int16 positions under a node scale, normalized uint16 uvs."""
    g = Gltf()
    tex = g.texture(png(block_texture()))
    mat = g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}})
    pos = np.array([[0, 0, 0], [1000, 0, 0], [1000, 1000, 0], [0, 1000, 0]], np.int16)
    uv = np.array([[0, 0], [65535, 0], [65535, 65535], [0, 65535]], np.uint16)
    prim = {"attributes": {"POSITION": g.accessor(pos, stride=8), "TEXCOORD_0": g.accessor(uv, normalized=True)},
            "indices": g.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint8)), "material": mat}
    g.node(mesh=g.mesh([prim]), scale=[0.001, 0.001, 0.001])
    g.use("KHR_mesh_quantization", required=True)
    pc, _, _ = cloud(g.write(tmp_path / "q.glb"))
    assert np.allclose(pc.xyz.min(0), 0, atol=2e-3) and np.allclose(pc.xyz.max(0)[:2], 1, atol=2e-3)
    want, ok = expected_block_colour(pc.xyz[:, 0], pc.xyz[:, 1])
    assert np.abs(pc.rgb[ok].astype(int) - want[ok]).max() <= 1


def test_sparse_accessor_overrides_the_listed_elements(tmp_path):
    g = Gltf()
    base = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    acc = g.accessor(base)
    g.doc["accessors"][acc]["sparse"] = {
        "count": 2, "indices": {"bufferView": g.view(np.array([1, 2], np.uint32).tobytes()), "componentType": 5125},
        "values": {"bufferView": g.view(np.array([[3, 0, 0], [3, 1, 0]], np.float32).tobytes())}}
    g.node(mesh=g.mesh([{"attributes": {"POSITION": acc}, "indices": g.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint16))}]))
    subs, _ = load_mesh_file(g.write(tmp_path / "s.gltf"))
    assert np.array_equal(subs[0].vertices, [[0, 0, 0], [3, 0, 0], [3, 1, 0], [0, 1, 0]])


@pytest.mark.parametrize("mode", [5, 6])
def test_triangle_strips_and_fans(tmp_path, mode):
    g = Gltf()
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    hexagon = np.stack([np.cos(ang), np.sin(ang), np.zeros(6)], 1).astype(np.float32)
    if mode == 6:  # a fan around vertex 0
        order = np.arange(6)
    else:  # a strip zig-zagging across the hexagon: 0 1 5 2 4 3
        order = np.array([0, 1, 5, 2, 4, 3])
    g.node(mesh=g.mesh([{"attributes": {"POSITION": g.accessor(hexagon)},
                         "indices": g.accessor(order.astype(np.uint16)), "mode": mode}]))
    path = g.write(tmp_path / f"m{mode}.gltf")
    subs, _ = load_mesh_file(path)
    v, f = subs[0].vertices, subs[0].faces
    assert len(f) == 4
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.isclose(0.5 * np.linalg.norm(cross, axis=1).sum(), 1.5 * np.sqrt(3))  # the hexagon's area
    assert (cross[:, 2] > 0).all()  # every triangle counter-clockwise, as the spec's strip rule keeps them


def test_morph_targets_at_the_default_weights(tmp_path):
    g = Gltf()
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    t0 = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1]], np.float32)
    t1 = np.array([[2, 0, 0], [0, 0, 0], [0, 0, 0]], np.float32)
    prim = {"attributes": {"POSITION": g.accessor(base)}, "targets": [{"POSITION": g.accessor(t0)}, {"POSITION": g.accessor(t1)}]}
    mesh = g.mesh([prim], weights=[0.5, 0.25])
    g.node(mesh=mesh)
    g.node(mesh=mesh, weights=[1.0, 0.0], translation=[10, 0, 0])  # a node's weights win over the mesh's
    subs, _ = load_mesh_file(g.write(tmp_path / "morph.glb"))
    assert np.allclose(subs[0].vertices, base + 0.5 * t0 + 0.25 * t1)
    assert np.allclose(subs[1].vertices, base + t0 + [10, 0, 0])


def test_skin_in_its_rest_pose(tmp_path):
    """Two joints: vertices weighted to a joint moved by (0, 2, 0) from its bind pose move with it;
    the mesh node's own transform is ignored for a skinned mesh (glTF 2.0 3.7.3.3)."""
    g = Gltf()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
    joints = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]], np.uint8)
    weights = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0.5, 0.5, 0, 0]], np.float32)
    ibm = np.stack([np.eye(4), np.eye(4)]).astype(np.float32)
    ibm[1, :3, 3] = [0, -1, 0]  # joint 1 was bound at y = 1
    ibm_acc = g.accessor(ibm.transpose(0, 2, 1).reshape(2, 16))  # column-major
    prim = {"attributes": {"POSITION": g.accessor(pos), "JOINTS_0": g.accessor(joints), "WEIGHTS_0": g.accessor(weights)},
            "indices": g.accessor(np.array([0, 1, 3, 0, 3, 2], np.uint16))}
    j0 = g.node()
    j1 = g.node(root=False, translation=[0, 3, 0])  # now at y = 3: 2 above its bind pose
    g.doc["nodes"][j0]["children"] = [j1]
    skin = g.add("skins", {"joints": [j0, j1], "inverseBindMatrices": ibm_acc})
    g.node(mesh=g.mesh([prim]), skin=skin, translation=[100, 100, 100])
    subs, _ = load_mesh_file(g.write(tmp_path / "skin.gltf"))
    assert np.allclose(subs[0].vertices, [[0, 0, 0], [1, 0, 0], [0, 3, 0], [1, 2, 0]])
    # the joints need not be in the scene drawn: they are posed by their own world matrices
    g.doc["scenes"][0]["nodes"].remove(j0)
    subs, _ = load_mesh_file(g.write(tmp_path / "skin-apart.gltf"))
    assert np.allclose(subs[0].vertices, [[0, 0, 0], [1, 0, 0], [0, 3, 0], [1, 2, 0]])


def test_a_mirrored_node_keeps_outward_normals(tmp_path):
    g = Gltf()
    c = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.uint16)
    prim = {"attributes": {"POSITION": g.accessor(c)}, "indices": g.accessor(faces.reshape(-1))}
    mesh = g.mesh([prim])
    g.node(mesh=mesh)
    g.node(mesh=mesh, scale=[-1, 1, 1], translation=[5, 0, 0])
    pc, _, _ = cloud(g.write(tmp_path / "mirror.gltf"))
    centre = np.where(pc.xyz[:, :1] > 2.5, [4.5, 0.5, 0.5], [0.5, 0.5, 0.5])
    assert ((pc.normals * (pc.xyz - centre)).sum(1) > 0).all()
    assert (pc.xyz[:, 0] > 2.5).any() and (pc.xyz[:, 0] < 2.5).any()


def test_draco_compressed_primitive(tmp_path):
    import DracoPy

    g = Gltf()
    pos = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], np.float32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    data = DracoPy.encode(pos, np.array([[0, 1, 2], [0, 2, 3]]), tex_coord=uv.astype(np.float64), quantization_bits=16)
    dec = DracoPy.decode(data)
    ids = {a["attribute_type"]: a["unique_id"] for a in dec.attributes}  # 0: position, 3: tex coord
    bv = g.view(bytes(data))
    g.doc["accessors"] += [{"componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [2, 1, 0]},
                           {"componentType": 5126, "count": 4, "type": "VEC2"},
                           {"componentType": 5125, "count": 6, "type": "SCALAR"}]
    tex = g.texture(png(block_texture()))
    mat = g.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}})
    prim = {"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": mat,
            "extensions": {"KHR_draco_mesh_compression": {"bufferView": bv, "attributes": {"POSITION": ids[0], "TEXCOORD_0": ids[3]}}}}
    g.node(mesh=g.mesh([prim]))
    g.use("KHR_draco_mesh_compression", required=True)
    pc, subs, records = cloud(g.write(tmp_path / "draco.glb"))
    assert np.allclose(pc.xyz.min(0), [0, 0, 0], atol=1e-3) and np.allclose(pc.xyz.max(0), [2, 1, 0], atol=1e-3)
    want, ok = expected_block_colour(pc.xyz[:, 0] / 2, pc.xyz[:, 1])
    assert np.abs(pc.rgb[ok].astype(int) - want[ok]).max() <= 1
    assert records[0]["gltf_extensions"] == ["KHR_draco_mesh_compression"]


def test_meshopt_compressed_buffer_views(tmp_path):
    import meshoptimizer

    g = Gltf()
    pos = np.array([[0, 0, 0, 0], [3, 0, 0, 0], [3, 1, 0, 0], [0, 1, 0, 0]], np.float32)  # padded to 16 bytes
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint32)
    vbytes = meshoptimizer.encode_vertex_buffer(pos, 4, 16)
    ibytes = meshoptimizer.encode_index_buffer(idx, 6, 4)
    g.doc["buffers"] = [{"byteLength": 64 + 24, "extensions": {"EXT_meshopt_compression": {"fallback": True}}}]
    # the writer's buffer 0 holds the compressed bytes; the views name the fallback buffer (1)
    for data, n, stride, mode in ((vbytes, 4, 16, "ATTRIBUTES"), (ibytes, 6, 4, "TRIANGLES")):
        off = len(g.blob)
        g.blob += bytes(data) + b"\0" * (-len(data) % 4)
        g.doc["bufferViews"].append({"buffer": 1, "byteOffset": 0, "byteLength": n * stride,
                                     **({"byteStride": stride} if mode == "ATTRIBUTES" else {}),
                                     "extensions": {"EXT_meshopt_compression": {
                                         "buffer": 0, "byteOffset": off, "byteLength": len(data), "byteStride": stride,
                                         "count": n, "mode": mode}}})
    g.doc["accessors"] += [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [3, 1, 0]},
                           {"bufferView": 1, "componentType": 5125, "count": 6, "type": "SCALAR"}]
    g.node(mesh=g.mesh([{"attributes": {"POSITION": 0}, "indices": 1}]))
    g.use("EXT_meshopt_compression", required=True)
    subs, records = load_mesh_file(g.write(tmp_path / "meshopt.glb"))
    assert np.array_equal(subs[0].vertices, pos[:, :3])
    assert np.array_equal(subs[0].faces, idx.reshape(2, 3))


# --------------------------------------------------------------------------- real files
def _buffer(doc: dict, view: int, fmt: str, count: int) -> list:
    """Values read straight from a data-URI buffer with struct, independent of the reader."""
    v = doc["bufferViews"][view]
    raw = base64.b64decode(doc["buffers"][v["buffer"]]["uri"].split(",", 1)[1])
    off = v.get("byteOffset", 0)
    size = struct.calcsize("<" + fmt)
    stride = v.get("byteStride", size)
    return [struct.unpack_from("<" + fmt, raw, off + i * stride) for i in range(count)]


def test_khronos_simple_sparse_accessor():
    doc = json.loads((DATA / "SimpleSparseAccessor.gltf").read_text())
    base = np.array(_buffer(doc, 1, "3f", 14))
    idx = [i for (i,) in _buffer(doc, 2, "H", 3)]
    base[idx] = _buffer(doc, 3, "3f", 3)
    subs, _ = load_mesh_file(DATA / "SimpleSparseAccessor.gltf")
    assert np.array_equal(subs[0].vertices, base)
    assert subs[0].vertices[:, 1].max() == 4.0  # the sparse values raise three vertices


def test_khronos_simple_morph():
    doc = json.loads((DATA / "SimpleMorph.gltf").read_text())
    pos, t0, t1 = (np.array(_buffer(doc, 1, "3f", 9)[k:k + 3]) for k in (0, 3, 6))
    subs, _ = load_mesh_file(DATA / "SimpleMorph.gltf")
    assert np.allclose(subs[0].vertices, pos + 0.5 * t0 + 0.5 * t1)


def test_khronos_simple_skin_rest_pose_is_the_bind_pose():
    doc = json.loads((DATA / "SimpleSkin.gltf").read_text())
    pos = np.array(_buffer(doc, 1, "3f", 10))
    subs, _ = load_mesh_file(DATA / "SimpleSkin.gltf")
    assert np.allclose(subs[0].vertices, pos)
    assert len(subs[0].faces) == 8


def test_khronos_box_textured():
    doc = json.loads((DATA / "BoxTextured.gltf").read_text())
    tex = np.asarray(Image.open(io.BytesIO(base64.b64decode(doc["images"][0]["uri"].split(",", 1)[1]))).convert("RGB"))
    pc, subs, _ = cloud(DATA / "BoxTextured.gltf", 20000)
    # the root node's matrix turns z-up into y-up: the 1 m cube stays a 1 m cube about the origin
    assert np.allclose(pc.xyz.min(0), -0.5, atol=1e-3) and np.allclose(pc.xyz.max(0), 0.5, atol=1e-3)
    # each face carries the whole texture once: the cloud's mean colour is the texture's, in linear light
    mean = srgb_encode(srgb_decode(pc.rgb).mean(0))
    want = srgb_encode(srgb_decode(tex.reshape(-1, 3)).mean(0))
    assert np.abs(mean - want).max() <= 3
    assert len(np.unique(pc.rgb, axis=0)) > 20  # a texture, not one colour


# --------------------------------------------------------------------------- through the command
def test_build_objaverse_on_a_folder_of_real_and_refused_files(tmp_path):
    """The real CLI on a folder of Khronos files, a file of each refused kind and formats nothing
    reads: every object either built or failed with a one-line reason naming file and feature,
    the extensions each file uses in its manifest item, the inputs unchanged."""
    from cli_helpers import invoke, tree

    from mvpdata.core.manifest import read_manifest
    from mvpdata.store import open_points

    src = tmp_path / "src"
    src.mkdir()
    for f in DATA.glob("*.gltf"):
        (src / f.name).write_bytes(f.read_bytes())
    g = Gltf()
    quad(g, [], None)
    g.use("EXT_mesh_gpu_instancing", required=True)
    g.write(src / "instanced.glb")
    g = _textured(tmp_path, source=0)
    g.doc["images"] = [{"uri": "gone.png"}]
    g.use("KHR_texture_transform")
    g.write(src / "notex.gltf")
    (src / "chair.fbx").write_bytes(b"Kaydara FBX Binary  \x00")
    (src / "room.blend").write_bytes(b"BLENDER-v300")
    before = tree(src)
    out = tmp_path / "points.zarr"
    code, text = invoke("build-objaverse", "--source", src, "--out", out, "--points", 800, "--quiet")
    assert code == 0, text
    assert tree(src) == before
    items = {it["uid"]: it for it in read_manifest(out)["items"]}
    # SimpleMorph is one triangle: under the quality filter's 2 faces
    assert {u for u, it in items.items() if it["status"] == "ok"} == {f.name for f in DATA.glob("*.gltf")} - {"SimpleMorph.gltf"}
    reasons = {u: it["reason"] for u, it in items.items() if it["status"] != "ok"}
    assert "too few faces" in reasons["SimpleMorph.gltf"]
    assert "requires the unsupported extension EXT_mesh_gpu_instancing" in reasons["instanced.glb"]
    assert "notex.gltf: missing file" in reasons["notex.gltf"] and "gone.png" in reasons["notex.gltf"]
    assert "unsupported format '.fbx'" in reasons["chair.fbx"] and "unsupported format '.blend'" in reasons["room.blend"]
    assert all("\n" not in r and str(src) in r for r in reasons.values())
    assert items["BoxTextured.gltf"]["gltf_extensions"] == []
    pts = open_points(out)
    rgb = {uid: c for uid, _, c in pts}
    assert (rgb["SimpleSkin.gltf"] == 255).all()  # no material: glTF's default, white
    assert len(np.unique(rgb["BoxTextured.gltf"], axis=0)) > 20


def test_meshopt_exponential_filter(tmp_path):
    """gltfpack writes positions through the EXPONENTIAL filter: each 32-bit word holds a signed
    24-bit mantissa m and an 8-bit exponent e, the value m * 2^e (EXT_meshopt_compression)."""
    import meshoptimizer

    g = Gltf()
    want = np.array([[0, 0, 0], [1.5, 0, 0], [1.5, 0.75, 0], [0, 0.75, -0.25]], np.float64)
    e = -10
    m = np.rint(want * 2.0 ** -e).astype(np.int64)
    words = ((e & 0xFF) << 24 | (m & 0xFFFFFF)).astype(np.uint32)
    words = np.concatenate([words, np.zeros((4, 1), np.uint32)], axis=1)  # 16-byte vertices
    data = meshoptimizer.encode_vertex_buffer(words, 4, 16)
    g.doc["buffers"] = [{"byteLength": 64, "extensions": {"EXT_meshopt_compression": {"fallback": True}}}]
    off = len(g.blob)
    g.blob += bytes(data) + b"\0" * (-len(data) % 4)
    g.doc["bufferViews"].append({"buffer": 1, "byteOffset": 0, "byteLength": 64, "byteStride": 16, "extensions": {
        "EXT_meshopt_compression": {"buffer": 0, "byteOffset": off, "byteLength": len(data), "byteStride": 16,
                                    "count": 4, "mode": "ATTRIBUTES", "filter": "EXPONENTIAL"}}})
    g.doc["accessors"].append({"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"})
    idx = g.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint16))
    g.node(mesh=g.mesh([{"attributes": {"POSITION": 0}, "indices": idx}]))
    g.use("EXT_meshopt_compression", required=True)
    subs, _ = load_mesh_file(g.write(tmp_path / "exp.glb"))
    assert np.allclose(subs[0].vertices, want)


def test_ext_texture_webp_is_read_and_its_fallback_taken_when_it_cannot_be(tmp_path):
    from PIL import features

    def data_uri(fmt: str, rgb) -> str:
        buf = io.BytesIO()
        Image.fromarray(np.full((4, 4, 3), rgb, np.uint8)).save(buf, format=fmt, **({"lossless": True} if fmt == "WEBP" else {}))
        return f"data:image/{fmt.lower()};base64," + base64.b64encode(buf.getvalue()).decode()

    for webp_ok in ([True] if features.check("webp") else []) + [False]:
        g = _textured(tmp_path, source=1, extensions={"EXT_texture_webp": {"source": 0}})
        webp = data_uri("WEBP", (10, 20, 200)) if webp_ok else "data:image/webp;base64," + base64.b64encode(b"RIFF junk").decode()
        g.doc["images"] = [{"uri": webp}, {"uri": data_uri("PNG", (200, 20, 10))}]
        g.use("EXT_texture_webp")
        pc, _, _ = cloud(g.write(tmp_path / f"w{webp_ok}.gltf"))
        want = [10, 20, 200] if webp_ok else [200, 20, 10]
        assert (np.abs(pc.rgb.astype(int) - want) <= 1).all(), webp_ok


def test_a_fifo_as_a_mesh_or_a_texture_is_refused_not_waited_on(tmp_path):
    import os

    os.mkfifo(tmp_path / "pipe.glb")
    with pytest.raises(LoadError, match=r"pipe\.glb: is not a regular file"):
        load_mesh_file(tmp_path / "pipe.glb")
    os.mkfifo(tmp_path / "tex.png")
    g = _textured(tmp_path, source=0)
    g.doc["images"] = [{"uri": "tex.png"}]
    with pytest.raises(LoadError, match=r"tex\.png: is not a regular file .*\(named by image 0\)"):
        load_mesh_file(g.write(tmp_path / "f.gltf"))
