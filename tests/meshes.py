"""Real mesh files for the tests, written with trimesh or, where trimesh's exporter cannot say it
(a texture, a factor and COLOR_0 together), as a hand-assembled GLB following the glTF 2.0 spec."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image


def quad(size: float = 1.0, z: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square in the xy plane: vertices (4, 3), faces (2, 3), uv (4, 2)."""
    v = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], dtype=np.float32)
    f = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float32)
    return v, f, uv


def png_bytes(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def write_glb(path: Path, *, vertices, faces, uv=None, texture=None, factor=None, colors=None,
              translation=None, mode: int = 4) -> Path:
    """A one-mesh GLB. texture: (h, w, 3) uint8 image; factor: RGBA floats; colors: (n, 4) float
    COLOR_0; translation: a node translation; mode 0 makes a point-only primitive."""
    blobs, views, accessors = [], [], []

    def add(arr: np.ndarray, kind: str, ctype: int, target=None) -> int:
        data = np.ascontiguousarray(arr).tobytes()
        offset = sum(len(b) for b in blobs)
        blobs.append(data + b"\0" * (-len(data) % 4))
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data)}
        if target:
            view["target"] = target
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": int(arr.shape[0]), "type": kind}
        if kind == "VEC3" and ctype == 5126:
            acc["min"] = np.asarray(arr).min(axis=0).tolist()
            acc["max"] = np.asarray(arr).max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    attrs = {"POSITION": add(np.asarray(vertices, np.float32), "VEC3", 5126, 34962)}
    prim: dict = {"attributes": attrs, "mode": mode}
    if faces is not None and mode == 4:
        prim["indices"] = add(np.asarray(faces, np.uint32).reshape(-1), "SCALAR", 5125, 34963)
    if uv is not None:
        attrs["TEXCOORD_0"] = add(np.asarray(uv, np.float32), "VEC2", 5126, 34962)
    if colors is not None:
        attrs["COLOR_0"] = add(np.asarray(colors, np.float32), "VEC4", 5126, 34962)
    doc: dict = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
                 "nodes": [{"mesh": 0}], "meshes": [{"primitives": [prim]}], "accessors": accessors,
                 "bufferViews": views}
    if translation is not None:
        doc["nodes"][0]["translation"] = list(map(float, translation))
    if texture is not None or factor is not None:
        pbr: dict = {"metallicFactor": 0.0}
        if factor is not None:
            pbr["baseColorFactor"] = list(map(float, factor))
        if texture is not None:
            img = png_bytes(texture)
            offset = sum(len(b) for b in blobs)
            blobs.append(img + b"\0" * (-len(img) % 4))
            views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(img)})
            doc["images"] = [{"bufferView": len(views) - 1, "mimeType": "image/png"}]
            doc["samplers"] = [{}]
            doc["textures"] = [{"source": 0, "sampler": 0}]
            pbr["baseColorTexture"] = {"index": 0}
        doc["materials"] = [{"pbrMetallicRoughness": pbr}]
        prim["material"] = 0
    binary = b"".join(blobs)
    doc["buffers"] = [{"byteLength": len(binary)}]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + binary
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    return path


def write_textured_obj(folder: Path, name: str, texture_rgb, kd=(1.0, 1.0, 1.0), with_texture=True) -> Path:
    """An OBJ quad with an mtl; map_Kd a solid-colour PNG when with_texture."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"newmtl m\nKd {kd[0]} {kd[1]} {kd[2]}\n"]
    if with_texture:
        Image.fromarray(np.full((8, 8, 3), texture_rgb, np.uint8)).save(folder / f"{name}.png")
        lines.append(f"map_Kd {name}.png\n")
    (folder / f"{name}.mtl").write_text("".join(lines))
    (folder / f"{name}.obj").write_text(
        f"mtllib {name}.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "usemtl m\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    return folder / f"{name}.obj"


def write_corpus(root: Path) -> dict[str, str]:
    """A small corpus of good and broken files; returns uid -> what the file is."""
    root.mkdir(parents=True, exist_ok=True)
    what = {}
    v, f, uv = quad()
    write_glb(root / "textured.glb", vertices=v, faces=f, uv=uv, texture=np.full((4, 4, 3), (200, 100, 50), np.uint8))
    what["textured.glb"] = "ok"
    write_glb(root / "factor.glb", vertices=v, faces=f, factor=(0.0, 1.0, 0.0, 1.0))
    what["factor.glb"] = "ok"
    (root / "sub").mkdir()
    trimesh.creation.box(extents=(1, 2, 3)).export(root / "sub" / "box.ply")
    what["sub/box.ply"] = "ok"
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.visual.vertex_colors = np.tile([10, 200, 30, 255], (len(mesh.vertices), 1))
    mesh.export(root / "vcolor.ply")
    what["vcolor.ply"] = "ok"
    trimesh.creation.cylinder(radius=0.5, height=1.0).export(root / "cyl.stl")
    what["cyl.stl"] = "ok"
    write_textured_obj(root / "objdir", "tile", (30, 60, 90))
    what["objdir/tile.obj"] = "ok"
    (root / "corrupt.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage that is not a glb")
    what["corrupt.glb"] = "failed"
    (root / "empty.obj").write_text("# nothing here\n")
    what["empty.obj"] = "failed"
    write_glb(root / "points_only.glb", vertices=np.random.default_rng(0).random((50, 3)), faces=None, mode=0)
    what["points_only.glb"] = "failed"
    bad = v.copy()
    bad[1, 0] = np.nan
    write_glb(root / "nan.glb", vertices=bad, faces=f)
    what["nan.glb"] = "failed"
    (root / "missing_tex").mkdir()
    (root / "missing_tex" / "m.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd nowhere.png\n")
    (root / "missing_tex" / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\n")
    what["missing_tex/m.obj"] = "failed"
    return what
