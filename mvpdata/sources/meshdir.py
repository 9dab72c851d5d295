"""Any folder of mesh files (glb, gltf, obj, ply, stl, off), searched recursively.

The uid of a file is its path relative to the folder. glTF files are y-up by the glTF spec; other
formats are taken as z-up unless `up` says otherwise.
"""

from __future__ import annotations

from pathlib import Path

from mvpdata.sources.base import GLTF_TYPES, Item, walk_meshes


def items(root: str | Path, *, up: str = "auto") -> list[Item]:
    root = Path(root)
    out = []
    for p in walk_meshes(root):
        ext = p.suffix.lower().lstrip(".")
        file_up = ("y" if ext in GLTF_TYPES else "z") if up == "auto" else up
        out.append(Item(uid=p.relative_to(root).as_posix(), path=str(p), kind="mesh", up=file_up))
    return out
