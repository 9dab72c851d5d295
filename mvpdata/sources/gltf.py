"""glTF 2.0 files (.gltf, .glb) read as the specification says, for a coloured point cloud.

This module owns the reading of what a point cloud depends on (trimesh's glTF path and
pygltflib's document model were tried and not taken: trimesh reads Draco and meshopt files as
zeros or not at all and ignores texture transforms, texCoord and wrap modes; pygltflib's
dataclasses drop fields the specification defines, such as a node's morph `weights`); the file,
its buffers and accessors are read in sources/gltf_document.py. It follows the glTF 2.0
specification (Khronos, 2021, sections 3.5-3.9, 3.11 and 5) and the ratified extensions named
below:

- the default scene's node graph (TRS or matrix), every triangle primitive (lists, strips, fans);
- accessors: byteStride, normalized integer types, sparse substitution, KHR_mesh_quantization;
- morph targets at the node's (else the mesh's) default ``weights``; skins in the pose a viewer
  shows before any animation (joint world matrices x inverse bind matrices);
- a node whose world matrix has a negative determinant keeps its faces outward (winding flipped);
- base colour = baseColorFactor x baseColorTexture (its own texCoord, KHR_texture_transform, the
  sampler's wrap modes) x COLOR_0, in linear light; KHR_materials_pbrSpecularGlossiness's diffuse;
  glTF's default material (white) where a primitive names none;
- alphaMode MASK: no point where alpha < alphaCutoff; BLEND: no point where alpha is 0 (a texel
  no viewer shows), every other point kept (a point cloud records where a surface is, not how
  opaque it is);
- buffers and images from GLB chunks, data URIs and percent-decoded relative URIs;
- KHR_draco_mesh_compression (DracoPy), EXT_meshopt_compression / KHR_meshopt_compression
  (meshoptimizer), EXT_texture_webp; KHR_texture_basisu (KTX2) is refused where the file gives
  no PNG/JPEG fallback, since no maintained KTX2 decoder installs from the package registries.

Every refusal is a LoadError whose message names the file and the feature.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpdata.ops.geometry import SubMesh, srgb_to_linear_u8
from mvpdata.sources.gltf_document import (
    COMPONENT_TYPES,
    Document,
    GltfError,
    extensions_of,
    index_below,
    open_document,
    read_accessor,
    read_uri,
    value_of,
)

#: sampler wrap mode -> the name geometry.bilinear takes (glTF 2.0, 5.26)
WRAP_MODES = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
#: primitive modes with a surface (glTF 2.0, 3.7.2.1): 4 triangles, 5 strip, 6 fan
TRIANGLE_MODES = (4, 5, 6)


#: An alpha below this is a texel no viewer shows: BLEND drops it (half a step of 8 bits).
BLEND_CUTOFF = 0.5 / 255.0


def _decode_draco(data: bytes):
    import DracoPy

    return DracoPy.decode(data)




# --------------------------------------------------------------------------- scene graph
def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    n = x * x + y * y + z * z + w * w
    if n == 0:
        return np.eye(3)
    s = 2.0 / n
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def local_matrix(node) -> np.ndarray:
    """A node's local transform (4, 4): its column-major `matrix`, else T x R x S."""
    m = value_of(node, "matrix")
    if m is not None and len(m) == 16 and list(m) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]:
        return np.asarray(m, dtype=np.float64).reshape(4, 4).T
    out = np.eye(4)
    t, r, s = value_of(node, "translation"), value_of(node, "rotation"), value_of(node, "scale")
    rs = _quat_matrix(r) if r is not None and len(r) == 4 else np.eye(3)
    if s is not None and len(s) == 3:
        rs = rs * np.asarray(s, dtype=np.float64)[None, :]
    out[:3, :3] = rs
    if t is not None and len(t) == 3:
        out[:3, 3] = np.asarray(t, dtype=np.float64)
    return out


def world_matrices(d: Document, *, every: bool = False) -> dict[int, np.ndarray]:
    """The world matrix of every node reachable from the default scene (or, with no scenes or
    with every=True, from every root node: a skin's joints may lie outside the scene drawn). A node
    graph with a cycle or a node reached twice is refused."""
    nodes = d.list("nodes")
    scenes = d.list("scenes")
    if scenes and not every:
        s = value_of(d.doc, "scene", 0)
        roots = value_of(scenes[index_below(s, len(scenes), "scene")], "nodes", []) or []
    else:
        children = {c for n in nodes for c in (value_of(n, "children", []) or [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out: dict[int, np.ndarray] = {}
    stack = [(index_below(r, len(nodes), "scene node"), np.eye(4)) for r in reversed(roots)]
    while stack:
        i, parent = stack.pop()
        if i in out:
            raise GltfError(f"node {i} is reached twice (a cycle, or a node with two parents)")
        out[i] = parent @ local_matrix(nodes[i])
        for c in reversed(value_of(nodes[i], "children", []) or []):
            stack.append((index_below(c, len(nodes), f"node {i}: child"), out[i]))
    return out


def triangles(indices: np.ndarray, mode: int) -> np.ndarray:
    """Triangle vertex indices (f, 3) of a primitive's index list in mode 4 (list), 5 (strip,
    every other triangle's winding swapped back) or 6 (fan around the first vertex), glTF 2.0
    3.7.2.1."""
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if mode == 4:
        return idx[:len(idx) // 3 * 3].reshape(-1, 3)
    n = len(idx) - 2
    if n <= 0:
        return np.zeros((0, 3), np.int64)
    i = np.arange(n)
    if mode == 5:
        odd = i % 2
        return np.stack([idx[i], idx[i + 1 + odd], idx[i + 2 - odd]], axis=1)
    return np.stack([idx[i + 1], idx[i + 2], np.full(n, idx[0])], axis=1)


# --------------------------------------------------------------------------- materials
@dataclass
class Colour:
    """What a primitive's colour is made of (see SubMesh)."""

    factor: np.ndarray
    alpha: float = 1.0
    texture: np.ndarray | None = None  # (h, w, 3) uint8 sRGB
    alpha_texture: np.ndarray | None = None  # (h, w) uint8 linear
    texcoord: int = 0
    transform: np.ndarray | None = None  # (2, 3) affine map of glTF uv (origin top-left)
    wrap: tuple[str, str] = ("repeat", "repeat")
    cutoff: float | None = None


def texture_transform(info) -> tuple[np.ndarray | None, int | None]:
    """KHR_texture_transform of a textureInfo: the (2, 3) matrix T x R x S over glTF's uv and the
    texCoord it overrides (None: none)."""
    tt = extensions_of(info).get("KHR_texture_transform")
    if not isinstance(tt, dict):
        return None, None
    ox, oy = (tt.get("offset") or [0.0, 0.0])[:2]
    rot = float(tt.get("rotation", 0.0) or 0.0)
    sx, sy = (tt.get("scale") or [1.0, 1.0])[:2]
    c, s = np.cos(rot), np.sin(rot)
    m = np.array([[c * sx, s * sy, ox], [-s * sx, c * sy, oy]], dtype=np.float64)
    tc = tt.get("texCoord")
    return m, (tc if isinstance(tc, int) else None)


def _image(d: Document, tex_index) -> tuple[np.ndarray, np.ndarray, tuple[str, str]]:
    """Texture `tex_index`'s image as (h, w, 3) sRGB uint8 and (h, w) alpha uint8, and its wrap
    modes. A texture whose image cannot be had is refused, never read as white."""
    textures = d.list("textures")
    t = textures[index_below(tex_index, len(textures), "texture")]
    ext = extensions_of(t)
    # the extensions' sources first (Pillow decodes WebP and, where built with it, AVIF), then the
    # core `source`: the fallback a file gives for viewers without the extension
    sources = [e["source"] for name in ("EXT_texture_webp", "EXT_texture_avif")
               if isinstance(e := ext.get(name), dict) and e.get("source") is not None]
    if value_of(t, "source") is not None:
        sources.append(value_of(t, "source"))
    if not sources:
        if isinstance(ext.get("KHR_texture_basisu"), dict):
            raise GltfError(f"texture {tex_index} is KTX2 / Basis Universal only (KHR_texture_basisu, no PNG/JPEG "
                            "fallback), and no KTX2 decoder is installed")
        raise GltfError(f"texture {tex_index} has no image source")
    samplers = d.list("samplers")
    wrap = ("repeat", "repeat")
    if value_of(t, "sampler") is not None:
        smp = samplers[index_below(value_of(t, "sampler"), len(samplers), f"texture {tex_index}: sampler")]
        wrap = (WRAP_MODES.get(value_of(smp, "wrapS", 10497), "repeat"), WRAP_MODES.get(value_of(smp, "wrapT", 10497), "repeat"))
    for n, source in enumerate(sources):
        try:
            rgb, alpha = _decode_image(d, source)
            return rgb, alpha, wrap
        except GltfError:
            if n == len(sources) - 1:
                raise
    raise AssertionError("unreachable")


def _decode_image(d: Document, source) -> tuple[np.ndarray, np.ndarray]:
    images = d.list("images")
    k = index_below(source, len(images), "image")
    if k in d.images:
        return d.images[k]
    im = images[k]
    if value_of(im, "uri") is not None:
        data = read_uri(d, str(value_of(im, "uri")), f"image {k}")
    elif value_of(im, "bufferView") is not None:
        data = d.views[index_below(value_of(im, "bufferView"), len(d.views), f"image {k}: bufferView")]
        if data is None:
            raise GltfError(f"image {k}: its buffer view has no data")
    else:
        raise GltfError(f"image {k} has neither uri nor bufferView")
    if data[:12] == b"\xabKTX 20\xbb\r\n\x1a\n":
        raise GltfError(f"image {k} is KTX2 (KHR_texture_basisu), and no KTX2 decoder is installed")
    from PIL import Image

    try:
        with Image.open(io.BytesIO(data)) as pic:
            pic.load()
            rgba = np.asarray(pic.convert("RGBA"), dtype=np.uint8)
    except Exception as exc:  # PIL raises many types for a bad image
        raise GltfError(f"image {k}: cannot decode the texture: {str(exc)[:120] or type(exc).__name__}") from None
    out = (np.ascontiguousarray(rgba[:, :, :3]), np.ascontiguousarray(rgba[:, :, 3]))
    d.images[k] = out
    return out


def material_colour(d: Document, material_index) -> Colour:
    """The base colour of a material (glTF's default material, white, for None)."""
    if material_index is None:
        return Colour(factor=np.ones(3, np.float32))
    materials = d.list("materials")
    m = materials[index_below(material_index, len(materials), "material")]
    sg = extensions_of(m).get("KHR_materials_pbrSpecularGlossiness")
    if isinstance(sg, dict):  # the extension's diffuse is the base colour where it is given
        fac, info = sg.get("diffuseFactor") or [1.0, 1.0, 1.0, 1.0], sg.get("diffuseTexture")
    else:
        pbr = value_of(m, "pbrMetallicRoughness")
        fac = value_of(pbr, "baseColorFactor", [1.0, 1.0, 1.0, 1.0]) if pbr is not None else [1.0, 1.0, 1.0, 1.0]
        info = value_of(pbr, "baseColorTexture") if pbr is not None else None
    fac = [float(v) for v in fac] + [1.0] * (4 - len(fac))
    col = Colour(factor=np.asarray(fac[:3], np.float32), alpha=fac[3])
    mode = value_of(m, "alphaMode", "OPAQUE")
    if mode == "MASK":
        col.cutoff = float(value_of(m, "alphaCutoff", 0.5))
    elif mode == "BLEND":
        col.cutoff = BLEND_CUTOFF
    if info is not None and value_of(info, "index") is not None:
        rgb, alpha, col.wrap = _image(d, value_of(info, "index"))
        col.texture = rgb
        col.alpha_texture = alpha if col.cutoff is not None else None
        col.texcoord = int(value_of(info, "texCoord", 0))
        col.transform, override = texture_transform(info)
        if override is not None:
            col.texcoord = override
    return col


# --------------------------------------------------------------------------- primitives
def _attribute(d: Document, attrs, name: str, draco: dict | None):
    if draco is not None and name in draco["ids"]:
        return draco["attr"](name)
    index = value_of(attrs, name)
    return None if index is None else read_accessor(d, index)


def _draco(d: Document, prim, ext: dict, pi: str) -> dict:
    """Decode a KHR_draco_mesh_compression primitive: its indices and the attributes it names
    (normalized integer attributes mapped by their accessors, as the extension says)."""
    bv = index_below(ext.get("bufferView"), len(d.views), f"{pi}: Draco bufferView")
    data = d.views[bv]
    if data is None:
        raise GltfError(f"{pi}: Draco data in a buffer with no bytes")
    try:
        mesh = _decode_draco(bytes(data))
    except Exception as exc:  # DracoPy raises its own types for bad data
        raise GltfError(f"{pi}: cannot decode KHR_draco_mesh_compression data: {str(exc)[:120] or type(exc).__name__}") from None
    ids = ext.get("attributes") or {}
    attrs = value_of(prim, "attributes")
    accessors = d.list("accessors")

    def attr(name: str) -> np.ndarray:
        a = mesh.get_attribute_by_unique_id(ids[name])
        if a is None:
            raise GltfError(f"{pi}: Draco attribute {name} (id {ids[name]}) is not in the data")
        arr = np.asarray(a["data"])
        arr = arr.reshape(len(arr), -1)
        acc = accessors[index_below(value_of(attrs, name), len(accessors), f"{pi}: {name} accessor")]
        if arr.dtype.kind in "iu" and value_of(acc, "normalized", False):
            info = np.iinfo(np.dtype(COMPONENT_TYPES.get(value_of(acc, "componentType"), arr.dtype)))
            out = arr.astype(np.float64) / info.max
            return np.maximum(out, -1.0) if info.min < 0 else out
        return arr.astype(np.float64) if arr.dtype.kind == "f" else arr.astype(np.int64)

    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1)
    return {"ids": ids, "attr": attr, "indices": faces}


def _skin_positions(d: Document, skin_index, pos: np.ndarray, attrs, draco, worlds, node_world) -> np.ndarray:
    """Linear blend skinning at rest: sum_k w_k (J_world[j_k] @ IBM[j_k]) @ v (glTF 2.0 3.7.3).
    A vertex with no weight keeps the mesh node's own transform."""
    skins = d.list("skins")
    skin = skins[index_below(skin_index, len(skins), "skin")]
    joints = value_of(skin, "joints", []) or []
    if not joints:
        raise GltfError(f"skin {skin_index} has no joints")
    ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    if value_of(skin, "inverseBindMatrices") is not None:
        m = read_accessor(d, value_of(skin, "inverseBindMatrices"))
        if m.shape != (len(joints), 16) and not (m.shape[1] == 16 and len(m) >= len(joints)):
            raise GltfError(f"skin {skin_index}: {len(m)} inverse bind matrices for {len(joints)} joints")
        ibm = m[:len(joints)].reshape(-1, 4, 4).transpose(0, 2, 1)
    nodes = d.list("nodes")
    mats = np.stack([worlds.get(index_below(j, len(nodes), f"skin {skin_index}: joint"), np.eye(4)) for j in joints]) @ ibm
    total = np.zeros((len(pos), 3))
    wsum = np.zeros(len(pos))
    vh = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    k = 0
    while value_of(attrs, f"JOINTS_{k}") is not None and value_of(attrs, f"WEIGHTS_{k}") is not None:
        j = _attribute(d, attrs, f"JOINTS_{k}", draco).astype(np.int64)
        w = _attribute(d, attrs, f"WEIGHTS_{k}", draco).astype(np.float64)
        if j.shape != (len(pos), 4) or w.shape != (len(pos), 4):
            raise GltfError(f"skin {skin_index}: JOINTS_{k}/WEIGHTS_{k} do not match the {len(pos)} vertices")
        if (j < 0).any() or (j >= len(joints)).any():
            raise GltfError(f"skin {skin_index}: a joint index lies outside its {len(joints)} joints")
        for c in range(4):
            sel = w[:, c] != 0
            if sel.any():
                moved = np.einsum("nij,nj->ni", mats[j[sel, c]][:, :3, :], vh[sel])
                total[sel] += w[sel, c, None] * moved
                wsum[sel] += w[sel, c]
        k += 1
    if k == 0:
        raise GltfError(f"skin {skin_index}: the mesh has no JOINTS_0/WEIGHTS_0")
    out = vh[:, :3] @ node_world[:3, :3].T + node_world[:3, 3]
    has = wsum > 0
    out[has] = total[has] / wsum[has, None]  # weights normalised, as viewers do
    return out


def primitive_submesh(d: Document, mesh_index: int, pi: int, prim, world: np.ndarray, weights, worlds, skin,
                      default_rgb) -> SubMesh | None:
    """One primitive in world coordinates (None for points and lines)."""
    where = f"mesh {mesh_index} primitive {pi}"
    mode = value_of(prim, "mode", 4)
    if mode not in TRIANGLE_MODES:
        return None
    attrs = value_of(prim, "attributes")
    draco = None
    dext = extensions_of(prim).get("KHR_draco_mesh_compression")
    if isinstance(dext, dict):
        draco = _draco(d, prim, dext, where)
    pos = _attribute(d, attrs, "POSITION", draco)
    if pos is None:
        return None
    if pos.shape[1] != 3:
        raise GltfError(f"{where}: POSITION is not VEC3")
    n = len(pos)
    if draco is not None:
        idx = draco["indices"]
    elif value_of(prim, "indices") is not None:
        idx = read_accessor(d, value_of(prim, "indices"))[:, 0]
    else:
        idx = np.arange(n)
    faces = triangles(idx, mode)
    if len(faces) and (faces.min() < 0 or faces.max() >= n):
        raise GltfError(f"{where}: an index lies outside its {n} vertices")
    col = material_colour(d, value_of(prim, "material"))
    if value_of(prim, "material") is None and default_rgb is not None:
        col.factor = srgb_to_linear_u8(np.rint(np.clip(np.asarray(default_rgb, np.float32), 0, 1) * 255))
    uv = _attribute(d, attrs, f"TEXCOORD_{col.texcoord}", draco) if col.texture is not None else None
    color0 = _attribute(d, attrs, "COLOR_0", draco)
    targets = value_of(prim, "targets", []) or []
    if targets and weights is not None:
        for t, w in zip(targets, weights):
            if not w:
                continue
            def tget(name: str, t=t):
                return None if value_of(t, name) is None else read_accessor(d, value_of(t, name))

            delta = tget("POSITION")
            if delta is not None and delta.shape == pos.shape:
                pos = pos + float(w) * delta
            if uv is not None and (du := tget(f"TEXCOORD_{col.texcoord}")) is not None and du.shape == uv.shape:
                uv = uv + float(w) * du
            if color0 is not None and (dc := tget("COLOR_0")) is not None and dc.shape == color0.shape:
                color0 = color0 + float(w) * dc
    if skin is not None:
        verts = _skin_positions(d, skin, pos, attrs, draco, worlds, world)
        flip = False
    else:
        verts = pos @ world[:3, :3].T + world[:3, 3]
        flip = bool(np.linalg.det(world[:3, :3]) < 0)
    if flip:  # a mirroring node: the winding is reversed so that the face normals stay outward
        faces = faces[:, ::-1].copy()
    sub = SubMesh(vertices=verts, faces=faces, factor=col.factor.astype(np.float32), alpha=float(col.alpha),
                  alpha_cutoff=col.cutoff)
    if col.texture is not None:
        if uv is None:
            raise GltfError(f"{where}: the base colour texture reads TEXCOORD_{col.texcoord}, which the primitive lacks")
        if uv.shape[1] != 2 or len(uv) != n:
            raise GltfError(f"{where}: TEXCOORD_{col.texcoord} is not VEC2 per vertex")
        if col.transform is not None:
            uv = uv @ col.transform[:, :2].T + col.transform[:, 2]
        sub.uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)  # glTF's origin is top-left; SubMesh's lower-left
        sub.texture, sub.alpha_texture, sub.wrap = col.texture, col.alpha_texture, col.wrap
    if color0 is not None:
        if len(color0) != n or color0.shape[1] not in (3, 4):
            raise GltfError(f"{where}: COLOR_0 is not VEC3/VEC4 per vertex")
        c = color0.astype(np.float32)
        if color0.dtype.kind in "iu":  # an unnormalized integer colour breaks the spec: read as 8/16-bit
            c = c / (255.0 if color0.max(initial=0) <= 255 else 65535.0)
        sub.vertex_colors = np.clip(c[:, :3], 0.0, None)
        if c.shape[1] == 4 and col.cutoff is not None:
            sub.vertex_alpha = c[:, 3]
    return sub


def extensions_used(d: Document) -> list[str]:
    """The extensions a file declares (extensionsUsed and extensionsRequired), sorted."""
    names = set()
    for key in ("extensionsUsed", "extensionsRequired"):
        names |= {e for e in (value_of(d.doc, key, []) or []) if isinstance(e, str)}
    return sorted(names)


def load_gltf(path: Path, data: bytes, ext: str, *, default_rgb=None) -> tuple[list[SubMesh], list[tuple[Path, bytes]],
                                                                              list[str]]:
    """Read a .gltf / .glb file's default scene into SubMeshes in the file's own frame (y-up).

    Returns the sub-meshes, the other files it read with their bytes (buffers and images, in
    order; the caller hashes them without reading them again) and the extensions it uses. Raises GltfError (the reason, without the path)."""
    d = open_document(path, data, ext)
    worlds = world_matrices(d)
    try:  # joints are posed by their own world matrices, in the scene or not
        joints = {**world_matrices(d, every=True), **worlds}
    except GltfError:
        joints = worlds
    nodes, meshes = d.list("nodes"), d.list("meshes")
    subs: list[SubMesh] = []
    for i in sorted(worlds):
        node = nodes[i]
        if value_of(node, "mesh") is None:
            continue
        mi = index_below(value_of(node, "mesh"), len(meshes), f"node {i}: mesh")
        mesh = meshes[mi]
        weights = value_of(node, "weights") or value_of(mesh, "weights")
        for pi, prim in enumerate(value_of(mesh, "primitives", []) or []):
            sub = primitive_submesh(d, mi, pi, prim, worlds[i], weights, joints, value_of(node, "skin"), default_rgb)
            if sub is not None and len(sub.faces):
                subs.append(sub)
    files = list({path: data for path, data in d.files}.items())  # each file once, in the order first read
    return subs, files, extensions_used(d)
