"""A Panda that renders four times faster: pybullet_data's URDF with decimated visual meshes.

pybullet_data's Panda has 102K visual triangles, textured from a colour palette; TinyRenderer
spends 17 of the 21 ms of a 128 x 128 image on them. `panda_urdf()` writes (once per machine, in
a cache folder) a copy of the URDF whose visuals are the same meshes with each face's palette
colour baked in, split by colour and decimated (quadric error, Open3D) to about an eighth; the
collision meshes, joints and inertias are the original ones, so the simulation is unchanged.
The result is deterministic: the same pybullet_data gives the same files, so camera images stay
reproducible to the byte.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

VERSION = 1
KEEP = 0.125  # share of each mesh's triangles kept
MIN_FACES = 48


def cache_dir() -> Path:
    """MVPDATA_CACHE, else ~/.cache/mvpdata (else the temp folder when home is not writable)."""
    env = os.environ.get("MVPDATA_CACHE")
    if env:
        return Path(env)
    home = Path.home() / ".cache" / "mvpdata"
    try:
        home.mkdir(parents=True, exist_ok=True)
        return home
    except OSError:
        return Path(tempfile.gettempdir()) / "mvpdata-cache"


def _source() -> tuple[Path, str]:
    import pybullet_data

    root = Path(pybullet_data.getDataPath()) / "franka_panda"
    urdf = (root / "panda.urdf").read_text()
    h = hashlib.sha256(f"{VERSION} {KEEP} {MIN_FACES}".encode())
    h.update(urdf.encode())
    for f in sorted((root / "meshes" / "visual").iterdir()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return root, h.hexdigest()[:16]


def panda_urdf() -> str:
    """Path of the low-poly Panda URDF, built on first use."""
    root, digest = _source()
    out = cache_dir() / f"panda-lowpoly-{digest}"
    urdf = out / "panda.urdf"
    if urdf.exists():
        return str(urdf)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".panda-", dir=out.parent))
    try:
        _build(root, tmp)
        try:
            os.replace(tmp, out)  # atomic: another process may have finished first
        except OSError:
            if not urdf.exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return str(urdf)


def baked_faces(path: Path) -> list[tuple[np.ndarray, np.ndarray, tuple[int, int, int]]]:
    """A visual OBJ as [(vertices (n, 3), faces (f, 3), sRGB colour)], one entry per colour: each
    face takes its palette colour (the texture at its centroid's UV, or the material colour)."""
    import trimesh

    from mvpdata.ops.geometry import bilinear, linear_to_srgb_u8, submeshes_from_trimesh

    subs = submeshes_from_trimesh(trimesh.load(str(path), process=False))
    out: dict[tuple, list] = {}
    for sm in subs:
        if sm.textured:
            uv = sm.uv[sm.faces].mean(axis=1)
            lin = bilinear(sm.texture, uv) * sm.factor
        elif sm.face_colors is not None:
            lin = sm.face_colors
        elif sm.vertex_colors is not None:
            lin = sm.vertex_colors[sm.faces].mean(axis=1)
        else:
            lin = np.tile(sm.factor, (len(sm.faces), 1))
        srgb = linear_to_srgb_u8(np.clip(lin, 0, 1))
        keys = [tuple(int(c) for c in (row // 8) * 8 + 4) for row in srgb.astype(np.int64)]
        for key in sorted(set(keys)):
            sel = np.array([k == key for k in keys])
            out.setdefault(key, []).append((sm.vertices, sm.faces[sel]))
    result = []
    for key, parts in out.items():
        verts, faces, base = [], [], 0
        for v, f in parts:
            used, inv = np.unique(f, return_inverse=True)
            verts.append(v[used])
            faces.append(inv.reshape(-1, 3) + base)
            base += len(used)
        result.append((np.concatenate(verts), np.concatenate(faces), key))
    return result


def decimate(vertices: np.ndarray, faces: np.ndarray, keep: float = KEEP) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error decimation to about keep x the faces (at least MIN_FACES)."""
    import open3d as o3d

    target = max(MIN_FACES, int(len(faces) * keep))
    if len(faces) <= target:
        return vertices, faces
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    mesh = mesh.merge_close_vertices(1e-7).simplify_quadric_decimation(target)
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _build(root: Path, out: Path) -> None:
    urdf = (root / "panda.urdf").read_text()
    (out / "meshes").mkdir()
    pieces: dict[str, list[tuple[str, tuple[int, int, int]]]] = {}

    def visual_block(match: re.Match) -> str:
        block = match.group(0)
        mesh = re.search(r'filename="package://meshes/visual/([^"]+)\.obj"', block)
        if mesh is None:
            return block
        name = mesh.group(1)
        if name not in pieces:
            pieces[name] = []
            for k, (v, f, rgb) in enumerate(baked_faces(root / "meshes" / "visual" / f"{name}.obj")):
                v, f = decimate(v, f)
                fname = f"{name}_{k}.obj"
                _write_obj(out / "meshes" / fname, v, f)
                pieces[name].append((fname, rgb))
        origin = re.search(r"<origin[^>]*/>", block)
        origin = origin.group(0) if origin else ""
        rgba = lambda rgb: " ".join(f"{c / 255:.4f}" for c in rgb) + " 1"  # noqa: E731
        return "\n".join(
            f'<visual>{origin}<geometry><mesh filename="meshes/{fname}"/></geometry>'
            f'<material name="{fname[:-4]}"><color rgba="{rgba(rgb)}"/></material></visual>'
            for fname, rgb in pieces[name])

    urdf = re.sub(r"<visual>.*?</visual>", visual_block, urdf, flags=re.S)
    # collision meshes stay pybullet_data's own
    urdf = urdf.replace('filename="package://meshes/collision/', f'filename="{root / "meshes" / "collision"}/')
    (out / "panda.urdf").write_text(urdf)
