"""light_bulb_in: put the bulb of the named colour into the lamp (RLBench: 20 colours, a second
bulb as distractor). RLBench's expert screws the bulb in; here it is set into the lamp's socket,
a collar on the lamp's top that holds it upright."""

from __future__ import annotations

import numpy as np

from mvpdata.contract import COLOUR_NAMES, COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_compound, body_pose, free_spots, pick_and_place, templates

BULB_R = 0.021  # the glass, a sphere
BASE_R, BASE_H = 0.011, 0.024  # the screw base below it
LAMP_HALF = (0.045, 0.045, 0.05)  # the lamp's body
COLLAR = 0.018  # the socket's inner half width


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/light_bulb_in.py), in its order; the first is RVT's.
TEMPLATES = ('screw in the {0} light bulb',
    'screw the light bulb from the {0} holder into the lamp',
    'pick up the light bulb from the {0} stand, lift it up to just above the lamp, then screw it down into the lamp in a clockwise fashion',
    'put the light bulb from the {0} casing into the lamp')


def grip_height(scale: float = 1.0) -> float:
    """The glass's centre above the bulb's bottom."""
    return (BASE_H + BULB_R * 0.8) * scale


def add_bulb(scene, pos, rgb, scale: float = 1.0) -> int:
    import pybullet as p

    cid = scene.client
    r, br, bh = BULB_R * scale, min(BASE_R * scale, COLLAR - 0.003), BASE_H * scale  # the base always fits the socket
    col = p.createCollisionShapeArray([p.GEOM_CYLINDER, p.GEOM_SPHERE], radii=[br, r], lengths=[bh, 0],
                                      collisionFramePositions=[(0, 0, bh / 2), (0, 0, grip_height(scale))],
                                      physicsClientId=cid)
    vis = p.createVisualShapeArray([p.GEOM_CYLINDER, p.GEOM_SPHERE], radii=[br, r], lengths=[bh, 0],
                                   visualFramePositions=[(0, 0, bh / 2), (0, 0, grip_height(scale))],
                                   rgbaColors=[(0.7, 0.7, 0.7, 1), (*rgb, 1)], physicsClientId=cid)
    body = p.createMultiBody(0.04, col, vis, basePosition=pos, physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=1.2, rollingFriction=0.001, physicsClientId=cid)
    return body


class LightBulbIn(Task):
    name = "light_bulb_in"
    n_variations = 20
    manipulated, receivers, colour_cues = ("bulbs",), ("lamp",), ("bulbs",)
    scalable = ("mo", "ro")  # the socket keeps its size: every bulb's base fits it

    def setup(self, scene, rng, variation):
        colour = COLOUR_NAMES[variation % len(COLOUR_NAMES)]
        other = COLOUR_NAMES[(variation + 9) % len(COLOUR_NAMES)]
        spots = free_spots(rng, 3, x=(0.02, 0.4), y=(-0.28, 0.28), min_dist=0.15)
        half = tuple(h * scene.scales["ro"] for h in LAMP_HALF)
        top = TABLE_TOP_Z + 2 * half[2]
        collar = [((0.004, COLLAR + 0.008, 0.008), (sx * (COLLAR + 0.004), 0, half[2] + 0.008), (0.3, 0.3, 0.3, 1))
                  for sx in (-1, 1)]
        collar += [((COLLAR + 0.008, 0.004, 0.008), (0, sy * (COLLAR + 0.004), half[2] + 0.008), (0.3, 0.3, 0.3, 1))
                   for sy in (-1, 1)]
        lamp = add_compound(scene, [(half, (0, 0, 0), (0.85, 0.85, 0.8, 1))] + collar,
                            (spots[0][0], spots[0][1], TABLE_TOP_Z + half[2]), yaw=float(rng.uniform(-0.5, 0.5)))
        bulbs = [add_bulb(scene, (x, y, TABLE_TOP_Z), COLOURS[c], scene.scales["mo"])
                 for (x, y), c in zip(spots[1:], (colour, other))]
        texts = templates(TEMPLATES, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"lamp": lamp, "bulbs": bulbs},
                     info={"colour": colour, "lamp_top": top, "grip_h": grip_height(scene.scales["mo"])})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        bulb, _ = body_pose(scene, ep.bodies["bulbs"][0])
        lamp, _ = body_pose(scene, ep.bodies["lamp"])
        grip_h = ep.info["grip_h"]
        grasp = (bulb[0], bulb[1], bulb[2] + grip_h)
        place = (lamp[0], lamp[1], ep.info["lamp_top"] + grip_h + 0.01)
        return pick_and_place(grasp, 0.0, place, lift=0.25)

    def success(self, scene, ep):
        bulb, _ = body_pose(scene, ep.bodies["bulbs"][0])
        lamp, _ = body_pose(scene, ep.bodies["lamp"])
        from mvpdata.sim.tasks.base import grasped_bodies

        # RLBench's light_bulb_in: DetectedCondition and NothingGrasped (rlbench/tasks/light_bulb_in.py)
        return bool(np.hypot(bulb[0] - lamp[0], bulb[1] - lamp[1]) < COLLAR and bulb[2] > ep.info["lamp_top"] - 0.005
                    and not grasped_bodies(scene))
