"""3D-FRONT houses as a point-cloud source: rooms cut into workspace-sized crops.

A house JSON (as the official toolbox reads it) holds `furniture` (uid, jid of a 3D-FUTURE
model), `mesh` (architecture: flat `xyz`, `faces`, `uv`, a `material` uid and a `type`),
`material` (uid, texture, colour) and `scene.room[]` with `children[]` (ref, instanceid, pos,
rot as a quaternion [x, y, z, w], scale). Furniture vertices go to the house frame as
``R(rot) @ (v * scale) + pos``; 3D-FRONT is y-up, and the house frame is turned z-up here.

Each crop is an Item of kind "front3d" whose uid is ``house/room/crop``; `crop_cloud` (run in
the workers) loads the room once per process and samples the crop.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.ops import geometry
from mvpdata.ops.geometry import Y_UP_TO_Z_UP, GeometryError, PointCloud, SubMesh
from mvpdata.sources.base import Item, LoadError, file_record, load_mesh_file

ARCH_KINDS = {"floor": ("Floor",), "wall": ("WallInner", "WallOuter", "Front", "Back", "WallTop", "WallBottom"),
              "ceiling": ("Ceiling",), "other": ()}


def quat_matrix(q) -> np.ndarray:
    """(3, 3) rotation of a quaternion [x, y, z, w]."""
    x, y, z, w = (float(v) for v in q)
    n = np.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def arch_kind(mesh_type: str) -> str:
    for kind, types in ARCH_KINDS.items():
        if mesh_type in types:
            return kind
    return "other"


def read_house(path: str | Path) -> dict:
    path = Path(path)
    try:
        house = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise LoadError(f"{path}: broken house JSON: {str(exc)[:200]}") from None
    if not isinstance(house, dict) or "scene" not in house:
        raise LoadError(f"{path}: not a 3D-FRONT house (no 'scene')")
    return house


def items(front: str | Path, future: str | Path, *, crop: str = "furniture", crops_per_room: int = 4,
          arch: tuple[str, ...] = ("floor", "wall"), crop_size: float = 1.0) -> list[Item]:
    """One Item per crop of every room of every house JSON under front (sorted by uid)."""
    if crop not in contract.FRONT_CROPS:
        raise LoadError(f"unknown crop {crop!r} (one of {', '.join(contract.FRONT_CROPS)})")
    front, future = Path(front), Path(future)
    if not front.is_dir():
        raise LoadError(f"{front}: no such 3D-FRONT folder")
    out = []
    for hp in sorted(front.glob("*.json")):
        house_id = hp.stem
        common = {"house": str(hp), "future": str(future), "arch": list(arch), "crop": crop, "crop_size": crop_size}
        try:
            house = read_house(hp)
        except LoadError as exc:
            out.append(Item(uid=f"{house_id}", path=str(hp), kind="front3d", extra={**common, "error": str(exc)}))
            continue
        furniture = {f.get("uid"): f for f in house.get("furniture", [])}
        for room in house["scene"].get("room", []):
            rid = room.get("instanceid") or room.get("type", "room")
            base = {**common, "room": rid}
            if crop == "room":
                out.append(Item(uid=f"{house_id}/{rid}/room", path=str(hp), kind="front3d", extra=base))
            elif crop == "random":
                out += [Item(uid=f"{house_id}/{rid}/random-{k}", path=str(hp), kind="front3d", extra={**base, "k": k})
                        for k in range(crops_per_room)]
            else:
                for child in room.get("children", []):
                    if child.get("ref") in furniture:
                        cid = child.get("instanceid") or child["ref"]
                        out.append(Item(uid=f"{house_id}/{rid}/{cid}", path=str(hp), kind="front3d",
                                        extra={**base, "child": cid}))
    return sorted(out, key=lambda it: it.uid)


@functools.lru_cache(maxsize=4)
def load_room(house_path: str, future: str, room_id: str, arch: tuple[str, ...]):
    """A room's geometry in the z-up house frame: {child instanceid: [SubMesh]}, the architecture
    sub-meshes, the input-file records, and what was missing."""
    house = read_house(house_path)
    future = Path(future)
    furniture = {f.get("uid"): f for f in house.get("furniture", [])}
    meshes = {m.get("uid"): m for m in house.get("mesh", [])}
    materials = {m.get("uid"): m for m in house.get("material", [])}
    room = next((r for r in house["scene"].get("room", []) if (r.get("instanceid") or r.get("type", "room")) == room_id), None)
    if room is None:
        raise LoadError(f"{house_path}: no room {room_id}")
    records = [file_record(house_path)]
    pieces: dict[str, list[SubMesh]] = {}
    arch_subs: list[SubMesh] = []
    missing = []
    for child in room.get("children", []):
        ref = child.get("ref")
        cid = child.get("instanceid") or ref
        pos = np.asarray(child.get("pos", [0, 0, 0]), dtype=np.float64)
        rot = quat_matrix(child.get("rot", [0, 0, 0, 1]))
        scale = np.asarray(child.get("scale", [1, 1, 1]), dtype=np.float64)
        if ref in furniture:
            jid = furniture[ref].get("jid")
            model = future / str(jid) / "raw_model.obj"
            if not jid or not model.is_file():
                missing.append(f"{cid}: model {jid} not found in {future}")
                continue
            try:
                subs, recs = load_mesh_file(model)
            except LoadError as exc:
                missing.append(f"{cid}: {exc}")
                continue
            records += [r for r in recs if r not in records]
            for s in subs:
                s.vertices = ((s.vertices * scale) @ rot.T + pos) @ Y_UP_TO_Z_UP.T
            pieces[cid] = subs
        elif ref in meshes:
            m = meshes[ref]
            if arch_kind(m.get("type", "")) not in arch:
                continue
            xyz = np.asarray(m.get("xyz", []), dtype=np.float64).reshape(-1, 3)
            faces = np.asarray(m.get("faces", []), dtype=np.int64).reshape(-1, 3)
            if not len(faces):
                continue
            xyz = ((xyz * scale) @ rot.T + pos) @ Y_UP_TO_Z_UP.T
            colour = materials.get(m.get("material"), {}).get("color") or [200, 200, 200, 255]
            colour = np.asarray(colour[:3], dtype=np.float64)
            colour = colour / 255.0 if colour.max() > 1.0 else colour
            sub = SubMesh(vertices=xyz, faces=faces, factor=geometry.srgb_to_linear_u8(np.rint(colour * 255)))
            arch_subs.append(sub)
        else:
            missing.append(f"{cid}: unknown ref {ref}")
    return pieces, arch_subs, records, missing


def _bounds(subs: list[SubMesh]) -> tuple[np.ndarray, np.ndarray]:
    allv = np.concatenate([s.vertices for s in subs])
    return allv.min(0), allv.max(0)


def _sample_in_box(subs: list[SubMesh], lo: np.ndarray, hi: np.ndarray, n: int, rng) -> PointCloud:
    """Exactly n area-weighted surface points inside the box [lo, hi] (rejection sampling over the
    triangles whose bounding boxes meet it: area weighting inside the box is kept exactly)."""
    cand = []
    for s in subs:
        tri = s.vertices[s.faces]
        keep = (tri.max(1) >= lo).all(1) & (tri.min(1) <= hi).all(1)
        if keep.any():
            cand.append(SubMesh(s.vertices, s.faces[keep], s.uv, s.texture, s.factor, s.vertex_colors,
                                None if s.face_colors is None else s.face_colors[keep]))
    if not cand:
        raise GeometryError("no geometry in the crop")
    parts, got = [], 0
    for _ in range(30):
        pc = geometry.sample_surface(cand, max(2 * n, 1000), rng)
        inside = ((pc.xyz >= lo) & (pc.xyz <= hi)).all(1)
        parts.append(PointCloud(pc.xyz[inside], pc.rgb[inside], pc.normals[inside]))
        got += int(inside.sum())
        if got >= n:
            break
    if got < n:
        raise GeometryError("too little surface inside the crop")
    # samples come ordered by face: keep a uniform random subset, not the first n
    pick = np.sort(rng.choice(got, size=n, replace=False))
    return PointCloud(np.concatenate([p.xyz for p in parts])[pick], np.concatenate([p.rgb for p in parts])[pick],
                      np.concatenate([p.normals for p in parts])[pick])


def crop_cloud(item: Item, params, rng) -> tuple[PointCloud, dict, list[dict], dict]:
    """Sample one crop into the workspace. Returns the cloud (world metres), the transform, the
    input-file records, and extra fields for the manifest (what was missing)."""
    e = item.extra
    pieces, arch_subs, records, missing = load_room(e["house"], e["future"], e["room"], tuple(e["arch"]))
    everything = [s for subs in pieces.values() for s in subs] + arch_subs
    if not everything:
        raise GeometryError(f"{item.path}: room {e['room']} has no geometry")
    size = float(e["crop_size"])
    if e["crop"] == "room":
        lo, hi = _bounds(everything)
        centre = (lo + hi) / 2
        half = np.full(3, (hi - lo).max() / 2)
        scale = params.fill * contract.SCENE_SIZE / (2 * half[0])
    else:
        if e["crop"] == "furniture":
            if e["child"] not in pieces:
                raise GeometryError(f"{item.path}: furniture {e['child']}: " + "; ".join(m for m in missing if m.startswith(e["child"])))
            lo, hi = _bounds(pieces[e["child"]])
            centre = (lo + hi) / 2
        else:  # random: centred on a random surface point of the room, so the crop holds geometry
            centre = geometry.sample_surface(everything, 1, rng).xyz[0].astype(np.float64)
        half = np.full(3, size / 2)
        scale = contract.SCENE_SIZE / size
    pc = _sample_in_box(everything, centre - half, centre + half, params.points, rng)
    world = (pc.xyz.astype(np.float64) - centre) * scale + contract.SCENE_CENTER
    out = PointCloud(world.astype(np.float32), pc.rgb, pc.normals)
    tf = {"yaw": 0.0, "scale": float(scale), "translation": (contract.SCENE_CENTER - centre * scale).tolist()}
    return out, tf, records, ({"missing": missing} if missing else {})
