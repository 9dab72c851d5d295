"""What a source yields: items with a uid and a way to load them, plus file hashing helpers.

Sources know nothing of sampling; loading runs inside the workers, so each item is plain data
(picklable) and `load_item` is a module-level function.
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpdata.core.files import LinkRefused, read_plain
from mvpdata.ops.geometry import Y_UP_TO_Z_UP, GeometryError, SubMesh, submeshes_from_trimesh

#: Mesh formats a mesh folder is searched for (lower-case extensions).
MESH_EXTENSIONS = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")
#: 3D formats a mesh folder is searched for too, so that each is listed and refused with its
#: reason instead of vanishing from the build: neither trimesh nor this project reads them
#: (FBX and .blend are Objaverse's and Sketchfab's commonest sources; convert them to glb first).
UNREAD_EXTENSIONS = (".fbx", ".blend", ".dae", ".3ds", ".max", ".c4d", ".ma", ".mb", ".usd", ".usda", ".usdc",
                     ".usdz", ".abc", ".x3d", ".wrl", ".3mf")
GLTF_TYPES = ("glb", "gltf")


class LoadError(GeometryError):
    """A file that cannot be read or parsed; the message is the one-line reason."""


@dataclass
class Item:
    """One object of a source.

    uid: the object's id in the store; path: the main file (a mesh or a URDF); kind: "mesh" or
    "urdf"; up: "y" or "z", the up axis of the file's frame; license: the object's licence if known;
    default_rgb: sRGB floats for surfaces with no material (a URDF's rgba, say)."""

    uid: str
    path: str
    kind: str = "mesh"
    up: str = "z"
    license: str | None = None
    default_rgb: tuple[float, float, float] | None = None
    extra: dict = field(default_factory=dict)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_record(path: str | Path, data: bytes | None = None) -> dict:
    """{"path", "size", "sha256", "mtime_ns"} of one input file (data: its bytes, if already read).

    The mtime lets a later up-to-date check skip hashing a file nobody touched
    (core.manifest.inputs_changed); the sha256 decides."""
    if data is None:
        data = Path(path).read_bytes()
    return {"path": str(path), "size": len(data), "sha256": sha256_bytes(data), "mtime_ns": os.stat(path).st_mtime_ns}


def _obj_sidecars(path: Path, data: bytes) -> list[Path]:
    """The mtl files an OBJ names and the texture maps those name, that exist on disk."""
    out = []
    text = data.decode("utf-8", errors="replace")
    for lib in re.findall(r"^\s*mtllib\s+(.+?)\s*$", text, flags=re.M):
        mtl = path.parent / lib
        if mtl.is_file():
            out.append(mtl)
            mtext = mtl.read_text(errors="replace")
            for tex in re.findall(r"^\s*map_\w+\s+(?:-\S+\s+\S+\s+)*(.+?)\s*$", mtext, flags=re.M):
                p = mtl.parent / tex
                if p.is_file() and p not in out:
                    out.append(p)
    return out


def load_mesh_file(path: str | Path, *, default_rgb=None) -> tuple[list[SubMesh], list[dict]]:
    """Read one mesh file (and the files it names) into SubMeshes in the file's own frame.

    Returns the sub-meshes and the input-file records (path, size, sha256). Raises LoadError with
    a reason naming the file."""
    import trimesh

    path = Path(path)
    try:  # a FIFO would block a plain read, a folder fail oddly: refused by name
        data = read_plain(path, links=True)
    except LinkRefused as exc:  # its message names the path
        raise LoadError(str(exc)) from None
    except OSError as exc:
        raise LoadError(f"{path}: cannot read: {exc.strerror or exc}") from None
    ext = path.suffix.lower().lstrip(".")
    if "." + ext not in MESH_EXTENSIONS:
        readable = ", ".join(e.lstrip(".") for e in MESH_EXTENSIONS)
        raise LoadError(f"{path}: unsupported format '.{ext}' (read: {readable}; convert it to glb first)")
    if len(data) == 0:
        raise LoadError(f"{path}: empty file")
    if ext in GLTF_TYPES:  # this project's glTF reader (sources/gltf.py), not trimesh's
        from mvpdata.sources.gltf import load_gltf

        try:
            subs, files, extensions = load_gltf(path, data, ext, default_rgb=default_rgb)
        except GeometryError as exc:
            raise LoadError(f"{path}: {exc}") from None
        records = [dict(file_record(path, data), gltf_extensions=extensions)]
        records += [file_record(p, b) for p, b in files]
        return subs, records
    sidecars = _obj_sidecars(path, data) if ext == "obj" else []
    records = [file_record(path, data)] + [file_record(p) for p in sidecars]
    if ext == "obj":
        for lib in re.findall(r"^\s*mtllib\s+(.+?)\s*$", data.decode("utf-8", "replace"), flags=re.M):
            mtl = path.parent / lib
            if mtl.is_file():
                for tex in re.findall(r"^\s*map_Kd\s+(?:-\S+\s+\S+\s+)*(.+?)\s*$", mtl.read_text(errors="replace"), flags=re.M):
                    if not (mtl.parent / tex).is_file():
                        raise LoadError(f"{path}: missing texture file {mtl.parent / tex} (named by {mtl.name})")
    resolver = trimesh.resolvers.FilePathResolver(str(path.parent))
    try:
        scene = trimesh.load(
            io.BytesIO(data), file_type=ext, resolver=resolver, process=False, force="scene"
        )
    except Exception as exc:  # trimesh raises many types for bad files
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LoadError(f"{path}: cannot parse {ext}: {msg[:200]}") from None
    subs = submeshes_from_trimesh(scene, **({"default_rgb": default_rgb} if default_rgb else {}))
    return subs, records


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def load_urdf_visuals(path: str | Path) -> tuple[list[SubMesh], list[dict]]:
    """The visual meshes of a single-body URDF, each with its origin and scale applied.

    A visual's material rgba colours its untextured surfaces, as pybullet shows them."""
    path = Path(path)
    try:
        data = path.read_bytes()
        root = ET.fromstring(data)
    except (OSError, ET.ParseError) as exc:
        raise LoadError(f"{path}: cannot read URDF: {exc}") from None
    records = [file_record(path, data)]
    subs: list[SubMesh] = []
    for visual in root.iter("visual"):
        mesh = visual.find("geometry/mesh")
        if mesh is None:
            continue
        origin = visual.find("origin")
        xyz = np.array([float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
        color = visual.find("material/color")
        rgb = tuple(float(v) for v in color.get("rgba").split()[:3]) if color is not None else None
        mesh_subs, mesh_records = load_mesh_file(path.parent / mesh.get("filename"), default_rgb=rgb)
        rot = _rpy_matrix(rpy)
        for s in mesh_subs:
            s.vertices = (s.vertices * scale) @ rot.T + xyz
        subs += mesh_subs
        records += [r for r in mesh_records if r not in records]
    return subs, records


def dress(subs: list[SubMesh], texture: np.ndarray, *, repeats: int = 1, tint=(1.0, 1.0, 1.0)) -> None:
    """Replace the sub-meshes' colours by a texture (h, w, 3) uint8 sRGB wrapped around the whole
    object by a cylindrical projection about its z axis (u: the angle, v: the height, each over
    `repeats` copies) and multiplied by tint (linear RGB). In place."""
    allv = np.concatenate([s.vertices for s in subs])
    lo, hi = allv.min(0), allv.max(0)
    centre, height = (lo + hi) / 2, max(float(hi[2] - lo[2]), 1e-9)
    for s in subs:
        d = s.vertices - centre
        u = (np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi) + 0.5) * repeats
        v = (s.vertices[:, 2] - lo[2]) / height * repeats
        s.uv, s.texture = np.stack([u, v], 1), texture
        s.factor = np.asarray(tint, np.float32)
        s.vertex_colors = s.face_colors = None


@functools.lru_cache(maxsize=32)
def _texture_image(path: str) -> tuple[np.ndarray, dict]:
    """A texture image (h, w, 3) uint8 and its file record, read once a process: the textured
    source's 19 images dress 1013 objects."""
    from PIL import Image

    try:
        data = Path(path).read_bytes()
        with Image.open(io.BytesIO(data)) as im:
            texture = np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (OSError, ValueError) as exc:
        raise LoadError(f"{path}: cannot read the texture image: {exc}") from None
    texture.flags.writeable = False  # shared by every object that wears it
    return texture, file_record(path, data)


def load_item(item: Item) -> tuple[list[SubMesh], list[dict]]:
    """Load an item into z-up SubMeshes and its input-file records (a dressed item: its texture
    applied by `dress`, the image among the records)."""
    if item.kind == "urdf":
        subs, records = load_urdf_visuals(item.path)
    else:
        subs, records = load_mesh_file(item.path, default_rgb=item.default_rgb)
    if item.up == "y":
        for s in subs:
            s.vertices = s.vertices @ Y_UP_TO_Z_UP.T
    spec = item.extra.get("dress")
    if spec and subs:
        texture, record = _texture_image(spec["texture"])
        dress(subs, texture, repeats=int(spec.get("repeats", 1)), tint=spec.get("tint", (1.0, 1.0, 1.0)))
        records.append(dict(record))
    if item.license is not None:
        for r in records[:1]:
            r["license"] = item.license
    return subs, records


def relpath_uid(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix()


def walk_meshes(root: Path) -> list[Path]:
    """Every mesh file below root (recursively, into linked folders too, each real folder once),
    and every file of a 3D format that is not read (UNREAD_EXTENSIONS: refused by name when
    loaded), sorted by relative path."""
    out = []
    seen: set[str] = set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:  # a link back up the tree, or a second link to one folder
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames.sort()
        for name in filenames:
            if Path(name).suffix.lower() in MESH_EXTENSIONS + UNREAD_EXTENSIONS:
                out.append(Path(dirpath) / name)
    return sorted(out, key=lambda p: p.relative_to(root).as_posix())
