"""A glTF 2.0 file's document, buffers and accessors (glTF 2.0, sections 3.3, 3.5, 3.6, 3.11 and
4.4; EXT_/KHR_meshopt_compression): what sources/gltf.py reads its meshes and materials from.
Every refusal is a GltfError whose message is the reason (the caller adds the path)."""

from __future__ import annotations

import base64
import json
import os
import struct
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpdata.core.files import LinkRefused, read_plain
from mvpdata.ops.geometry import GeometryError

#: accessor componentType -> numpy dtype (glTF 2.0, 3.6.2.2)
COMPONENT_TYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
#: accessor type -> number of components
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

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


class GltfError(GeometryError):
    """A glTF file read wrongly or refused; the message is the reason (the caller adds the path)."""


def value_of(obj, name, default=None):
    """A field of a glTF object, default when absent, null, or when the object is not an object."""
    value = obj.get(name) if isinstance(obj, dict) else None
    return default if value is None else value


def extensions_of(obj) -> dict:
    ext = value_of(obj, "extensions", {})
    return ext if isinstance(ext, dict) else {}


def index_below(value, n: int, what: str) -> int:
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
    version = str(value_of(value_of(doc, "asset", {}), "version", "2.0"))
    if not version.startswith("2."):
        raise GltfError(f"glTF version {version} (only 2.x is read)")
    required = [e for e in (value_of(doc, "extensionsRequired", []) or []) if isinstance(e, str)]
    unsupported = sorted(set(required) - SUPPORTED_EXTENSIONS)
    if unsupported:
        raise GltfError(f"requires the unsupported extension{'s' * (len(unsupported) > 1)} {', '.join(unsupported)}")
    d = Document(doc=doc, path=path, buffers=[], views=[])
    for i, buf in enumerate(d.list("buffers")):
        uri = value_of(buf, "uri")
        if uri is None:
            # the GLB's BIN chunk (buffer 0), or a meshopt fallback buffer that holds no data
            d.buffers.append(blob if i == 0 and blob is not None else None)
            continue
        d.buffers.append(read_uri(d, str(uri), f"buffer {i}"))
    for i, view in enumerate(d.list("bufferViews")):
        d.views.append(_view_bytes(d, i, view))
    return d


def read_uri(d: Document, uri: str, what: str) -> bytes:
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
    ext = extensions_of(view)
    mo = ext.get("EXT_meshopt_compression") or ext.get("KHR_meshopt_compression")
    if isinstance(mo, dict):
        return _meshopt_view(d, i, mo)
    b = index_below(value_of(view, "buffer"), len(d.buffers), f"bufferView {i}: buffer")
    return _slice(d.buffers[b], value_of(view, "byteOffset", 0), value_of(view, "byteLength"), f"bufferView {i}")


def _meshopt_view(d: Document, i: int, mo: dict) -> bytes:
    """Decode one meshopt-compressed buffer view (EXT_meshopt_compression: ATTRIBUTES, TRIANGLES,
    INDICES; filters NONE, OCTAHEDRAL, QUATERNION, EXPONENTIAL) with zeux's meshoptimizer."""
    import meshoptimizer

    b = index_below(mo.get("buffer"), len(d.buffers), f"bufferView {i}: meshopt buffer")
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
    a = accessors[index_below(index, len(accessors), "accessor")]
    ctype, atype, count = value_of(a, "componentType"), value_of(a, "type"), value_of(a, "count")
    if ctype not in COMPONENT_TYPES or atype not in TYPE_SIZES:
        raise GltfError(f"accessor {index}: componentType {ctype!r} / type {atype!r} is not glTF's")
    if not isinstance(count, int) or count < 0:
        raise GltfError(f"accessor {index}: count {count!r}")
    dt, ncomp = np.dtype(COMPONENT_TYPES[ctype]).newbyteorder("<"), TYPE_SIZES[atype]
    bv = value_of(a, "bufferView")
    if bv is None:
        arr = np.zeros((count, ncomp), dt)
    else:
        arr = _strided(d, index_below(bv, len(d.views), f"accessor {index}: bufferView"), value_of(a, "byteOffset", 0),
                       count, ncomp, dt, f"accessor {index}")
    sparse = value_of(a, "sparse")
    if sparse is not None and value_of(sparse, "count", 0):
        n = value_of(sparse, "count")
        ind, val = value_of(sparse, "indices"), value_of(sparse, "values")
        ict = value_of(ind, "componentType")
        if ict not in (5121, 5123, 5125):
            raise GltfError(f"accessor {index}: sparse indices componentType {ict!r}")
        idx = _strided(d, index_below(value_of(ind, "bufferView"), len(d.views), f"accessor {index}: sparse indices"),
                       value_of(ind, "byteOffset", 0), n, 1, np.dtype(COMPONENT_TYPES[ict]).newbyteorder("<"),
                       f"accessor {index} sparse indices", packed=True)[:, 0].astype(np.int64)
        vals = _strided(d, index_below(value_of(val, "bufferView"), len(d.views), f"accessor {index}: sparse values"),
                        value_of(val, "byteOffset", 0), n, ncomp, dt, f"accessor {index} sparse values", packed=True)
        if len(idx) and (idx.min() < 0 or idx.max() >= count):
            raise GltfError(f"accessor {index}: a sparse index lies outside its {count} elements")
        arr = arr.copy()
        arr[idx] = vals
    if dt.kind == "f":
        return arr.astype(np.float64)
    if value_of(a, "normalized", False):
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
        stride = value_of(d.list("bufferViews")[view], "byteStride")
        ext = extensions_of(d.list("bufferViews")[view])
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
