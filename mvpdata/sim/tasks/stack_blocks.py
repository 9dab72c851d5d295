"""stack_blocks: stack N blocks of the named colour on the green platform (RLBench: N in 2-4,
with distractor blocks of another colour)."""

from __future__ import annotations

import numpy as np

from mvpdata.contract import COLOUR_NAMES, COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_box, free_spots, pick_and_place, templates

HALF = 0.02  # blocks are 4 cm cubes
PLATFORM_HALF = (0.05, 0.05, 0.003)


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/stack_blocks.py), in its order; the first is RVT's.
TEMPLATES = ('stack {0} {1} blocks',
    'place {0} of the {1} cubes on top of each other',
    'pick up and set down {0} {1} blocks on top of each other',
    'build a tall tower out of {0} {1} cubes',
    'arrange {0} {1} blocks in a vertical stack on the table top',
    'set {0} {1} cubes on top of each other')


class StackBlocks(Task):
    name = "stack_blocks"
    n_variations = 60  # 20 colours x (2, 3, 4 blocks)
    manipulated, receivers, colour_cues = ("blocks", "distractors"), ("platform",), ("blocks", "distractors")
    scalable = ("mo", "ro")

    def setup(self, scene, rng, variation):
        colour = COLOUR_NAMES[(variation // 3) % len(COLOUR_NAMES)]
        count = 2 + variation % 3
        other = COLOUR_NAMES[(variation // 3 + 10) % len(COLOUR_NAMES)]
        spots = free_spots(rng, 7, x=(0.0, 0.4), y=(-0.28, 0.28), min_dist=0.09)
        half = HALF * scene.scales["mo"]
        plat = (PLATFORM_HALF[0] * scene.scales["ro"], PLATFORM_HALF[1] * scene.scales["ro"], PLATFORM_HALF[2])
        platform = add_box(scene, plat, (spots[0][0], spots[0][1], TABLE_TOP_Z + plat[2]), (0.0, 0.6, 0.0, 1.0), mass=0.0)
        blocks = [add_box(scene, (half,) * 3, (x, y, TABLE_TOP_Z + half), (*COLOURS[colour], 1.0), mass=0.05,
                          yaw=float(rng.uniform(-np.pi / 4, np.pi / 4))) for x, y in spots[1:5]]
        distractors = [add_box(scene, (half,) * 3, (x, y, TABLE_TOP_Z + half), (*COLOURS[other], 1.0), mass=0.05,
                               yaw=float(rng.uniform(-np.pi / 4, np.pi / 4))) for x, y in spots[5:7]]
        texts = templates(TEMPLATES, count, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"platform": platform, "blocks": blocks, "distractors": distractors},
                     info={"count": count, "colour": colour, "half": half})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        import pybullet as p

        cid = scene.client
        target, _ = p.getBasePositionAndOrientation(ep.bodies["platform"], physicsClientId=cid)
        base_z = TABLE_TOP_Z + 2 * PLATFORM_HALF[2]
        actions = []
        for level, block in enumerate(ep.bodies["blocks"][: ep.info["count"]]):
            pos, orn = p.getBasePositionAndOrientation(block, physicsClientId=cid)
            yaw = p.getEulerFromQuaternion(orn)[2]
            place_z = base_z + (2 * level + 1) * ep.info["half"] + 0.005
            actions += pick_and_place(pos, yaw, (target[0], target[1], place_z), compact=True)
        return actions

    def success(self, scene, ep):
        import pybullet as p

        cid = scene.client
        target, _ = p.getBasePositionAndOrientation(ep.bodies["platform"], physicsClientId=cid)
        on = 0
        for block in ep.bodies["blocks"]:
            pos, _ = p.getBasePositionAndOrientation(block, physicsClientId=cid)
            if np.hypot(pos[0] - target[0], pos[1] - target[1]) < 0.03:
                on += 1
        from mvpdata.sim.tasks.base import grasped_bodies

        # RLBench's stack_blocks: DetectedSeveralCondition and NothingGrasped (rlbench/tasks/stack_blocks.py)
        return on >= ep.info["count"] and not grasped_bodies(scene)
