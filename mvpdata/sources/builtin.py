"""`builtin:pybullet`: the meshes that ship inside the pybullet_data package (the embedded default).

The 1000 `random_urdfs` objects (uids `random_urdfs/000` ...) and a curated set of named objects
(duck, bunny, teddy, lego, jenga, mug, ...), each loaded through its URDF visuals where it has one.
"""

from __future__ import annotations

from pathlib import Path

from mvpdata.sources.base import Item

#: uid -> path inside pybullet_data (a URDF, or a mesh where the object has no URDF).
NAMED = {
    "bunny": "bunny.obj",
    "cube": "cube.urdf",
    "domino": "domino/domino.urdf",
    "duck": "duck_vhacd.urdf",
    "jenga": "jenga/jenga.urdf",
    "lego": "lego/lego.urdf",
    "mug": "objects/mug.urdf",
    "soccerball": "soccerball.urdf",
    "sphere": "sphere2.urdf",
    "table": "table/table.urdf",
    "teddy": "teddy_vhacd.urdf",
    "toy_box": "toys/concave_box.urdf",
    "tray": "tray/traybox.urdf",
}


def data_path() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def items() -> list[Item]:
    """All builtin objects, sorted by uid."""
    root = data_path()
    out = []
    for urdf in sorted((root / "random_urdfs").glob("*/*.urdf")):
        out.append(Item(uid=f"random_urdfs/{urdf.parent.name}", path=str(urdf), kind="urdf", license="zlib (pybullet_data)"))
    for uid, rel in NAMED.items():
        p = root / rel
        if p.is_file():
            out.append(Item(uid=uid, path=str(p), kind="urdf" if p.suffix == ".urdf" else "mesh", license="zlib (pybullet_data)"))
    return sorted(out, key=lambda it: it.uid)
