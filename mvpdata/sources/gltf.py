"""glTF 2.0 files (.gltf, .glb) read as the specification says, for a coloured point cloud.

This module owns the reading of what a point cloud depends on (trimesh's glTF path and
pygltflib's document model were tried and not taken: trimesh reads Draco and meshopt files as
zeros or not at all and ignores texture transforms, texCoord and wrap modes; pygltflib's
dataclasses drop fields the specification defines, such as a node's morph `weights`). It follows the glTF 2.0 specification (Khronos, 2021, sections 3.5-3.9,
3.11 and 5) and the ratified extensions named below:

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

import base64
import io
import json
import os
import struct
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpdata.core.files import LinkRefused, read_plain
from mvpdata.ops.geometry import GeometryError, SubMesh, srgb_to_linear_u8

#: accessor componentType -> numpy dtype (glTF 2.0, 3.6.2.2)
COMPONENT_TYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
#: accessor type -> number of components
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: sampler wrap mode -> the name geometry.bilinear takes (glTF 2.0, 5.26)
WRAP_MODES = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
#: primitive modes with a surface (glTF 2.0, 3.7.2.1): 4 triangles, 5 strip, 6 fan
TRIANGLE_MODES = (4, 5, 6)

#: Extensions this reader follows, or whose absence changes no point (lights, cameras, the
#: other PBR terms, variants: a point's position and base colour do not depend on them). A file
#: that requires any other extension is refused.
SUPPORTED_EXTENSIONS = frozenset({
    "KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression",
    "KHR_mesh_quantization", "KHR_texture_transform", "KHR_materials_pbrSpecularGlossiness",
    "KHR_materials_unlit", "EXT_texture_webp", "KHR_texture_basisu", "KHR_lights_punctual",
    "KHR_materials_emissive_strength", "KHR_materials_ior", "KHR_materials_specular",
    "KHR_materials_transmission", "KHR_materials_volume", "KHR_materials_clearcoat",
    "KHR_materials_sheen", "KHR_materials_iridescence", "KHR_materials_anisotropy",
    "KHR_materials_dispersion", "KHR_materials_diffuse_transmission", "KHR_materials_variants",
    "KHR_xmp_json_ld", "KHR_animation_pointer", "KHR_node_visibility",
})

#: An alpha below this is a texel no viewer shows: BLEND drops it (half a step of 8 bits).
BLEND_CUTOFF = 0.5 / 255.0


def _decode_draco(data: bytes):
    import DracoPy

    return DracoPy.decode(data)


class GltfError(GeometryError):
    """A glTF file read wrongly or refused; the message is the reason (the caller adds the path)."""


def _get(obj, name, default=None):
    """A field of a glTF object, default when absent, null, or when the object is not an object."""
    value = obj.get(name) if isinstance(obj, dict) else None
    return default if value is None else value


def _ext(obj) -> dict:
    ext = _get(obj, "extensions", {})
    return ext if isinstance(ext, dict) else {}


def _index(value, n: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < n:
        raise GltfError(f"{what} {value!r} is not an index below {n}")
    return value


# --------------------------------------------------------------------------- file and URIs
def resolve_uri(base: Path, uri: str) -> Path | bytes:
    """A glTF URI: the bytes of a data URI, or the path of a relative file (percent-decoded, glTF
    2.0 3.3: URIs are RFC 3986 references). URLs with a scheme and absolute paths are refused:
    nothing is fetched, and a file names what lies beside it."""
    if uri.startswith("data:"):
        head, sep, payload = uri.partition(",")
        if not sep:
            raise GltfError("a data URI with no ','")
        if head.endswith(";base64"):
            try:
                return base64.b64decode(payload, validate=False)
            except ValueError as exc:
                raise GltfError(f"a data URI that is not base64: {exc}") from None
        return urllib.parse.unquote_to_bytes(payload)
    parsed = urllib.parse.urlsplit(uri)
    if parsed.scheme or parsed.netloc:
        raise GltfError(f"URI {uri[:80]!r} names an outside resource (only relative files and data URIs are read)")
    rel = urllib.parse.unquote(parsed.path)
    if not rel or os.path.isabs(rel):
        raise GltfError(f"URI {uri[:80]!r} is not a relative file name")
    return base / rel


# --------------------------------------------------------------------------- the document
@dataclass
class Document:
    """A parsed glTF file with its buffers and decoded buffer views (bytes each)."""

    doc: dict
    path: Path
    buffers: list[bytes | None]
    views: list[bytes | None]
    files: list[tuple[Path, bytes]] = field(default_factory=list)  # every external file read, with its bytes
    images: dict = field(default_factory=dict)

    def list(self, name: str) -> list:
        value = self.doc.get(name)
        return value if isinstance(value, list) else []


GLB_MAGIC, GLB_JSON, GLB_BIN = b"glTF", 0x4E4F534A, 0x004E4942


def parse_glb(data: bytes) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the BIN chunk (None if absent) of a GLB file (glTF 2.0, 4.4)."""
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise GltfError("cannot parse GLB: not a GLB file (bad header)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise GltfError(f"cannot parse GLB: container version {version} (only 2 is read)")
    if length > len(data):
        raise GltfError(f"cannot parse GLB: its header says {length} bytes, the file has {len(data)} (truncated)")
    chunks, pos = [], 12
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<II", data, pos)
        if pos + 8 + size > length:
            raise GltfError(f"cannot parse GLB: the chunk at byte {pos} runs past the end of the file")
        chunks.append((kind, data[pos + 8:pos + 8 + size]))
        pos += 8 + size
    if not chunks or chunks[0][0] != GLB_JSON:
        raise GltfError("cannot parse GLB: its first chunk is not JSON")
    bin_ = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == GLB_BIN else None
    return chunks[0][1], bin_


def _load_document(data: bytes, glb: bool) -> tuple[dict, bytes | None]:
    """The document as plain JSON (dicts and lists: every field the file has, none dropped) and
    the GLB's BIN chunk."""
    js, blob = parse_glb(data) if glb else (data, None)
    try:
        doc = json.loads(js.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise GltfError(f"cannot parse glTF: the JSON is malformed ({str(exc)[:120]})") from None
    if not isinstance(doc, dict):
        raise GltfError(f"cannot parse glTF: the JSON is a {type(doc).__name__}, not an object")
    return doc, blob


def open_document(path: Path, data: bytes, ext: str) -> Document:
    """Parse the file, check its required extensions, load its buffers and decode its views."""
    glb = ext == "glb" or data[:4] == GLB_MAGIC
    doc, blob = _load_document(data, glb)
    version = str(_get(_get(doc, "asset", {}), "version", "2.0"))
    if not version.startswith("2."):
        raise GltfError(f"glTF version {version} (only 2.x is read)")
    required = [e for e in (_get(doc, "extensionsRequired", []) or []) if isinstance(e, str)]
    unsupported = sorted(set(required) - SUPPORTED_EXTENSIONS)
    if unsupported:
        raise GltfError(f"requires the unsupported extension{'s' * (len(unsupported) > 1)} {', '.join(unsupported)}")
    d = Document(doc=doc, path=path, buffers=[], views=[])
    for i, buf in enumerate(d.list("buffers")):
        uri = _get(buf, "uri")
        if uri is None:
            # the GLB's BIN chunk (buffer 0), or a meshopt fallback buffer that holds no data
            d.buffers.append(blob if i == 0 and blob is not None else None)
            continue
        d.buffers.append(_read_uri(d, str(uri), f"buffer {i}"))
    for i, view in enumerate(d.list("bufferViews")):
        d.views.append(_view_bytes(d, i, view))
    return d


def _read_uri(d: Document, uri: str, what: str) -> bytes:
    target = resolve_uri(d.path.parent, uri)
    if isinstance(target, bytes):
        return target
    try:
        data = read_plain(target, links=True)
    except FileNotFoundError:
        raise GltfError(f"missing file {target} (named by {what})") from None
    except LinkRefused as exc:
        raise GltfError(f"{exc} (named by {what})") from None
    except OSError as exc:
        raise GltfError(f"cannot read {target} (named by {what}): {exc.strerror or exc}") from None
    d.files.append((target, data))
    return data


def _slice(buf: bytes | None, offset, length, what: str) -> bytes | None:
    if buf is None:
        return None
    if not isinstance(offset, int) or not isinstance(length, int) or offset < 0 or length < 0 \
            or offset + length > len(buf):
        raise GltfError(f"{what} (bytes {offset}..{offset}+{length}) lies outside its buffer ({len(buf)} bytes)")
    return buf[offset:offset + length]


def _view_bytes(d: Document, i: int, view) -> bytes | None:
    """The bytes of buffer view i, decoded first where EXT_/KHR_meshopt_compression packs it."""
    ext = _ext(view)
    mo = ext.get("EXT_meshopt_compression") or ext.get("KHR_meshopt_compression")
    if isinstance(mo, dict):
        return _meshopt_view(d, i, mo)
    b = _index(_get(view, "buffer"), len(d.buffers), f"bufferView {i}: buffer")
    return _slice(d.buffers[b], _get(view, "byteOffset", 0), _get(view, "byteLength"), f"bufferView {i}")


def _meshopt_view(d: Document, i: int, mo: dict) -> bytes:
    """Decode one meshopt-compressed buffer view (EXT_meshopt_compression: ATTRIBUTES, TRIANGLES,
    INDICES; filters NONE, OCTAHEDRAL, QUATERNION, EXPONENTIAL) with zeux's meshoptimizer."""
    import meshoptimizer

    b = _index(mo.get("buffer"), len(d.buffers), f"bufferView {i}: meshopt buffer")
    src = _slice(d.buffers[b], mo.get("byteOffset", 0), mo.get("byteLength"), f"bufferView {i} (meshopt)")
    if src is None:
        raise GltfError(f"bufferView {i}: meshopt data in a buffer with no bytes")
    count, stride = mo.get("count"), mo.get("byteStride")
    mode, filt = mo.get("mode", "ATTRIBUTES"), mo.get("filter", "NONE")
    if not isinstance(count, int) or not isinstance(stride, int) or count < 0 or stride <= 0:
        raise GltfError(f"bufferView {i}: meshopt count/byteStride {count!r}/{stride!r}")
    try:
        if mode == "ATTRIBUTES":
            out = meshoptimizer.decode_vertex_buffer(count, stride, src)  # float32 view of count*stride bytes
            raw = np.ascontiguousarray(out).view(np.uint8).reshape(-1)
            if filt != "NONE":
                fn = {"OCTAHEDRAL": meshoptimizer.decode_filter_oct, "QUATERNION": meshoptimizer.decode_filter_quat,
                      "EXPONENTIAL": meshoptimizer.decode_filter_exp}.get(filt)
                if fn is None:
                    raise GltfError(f"bufferView {i}: meshopt filter {filt!r} is not supported")
                raw = np.ascontiguousarray(fn(raw, count, stride)).view(np.uint8).reshape(-1)
        elif mode in ("TRIANGLES", "INDICES"):
            fn = meshoptimizer.decode_index_buffer if mode == "TRIANGLES" else meshoptimizer.decode_index_sequence
            out = fn(count, stride, src)  # count*stride bytes packed in a uint32 array
            raw = np.ascontiguousarray(out).view(np.uint8).reshape(-1)
        else:
            raise GltfError(f"bufferView {i}: meshopt mode {mode!r} is not supported")
    except GltfError:
        raise
    except (ValueError, RuntimeError) as exc:
        raise GltfError(f"bufferView {i}: cannot decode meshopt data ({mode}): {exc}") from None
    return raw[:count * stride].tobytes()


# --------------------------------------------------------------------------- accessors
def read_accessor(d: Document, index) -> np.ndarray:
    """Accessor `index` as an array (count, components): float64 for float and normalized types
    (normalized integers mapped to [0, 1] or [-1, 1] as glTF 2.0 3.11 says), int64 otherwise;
    byteStride and sparse substitution applied; no bufferView means zeros."""
    accessors = d.list("accessors")
    a = accessors[_index(index, len(accessors), "accessor")]
    ctype, atype, count = _get(a, "componentType"), _get(a, "type"), _get(a, "count")
    if ctype not in COMPONENT_TYPES or atype not in TYPE_SIZES:
        raise GltfError(f"accessor {index}: componentType {ctype!r} / type {atype!r} is not glTF's")
    if not isinstance(count, int) or count < 0:
        raise GltfError(f"accessor {index}: count {count!r}")
    dt, ncomp = np.dtype(COMPONENT_TYPES[ctype]).newbyteorder("<"), TYPE_SIZES[atype]
    bv = _get(a, "bufferView")
    if bv is None:
        arr = np.zeros((count, ncomp), dt)
    else:
        arr = _strided(d, _index(bv, len(d.views), f"accessor {index}: bufferView"), _get(a, "byteOffset", 0),
                       count, ncomp, dt, f"accessor {index}")
    sparse = _get(a, "sparse")
    if sparse is not None and _get(sparse, "count", 0):
        n = _get(sparse, "count")
        ind, val = _get(sparse, "indices"), _get(sparse, "values")
        ict = _get(ind, "componentType")
        if ict not in (5121, 5123, 5125):
            raise GltfError(f"accessor {index}: sparse indices componentType {ict!r}")
        idx = _strided(d, _index(_get(ind, "bufferView"), len(d.views), f"accessor {index}: sparse indices"),
                       _get(ind, "byteOffset", 0), n, 1, np.dtype(COMPONENT_TYPES[ict]).newbyteorder("<"),
                       f"accessor {index} sparse indices", packed=True)[:, 0].astype(np.int64)
        vals = _strided(d, _index(_get(val, "bufferView"), len(d.views), f"accessor {index}: sparse values"),
                        _get(val, "byteOffset", 0), n, ncomp, dt, f"accessor {index} sparse values", packed=True)
        if len(idx) and (idx.min() < 0 or idx.max() >= count):
            raise GltfError(f"accessor {index}: a sparse index lies outside its {count} elements")
        arr = arr.copy()
        arr[idx] = vals
    if dt.kind == "f":
        return arr.astype(np.float64)
    if _get(a, "normalized", False):
        info = np.iinfo(dt)
        out = arr.astype(np.float64) / info.max
        return np.maximum(out, -1.0) if info.min < 0 else out
    return arr.astype(np.int64)


def _strided(d: Document, view: int, offset, count: int, ncomp: int, dt: np.dtype, what: str, *,
             packed: bool = False) -> np.ndarray:
    """count elements of ncomp dt values from a buffer view at offset, as (count, ncomp): at the
    view's byteStride (a meshopt view's own where it sets none), or packed (sparse indices and
    values, which the specification packs tightly)."""
    buf = d.views[view]
    if buf is None:
        raise GltfError(f"{what}: its buffer view has no data (a buffer with no URI)")
    elem = ncomp * dt.itemsize
    stride = None
    if not packed:
        stride = _get(d.list("bufferViews")[view], "byteStride")
        ext = _ext(d.list("bufferViews")[view])
        mo = ext.get("EXT_meshopt_compression") or ext.get("KHR_meshopt_compression")
        if stride is None and isinstance(mo, dict) and mo.get("mode", "ATTRIBUTES") == "ATTRIBUTES":
            stride = mo.get("byteStride")
    stride = stride or elem
    if not isinstance(offset, int) or offset < 0 or not isinstance(stride, int) or stride < elem:
        raise GltfError(f"{what}: byteOffset {offset!r} / byteStride {stride!r}")
    if count and offset + stride * (count - 1) + elem > len(buf):
        raise GltfError(f"{what}: {count} elements of {elem} bytes (stride {stride}) from byte {offset} "
                        f"read past its buffer view ({len(buf)} bytes)")
    if count == 0:
        return np.zeros((0, ncomp), dt)
    raw = np.frombuffer(buf, np.uint8)
    rows = np.lib.stride_tricks.as_strided(raw[offset:], shape=(count, elem), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dt).reshape(count, ncomp)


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
    m = _get(node, "matrix")
    if m is not None and len(m) == 16 and list(m) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]:
        return np.asarray(m, dtype=np.float64).reshape(4, 4).T
    out = np.eye(4)
    t, r, s = _get(node, "translation"), _get(node, "rotation"), _get(node, "scale")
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
        s = _get(d.doc, "scene", 0)
        roots = _get(scenes[_index(s, len(scenes), "scene")], "nodes", []) or []
    else:
        children = {c for n in nodes for c in (_get(n, "children", []) or [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out: dict[int, np.ndarray] = {}
    stack = [(_index(r, len(nodes), "scene node"), np.eye(4)) for r in reversed(roots)]
    while stack:
        i, parent = stack.pop()
        if i in out:
            raise GltfError(f"node {i} is reached twice (a cycle, or a node with two parents)")
        out[i] = parent @ local_matrix(nodes[i])
        for c in reversed(_get(nodes[i], "children", []) or []):
            stack.append((_index(c, len(nodes), f"node {i}: child"), out[i]))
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
    tt = _ext(info).get("KHR_texture_transform")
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
    t = textures[_index(tex_index, len(textures), "texture")]
    ext = _ext(t)
    # the extensions' sources first (Pillow decodes WebP and, where built with it, AVIF), then the
    # core `source`: the fallback a file gives for viewers without the extension
    sources = [e["source"] for name in ("EXT_texture_webp", "EXT_texture_avif")
               if isinstance(e := ext.get(name), dict) and e.get("source") is not None]
    if _get(t, "source") is not None:
        sources.append(_get(t, "source"))
    if not sources:
        if isinstance(ext.get("KHR_texture_basisu"), dict):
            raise GltfError(f"texture {tex_index} is KTX2 / Basis Universal only (KHR_texture_basisu, no PNG/JPEG "
                            "fallback), and no KTX2 decoder is installed")
        raise GltfError(f"texture {tex_index} has no image source")
    samplers = d.list("samplers")
    wrap = ("repeat", "repeat")
    if _get(t, "sampler") is not None:
        smp = samplers[_index(_get(t, "sampler"), len(samplers), f"texture {tex_index}: sampler")]
        wrap = (WRAP_MODES.get(_get(smp, "wrapS", 10497), "repeat"), WRAP_MODES.get(_get(smp, "wrapT", 10497), "repeat"))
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
    k = _index(source, len(images), "image")
    if k in d.images:
        return d.images[k]
    im = images[k]
    if _get(im, "uri") is not None:
        data = _read_uri(d, str(_get(im, "uri")), f"image {k}")
    elif _get(im, "bufferView") is not None:
        data = d.views[_index(_get(im, "bufferView"), len(d.views), f"image {k}: bufferView")]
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
    m = materials[_index(material_index, len(materials), "material")]
    sg = _ext(m).get("KHR_materials_pbrSpecularGlossiness")
    if isinstance(sg, dict):  # the extension's diffuse is the base colour where it is given
        fac, info = sg.get("diffuseFactor") or [1.0, 1.0, 1.0, 1.0], sg.get("diffuseTexture")
    else:
        pbr = _get(m, "pbrMetallicRoughness")
        fac = _get(pbr, "baseColorFactor", [1.0, 1.0, 1.0, 1.0]) if pbr is not None else [1.0, 1.0, 1.0, 1.0]
        info = _get(pbr, "baseColorTexture") if pbr is not None else None
    fac = [float(v) for v in fac] + [1.0] * (4 - len(fac))
    col = Colour(factor=np.asarray(fac[:3], np.float32), alpha=fac[3])
    mode = _get(m, "alphaMode", "OPAQUE")
    if mode == "MASK":
        col.cutoff = float(_get(m, "alphaCutoff", 0.5))
    elif mode == "BLEND":
        col.cutoff = BLEND_CUTOFF
    if info is not None and _get(info, "index") is not None:
        rgb, alpha, col.wrap = _image(d, _get(info, "index"))
        col.texture = rgb
        col.alpha_texture = alpha if col.cutoff is not None else None
        col.texcoord = int(_get(info, "texCoord", 0))
        col.transform, override = texture_transform(info)
        if override is not None:
            col.texcoord = override
    return col


# --------------------------------------------------------------------------- primitives
def _attribute(d: Document, attrs, name: str, draco: dict | None):
    if draco is not None and name in draco["ids"]:
        return draco["attr"](name)
    index = _get(attrs, name)
    return None if index is None else read_accessor(d, index)


def _draco(d: Document, prim, ext: dict, pi: str) -> dict:
    """Decode a KHR_draco_mesh_compression primitive: its indices and the attributes it names
    (normalized integer attributes mapped by their accessors, as the extension says)."""
    bv = _index(ext.get("bufferView"), len(d.views), f"{pi}: Draco bufferView")
    data = d.views[bv]
    if data is None:
        raise GltfError(f"{pi}: Draco data in a buffer with no bytes")
    try:
        mesh = _decode_draco(bytes(data))
    except Exception as exc:  # DracoPy raises its own types for bad data
        raise GltfError(f"{pi}: cannot decode KHR_draco_mesh_compression data: {str(exc)[:120] or type(exc).__name__}") from None
    ids = ext.get("attributes") or {}
    attrs = _get(prim, "attributes")
    accessors = d.list("accessors")

    def attr(name: str) -> np.ndarray:
        a = mesh.get_attribute_by_unique_id(ids[name])
        if a is None:
            raise GltfError(f"{pi}: Draco attribute {name} (id {ids[name]}) is not in the data")
        arr = np.asarray(a["data"])
        arr = arr.reshape(len(arr), -1)
        acc = accessors[_index(_get(attrs, name), len(accessors), f"{pi}: {name} accessor")]
        if arr.dtype.kind in "iu" and _get(acc, "normalized", False):
            info = np.iinfo(np.dtype(COMPONENT_TYPES.get(_get(acc, "componentType"), arr.dtype)))
            out = arr.astype(np.float64) / info.max
            return np.maximum(out, -1.0) if info.min < 0 else out
        return arr.astype(np.float64) if arr.dtype.kind == "f" else arr.astype(np.int64)

    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1)
    return {"ids": ids, "attr": attr, "indices": faces}


def _skin_positions(d: Document, skin_index, pos: np.ndarray, attrs, draco, worlds, node_world) -> np.ndarray:
    """Linear blend skinning at rest: sum_k w_k (J_world[j_k] @ IBM[j_k]) @ v (glTF 2.0 3.7.3).
    A vertex with no weight keeps the mesh node's own transform."""
    skins = d.list("skins")
    skin = skins[_index(skin_index, len(skins), "skin")]
    joints = _get(skin, "joints", []) or []
    if not joints:
        raise GltfError(f"skin {skin_index} has no joints")
    ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    if _get(skin, "inverseBindMatrices") is not None:
        m = read_accessor(d, _get(skin, "inverseBindMatrices"))
        if m.shape != (len(joints), 16) and not (m.shape[1] == 16 and len(m) >= len(joints)):
            raise GltfError(f"skin {skin_index}: {len(m)} inverse bind matrices for {len(joints)} joints")
        ibm = m[:len(joints)].reshape(-1, 4, 4).transpose(0, 2, 1)
    nodes = d.list("nodes")
    mats = np.stack([worlds.get(_index(j, len(nodes), f"skin {skin_index}: joint"), np.eye(4)) for j in joints]) @ ibm
    total = np.zeros((len(pos), 3))
    wsum = np.zeros(len(pos))
    vh = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    k = 0
    while _get(attrs, f"JOINTS_{k}") is not None and _get(attrs, f"WEIGHTS_{k}") is not None:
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
    mode = _get(prim, "mode", 4)
    if mode not in TRIANGLE_MODES:
        return None
    attrs = _get(prim, "attributes")
    draco = None
    dext = _ext(prim).get("KHR_draco_mesh_compression")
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
    elif _get(prim, "indices") is not None:
        idx = read_accessor(d, _get(prim, "indices"))[:, 0]
    else:
        idx = np.arange(n)
    faces = triangles(idx, mode)
    if len(faces) and (faces.min() < 0 or faces.max() >= n):
        raise GltfError(f"{where}: an index lies outside its {n} vertices")
    col = material_colour(d, _get(prim, "material"))
    if _get(prim, "material") is None and default_rgb is not None:
        col.factor = srgb_to_linear_u8(np.rint(np.clip(np.asarray(default_rgb, np.float32), 0, 1) * 255))
    uv = _attribute(d, attrs, f"TEXCOORD_{col.texcoord}", draco) if col.texture is not None else None
    color0 = _attribute(d, attrs, "COLOR_0", draco)
    targets = _get(prim, "targets", []) or []
    if targets and weights is not None:
        for t, w in zip(targets, weights):
            if not w:
                continue
            def tget(name: str, t=t):
                return None if _get(t, name) is None else read_accessor(d, _get(t, name))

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
        names |= {e for e in (_get(d.doc, key, []) or []) if isinstance(e, str)}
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
        if _get(node, "mesh") is None:
            continue
        mi = _index(_get(node, "mesh"), len(meshes), f"node {i}: mesh")
        mesh = meshes[mi]
        weights = _get(node, "weights") or _get(mesh, "weights")
        for pi, prim in enumerate(_get(mesh, "primitives", []) or []):
            sub = primitive_submesh(d, mi, pi, prim, worlds[i], weights, joints, _get(node, "skin"), default_rgb)
            if sub is not None and len(sub.faces):
                subs.append(sub)
    files = list({path: data for path, data in d.files}.items())  # each file once, in the order first read
    return subs, files, extensions_used(d)
