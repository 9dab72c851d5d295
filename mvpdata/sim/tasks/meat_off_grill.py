"""meat_off_grill: take the chicken or the steak off the grill (RLBench: 2 variations)."""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_box, templates

GRILL_HALF = (0.09, 0.12, 0.04)
MEAT = {"chicken": ((0.02, 0.035, 0.015), (0.9, 0.75, 0.45, 1.0)), "steak": ((0.02, 0.04, 0.01), (0.55, 0.15, 0.1, 1.0))}


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/meat_off_grill.py), in its order; the first is RVT's.
TEMPLATES = ('take the {0} off the grill',
    'pick up the {0} and place it next to the grill',
    'remove the {0} from the grill and set it down to the side')


class MeatOffGrill(Task):
    name = "meat_off_grill"
    n_variations = 2
    manipulated, receivers, colour_cues = ("meat",), ("grill",), ()
    scalable = ("mo", "ro")

    def setup(self, scene, rng, variation):
        gx, gy = rng.uniform(0.15, 0.3), rng.uniform(-0.15, 0.15)
        grill_half = tuple(h * scene.scales["ro"] for h in GRILL_HALF)
        grill = add_box(scene, grill_half, (gx, gy, TABLE_TOP_Z + grill_half[2]), (0.15, 0.15, 0.15, 1.0), mass=0.0)
        top = TABLE_TOP_Z + 2 * grill_half[2]
        names = list(MEAT)
        pieces = {}
        for k, name in enumerate(names):
            half, rgba = MEAT[name]
            half = tuple(h * scene.scales["mo"] for h in half)
            y = gy + (-0.05 if k == 0 else 0.05)
            pieces[name] = add_box(scene, half, (gx, y, top + half[2]), rgba, mass=0.05,
                                   yaw=float(rng.uniform(-0.3, 0.3)))
        target = names[variation % 2]
        side = 1.0 if gy < 0 else -1.0  # put it down on the table beside the grill, the roomier side
        texts = templates(TEMPLATES, target)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"grill": grill, "meat": [pieces[n] for n in names]},
                     info={"target": target, "index": names.index(target), "top": top, "grill_half": list(grill_half[:2]),
                           "half": [h * scene.scales["mo"] for h in MEAT[target][0]],
                           "drop": (gx, gy + side * (grill_half[1] + 0.1))})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        import pybullet as p

        from mvpdata.sim.tasks.base import pick_and_place

        cid = scene.client
        body = ep.bodies["meat"][ep.info["index"]]
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        yaw = p.getEulerFromQuaternion(orn)[2] + np.pi / 2  # close across the piece's short side
        half = ep.info["half"]
        drop = ep.info["drop"]
        return pick_and_place(pos, yaw, (drop[0], drop[1], TABLE_TOP_Z + half[2] + 0.005), lift=0.2)

    def success(self, scene, ep):
        """RLBench's meat_off_grill: DetectedCondition(the chosen meat, the success sensor beside the
        grill) and NothingGrasped (rlbench/tasks/meat_off_grill.py). Here the sensor is the table
        beside the grill: the piece rests on the table (its centre within 2 cm of its resting
        height) outside the grill's footprint; and the gripper holds nothing. The other piece
        stays on the grill (RLBench's sensor would not see it either)."""
        import pybullet as p

        from mvpdata.sim.tasks.base import body_pose, grasped_bodies, rot2

        cid = scene.client
        body = ep.bodies["meat"][ep.info["index"]]
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        other, _ = p.getBasePositionAndOrientation(ep.bodies["meat"][1 - ep.info["index"]], physicsClientId=cid)
        grill, yaw = body_pose(scene, ep.bodies["grill"])
        local = rot2(-yaw) @ (np.asarray(pos[:2]) - grill[:2])
        gx, gy = ep.info["grill_half"]
        off_grill = abs(local[0]) > gx or abs(local[1]) > gy
        resting = pos[2] < TABLE_TOP_Z + max(ep.info["half"]) + 0.02
        return bool(resting and off_grill and other[2] > ep.info["top"] and not grasped_bodies(scene))
