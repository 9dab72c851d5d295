"""`builtin:pybullet`: the meshes that ship inside the pybullet_data package (the embedded default).

The 1000 `random_urdfs` objects (uids `random_urdfs/000` ...) and a curated set of named objects
(duck, bunny, teddy, lego, jenga, mug, ...), each loaded through its URDF visuals where it has one.

`builtin:pybullet-textured`: the same objects and uids, each dressed in one of the 19 texture
images that ship in pybullet_data (TEXTURES: checkers, a UV grid, wood, grass, fabric, labels),
wrapped around it by a cylindrical projection about its vertical axis, repeated 1 to 4 times, and
tinted by a colour; which texture, how many repeats and which tint follow from the object's uid
alone (a CRC-32 seed), so the corpus is the same on every machine. Most builtin meshes are one
flat colour (docs/results.md: an MAE masking all learns "a grey mean shape" on them); this source
gives the pretraining patterns, edges and colours to reconstruct without downloading anything.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from mvpdata.sources.base import Item

#: The texture images of pybullet_data the textured source draws from (paths inside it).
TEXTURES = (
    "a1/meshes/trunk_A1.png", "aliengo/meshes/aliengo.png", "checker_blue.png", "checker_grid.jpg", "colors16.png",
    "cube.png", "domino/domino.jpg", "duckCM.png", "franka_panda/meshes/visual/colors.png", "jenga/jenga.png",
    "laikago/laikago_tex.jpg", "quadruped/t-motor.jpg", "racecar/meshes/wheel.jpg",
    "roboschool/models_outdoor/stadium/stadium_grass.jpg", "table/table.png", "table_square/checker_grid.jpg",
    "tex256.png", "tray/tray.jpg", "uvmap.png",
)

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


def dressing(uid: str) -> dict:
    """How the textured source dresses object uid: {"texture": absolute path, "repeats": 1-4,
    "tint": linear RGB multiplier}, a function of the uid alone."""
    import colorsys

    rng = np.random.default_rng(zlib.crc32(f"textured {uid}".encode()))
    texture = TEXTURES[int(rng.integers(len(TEXTURES)))]
    repeats = int(rng.integers(1, 5))
    hue, sat, val = rng.random(), rng.uniform(0.0, 0.8), rng.uniform(0.6, 1.0)
    return {"texture": str(data_path() / texture), "repeats": repeats,
            "tint": [round(float(c), 6) for c in colorsys.hsv_to_rgb(hue, sat, val)]}


def textured_items() -> list[Item]:
    """The builtin objects, each with its dressing (extra["dress"]); sorted by uid."""
    out = items()
    for it in out:
        it.extra["dress"] = dressing(it.uid)
    return out
