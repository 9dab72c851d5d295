"""close_jar: put the lid on the jar of the named colour (RLBench: 20 colours, a distractor jar)."""

from __future__ import annotations

import numpy as np

from mvpdata.contract import COLOUR_NAMES, COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, free_spots, pick_and_place, templates

JAR_R, JAR_H = 0.035, 0.08
LID_R, LID_H = 0.03, 0.02  # at most 7.5 cm across when scaled by 1.25: the open gripper spans 8


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/close_jar.py), in its order; the first is RVT's.
TEMPLATES = ('close the {0} jar',
    'screw on the {0} jar lid',
    'grasping the lid, lift it from the table and use it to seal the {0} jar',
    'pick up the lid from the table and put it on the {0} jar')


def add_cylinder(scene, radius, height, pos, rgba, mass):
    import pybullet as p

    cid = scene.client
    col = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=rgba, physicsClientId=cid)
    body = p.createMultiBody(mass, col, vis, basePosition=pos, physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=cid)
    return body


class CloseJar(Task):
    name = "close_jar"
    n_variations = 20
    manipulated, receivers, colour_cues = ("lid",), ("jars",), ("jars",)
    scalable = ("mo", "ro")

    def setup(self, scene, rng, variation):
        colour = COLOUR_NAMES[variation % len(COLOUR_NAMES)]
        other = COLOUR_NAMES[(variation + 7) % len(COLOUR_NAMES)]
        spots = free_spots(rng, 3, x=(0.0, 0.4), y=(-0.28, 0.28), min_dist=0.14)
        jar_r, jar_h = JAR_R * scene.scales["ro"], JAR_H * scene.scales["ro"]
        lid_r, lid_h = LID_R * scene.scales["mo"], LID_H * scene.scales["mo"]
        jars = [add_cylinder(scene, jar_r, jar_h, (x, y, TABLE_TOP_Z + jar_h / 2), (*COLOURS[c], 1.0), 0.0)
                for (x, y), c in zip(spots[:2], (colour, other))]
        lid = add_cylinder(scene, lid_r, lid_h, (spots[2][0], spots[2][1], TABLE_TOP_Z + lid_h / 2), (0.6, 0.6, 0.6, 1.0), 0.05)
        texts = templates(TEMPLATES, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"jars": jars, "lid": lid}, info={"colour": colour, "jar_h": jar_h, "lid_h": lid_h})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        import pybullet as p

        cid = scene.client
        lid, _ = p.getBasePositionAndOrientation(ep.bodies["lid"], physicsClientId=cid)
        jar, _ = p.getBasePositionAndOrientation(ep.bodies["jars"][0], physicsClientId=cid)
        return pick_and_place(lid, 0.0, (jar[0], jar[1], TABLE_TOP_Z + ep.info["jar_h"] + ep.info["lid_h"] / 2 + 0.005))

    def success(self, scene, ep):
        import pybullet as p

        cid = scene.client
        lid, _ = p.getBasePositionAndOrientation(ep.bodies["lid"], physicsClientId=cid)
        jar, _ = p.getBasePositionAndOrientation(ep.bodies["jars"][0], physicsClientId=cid)
        from mvpdata.sim.tasks.base import grasped_bodies

        # RLBench's close_jar adds NothingGrasped to the lid's DetectedCondition (rlbench/tasks/close_jar.py)
        return bool(np.hypot(lid[0] - jar[0], lid[1] - jar[1]) < 0.015 and lid[2] > TABLE_TOP_Z + ep.info["jar_h"]
                    and not grasped_bodies(scene))
