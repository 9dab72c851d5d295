"""COLOSSEUM's perturbation factors, for robustness test sets: `collect-demos --perturb FACTOR`.

A factor's values are drawn from a generator of their own, seeded from the episode's seed, so a
perturbed episode is the same scene as the unperturbed one with only the factor changed; the
values are stored with the episode. Ranges follow COLOSSEUM (see rvt-conventions.md): sizes
x0.75-1.25, light colour 0-0.5 per channel, table colour 0.25-1 per channel, two distractors,
fixed cameras moved by up to 0.1 m and turned by up to 0.05 rad. Textures are procedural
(drawn from the values, written once to the cache folder) or pybullet_data's own images.

Which objects a factor touches comes from the task: `manipulated` (MO) and `receivers` (RO)
name entries of the episode's bodies, and `colour_cues` those whose colour the instruction
names (a colour factor leaves them alone, as COLOSSEUM marks such pairs not applicable). A
factor that touches nothing in a task is an error when asked for by name, and skipped inside
all_mixed. Sizes need the task's cooperation (its expert must read the sizes it was built with):
tasks list the roles they can scale in `scalable`.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

FACTORS = ("mo_color", "ro_color", "mo_texture", "ro_texture", "mo_size", "ro_size", "light_color", "table_color",
           "table_texture", "distractor", "background_texture", "camera_pose")
ALL_MIXED = "all_mixed"
FIXED_CAMERAS = ("front", "left_shoulder", "right_shoulder")
DATA_TEXTURES = ("checker_grid.jpg", "tex256.png", "uvmap.png", "tray/tray.jpg", "domino/domino.jpg",
                 "roboschool/models_outdoor/stadium/stadium_grass.jpg")
PATTERNS = ("checker", "stripes", "dots", "noise")
N_DISTRACTORS = 2
#: random_urdfs that cannot be distractors: 168 has NaN vertices (build-objaverse rejects it too)
BAD_URDFS = (168,)


def parse(spec: str | None) -> str | None:
    """A --perturb value: None, one of FACTORS, or all_mixed."""
    if spec in (None, "", "none"):
        return None
    if spec != ALL_MIXED and spec not in FACTORS:
        raise ValueError(f"unknown perturbation {spec!r}; known: {', '.join(FACTORS)}, {ALL_MIXED}")
    return spec


def _role_bodies(task, role: str) -> tuple[str, ...]:
    return tuple(task.manipulated if role == "mo" else task.receivers)


def applicable(task, factor: str) -> bool:
    """Whether the factor changes anything in this task."""
    if factor in ("mo_color", "ro_color"):
        return any(k not in task.colour_cues for k in _role_bodies(task, factor[:2]))
    if factor in ("mo_texture", "ro_texture"):
        return bool(_role_bodies(task, factor[:2]))
    if factor in ("mo_size", "ro_size"):
        return factor[:2] in task.scalable
    return True


def factors_for(task, spec: str) -> list[str]:
    """The factors a --perturb value applies to a task; ValueError if a named one does not apply."""
    if spec == ALL_MIXED:
        return [f for f in FACTORS if applicable(task, f)]
    if not applicable(task, spec):
        why = {"mo": "manipulated", "ro": "receiving"}.get(spec[:2], "")
        if spec.endswith("_size"):
            reason = f"its expert cannot adapt to other sizes of its {why} objects"
        elif spec.endswith("_color") and _role_bodies(task, spec[:2]):
            reason = f"the colour of its {why} objects is what the instruction names"
        else:
            reason = f"it has no {why} objects"
        raise ValueError(f"--perturb {spec} does not apply to {task.name}: {reason}")
    return [spec]


def _texture(rng: np.random.Generator) -> dict:
    if rng.random() < 0.3:
        return {"file": str(rng.choice(DATA_TEXTURES))}
    return {"pattern": str(rng.choice(PATTERNS)), "period": int(rng.integers(4, 24)),
            "seed": int(rng.integers(2 ** 31)), "contrast": round(float(rng.uniform(0.3, 0.8)), 3)}


def sample(factors: list[str], rng: np.random.Generator) -> dict:
    """Values for each factor (JSON-able); distractor placement is drawn later, in apply()."""
    from mvpdata.contract import COLOUR_NAMES

    values: dict = {}
    for f in factors:
        if f in ("mo_color", "ro_color"):
            name = str(rng.choice(COLOUR_NAMES))
            values[f] = {"colour": name}
        elif f in ("mo_texture", "ro_texture", "table_texture", "background_texture"):
            values[f] = _texture(rng)
        elif f in ("mo_size", "ro_size"):
            values[f] = {"scale": round(float(rng.uniform(0.75, 1.25)), 4)}
        elif f == "light_color":
            values[f] = {"rgb": [round(float(c), 4) for c in rng.uniform(0.0, 0.5, 3)]}
        elif f == "table_color":
            values[f] = {"rgb": [round(float(c), 4) for c in rng.uniform(0.25, 1.0, 3)]}
        elif f == "camera_pose":
            values[f] = {name: [round(float(c), 4) for c in np.concatenate([rng.uniform(-0.1, 0.1, 3),
                                                                             rng.uniform(-0.05, 0.05, 3)])]
                         for name in FIXED_CAMERAS}
        elif f == "distractor":
            pool = [i for i in range(1000) if i not in BAD_URDFS]
            values[f] = {"objects": [int(pool[i]) for i in rng.choice(len(pool), N_DISTRACTORS, replace=False)]}
    return values


def scales(values: dict) -> dict[str, float]:
    """{"mo": s, "ro": s} for the task's set-up (1.0 where not perturbed)."""
    return {role: values.get(f"{role}_size", {}).get("scale", 1.0) for role in ("mo", "ro")}


def texture_file(spec: dict) -> str:
    """A texture image for a texture value: a pybullet_data image, or a pattern written once."""
    import pybullet_data

    if "file" in spec:
        return os.path.join(pybullet_data.getDataPath(), spec["file"])
    from mvpdata.sim.assets import cache_dir

    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]
    path = cache_dir() / "textures" / f"{spec['pattern']}-{key}.png"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        img = pattern_image(spec)
        from PIL import Image

        tmp = path.with_suffix(f".{os.getpid()}.tmp.png")
        Image.fromarray(img).save(tmp)
        os.replace(tmp, path)
    return str(path)


def pattern_image(spec: dict, size: int = 128) -> np.ndarray:
    """(size, size, 3) uint8 grey-level pattern (it multiplies an object's colour, so a colour cue
    stays visible): checker, stripes, dots or noise, with the value's period and contrast."""
    y, x = np.mgrid[0:size, 0:size]
    period, lo = spec["period"], 1.0 - spec["contrast"]
    kind = spec["pattern"]
    if kind == "checker":
        v = ((x // period + y // period) % 2).astype(float)
    elif kind == "stripes":
        v = ((x + y) // period % 2).astype(float)
    elif kind == "dots":
        cx = (x % (2 * period)) - period
        cy = (y % (2 * period)) - period
        v = (cx ** 2 + cy ** 2 > (0.6 * period) ** 2).astype(float)
    else:
        rng = np.random.default_rng(spec["seed"])
        coarse = rng.random((size // period + 2, size // period + 2))
        v = np.kron(coarse, np.ones((period, period)))[:size, :size]
    g = (lo + (1 - lo) * v) * 255
    return np.repeat(g[..., None], 3, axis=2).astype(np.uint8)


def _bodies_of(ep, keys) -> list[int]:
    out = []
    for k in keys:
        v = ep.bodies.get(k)
        if v is None:
            continue
        out += list(v) if isinstance(v, (list, tuple)) else [v]
    return out


def _links(scene, body: int) -> list[int]:
    import pybullet as p

    return [-1] + list(range(p.getNumJoints(body, physicsClientId=scene.client)))


def _recolour(scene, body: int, rgb) -> None:
    import pybullet as p

    for link in _links(scene, body):
        p.changeVisualShape(body, link, rgbaColor=(*rgb, 1.0), physicsClientId=scene.client)


def _retexture(scene, body: int, tex: int) -> None:
    import pybullet as p

    for link in _links(scene, body):
        p.changeVisualShape(body, link, textureUniqueId=tex, physicsClientId=scene.client)


def apply(scene, task, ep, values: dict, rng: np.random.Generator) -> None:
    """Change the scene after the task's set-up. Adds distractor placements to values."""
    import pybullet as p

    from mvpdata.contract import COLOURS

    cid = scene.client
    for role in ("mo", "ro"):
        keys = [k for k in _role_bodies(task, role) if k not in task.colour_cues]
        if f"{role}_color" in values:
            for b in _bodies_of(ep, keys):
                _recolour(scene, b, COLOURS[values[f"{role}_color"]["colour"]])
        if f"{role}_texture" in values:
            tex = p.loadTexture(texture_file(values[f"{role}_texture"]), physicsClientId=cid)
            for b in _bodies_of(ep, _role_bodies(task, role)):
                _retexture(scene, b, tex)
    if "table_color" in values:
        p.changeVisualShape(scene.table, -1, rgbaColor=(*values["table_color"]["rgb"], 1.0), physicsClientId=cid)
    if "table_texture" in values:
        tex = p.loadTexture(texture_file(values["table_texture"]), physicsClientId=cid)
        p.changeVisualShape(scene.table, -1, textureUniqueId=tex, physicsClientId=cid)
    if "background_texture" in values:
        tex = p.loadTexture(texture_file(values["background_texture"]), physicsClientId=cid)
        p.changeVisualShape(scene.plane, -1, textureUniqueId=tex, rgbaColor=(1, 1, 1, 1), physicsClientId=cid)
    if "distractor" in values:
        placed = place_distractors(scene, values["distractor"]["objects"], rng, clear=task.keep_clear(scene, ep))
        values["distractor"]["placed"] = placed
        scene.bodies["distractor_objects"] = [d["body"] for d in placed]
        for d in placed:
            del d["body"]
    scene.render_options = render_options(values)


def place_distractors(scene, indices, rng: np.random.Generator, clear=()) -> list[dict]:
    """Load pybullet_data random_urdfs objects on the table, clear of every task body and of the
    regions in clear (xy lower, upper corners: where a task's tool sweeps)."""
    import pybullet as p
    import pybullet_data

    from mvpdata.sim.scene import TABLE_TOP_Z

    cid = scene.client
    taken = []
    for b in range(p.getNumBodies(physicsClientId=cid)):
        body = p.getBodyUniqueId(b, physicsClientId=cid)
        if body in (scene.robot, scene.table, scene.plane):
            continue
        lo, hi = p.getAABB(body, physicsClientId=cid)
        taken.append((np.array(lo[:2]), np.array(hi[:2])))
    taken += [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in clear]
    out = []
    margin = 0.07  # from a distractor's centre to the nearest task body's bounding box
    for idx in indices:
        path = Path(pybullet_data.getDataPath()) / "random_urdfs" / f"{idx:03d}" / f"{idx:03d}.urdf"
        for _ in range(500):
            xy = np.array([rng.uniform(0.0, 0.5), rng.uniform(-0.35, 0.35)])
            if all(np.any(xy < lo - margin) or np.any(xy > hi + margin) for lo, hi in taken):
                break
        yaw = float(rng.uniform(-np.pi, np.pi))
        orn = p.getQuaternionFromEuler((0, 0, yaw))
        body = p.loadURDF(str(path), (xy[0], xy[1], TABLE_TOP_Z + 0.2), orn, globalScaling=0.7, physicsClientId=cid)
        lo, hi = p.getAABB(body, physicsClientId=cid)
        z = TABLE_TOP_Z + 0.2 - (lo[2] - TABLE_TOP_Z) + 0.002  # resting on the table top
        p.resetBasePositionAndOrientation(body, (xy[0], xy[1], z), orn, physicsClientId=cid)
        lo, hi = p.getAABB(body, physicsClientId=cid)
        taken.append((np.array(lo[:2]), np.array(hi[:2])))
        out.append({"uid": f"random_urdfs/{idx:03d}", "xy": [round(float(c), 4) for c in xy], "yaw": round(yaw, 4),
                    "body": body})
    return out


def render_options(values: dict) -> dict:
    """Keyword arguments for mvpdata.sim.cameras.render_all: light colour, camera offsets."""
    out: dict = {}
    if "light_color" in values:
        out["light_color"] = values["light_color"]["rgb"]
    if "camera_pose" in values:
        from scipy.spatial.transform import Rotation

        offsets = {}
        for name, v in values["camera_pose"].items():
            m = np.eye(4)
            m[:3, :3] = Rotation.from_rotvec(v[3:]).as_matrix()
            m[:3, 3] = v[:3]
            offsets[name] = m
        out["offsets"] = offsets
    return out
