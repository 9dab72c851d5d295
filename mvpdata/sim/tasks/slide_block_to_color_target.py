"""slide_block_to_color_target: push the block onto the target of the named colour (RLBench: four
targets, green, blue, pink and yellow, one variation each)."""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_box, add_marker, body_pose, down_quat, symmetric_yaw, templates

TARGETS = {"green": (0.0, 0.8, 0.0), "blue": (0.0, 0.2, 1.0), "pink": (1.0, 0.4, 0.7), "yellow": (1.0, 0.9, 0.0)}
BLOCK = 0.025  # half size
TARGET_HALF = 0.04
DISTANCE = 0.15  # from the block to each target
PUSHER = 0.028  # from the gripper centre to the block centre minus BLOCK at the end of a push (measured: the block slides on a little)


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/slide_block_to_color_target.py), in its order; the first is RVT's.
TEMPLATES = ('slide the block to {0} target',
    'slide the block onto the {0} square',
    'push the block until it is sitting on top of the {0} target',
    'slide the block towards the {0} plane',
    'cover the {0} target with the block by pushing the block in its direction')


class SlideBlockToColorTarget(Task):
    name = "slide_block_to_color_target"
    n_variations = 4
    manipulated, receivers, colour_cues = ("block",), ("targets",), ("targets",)
    scalable = ("mo", "ro")

    def setup(self, scene, rng, variation):
        names = list(TARGETS)
        colour = names[variation % 4]
        bx, by = rng.uniform(0.18, 0.3), rng.uniform(-0.12, 0.12)
        turn = float(rng.uniform(-0.4, 0.4))
        order = rng.permutation(4)  # which colour lies in which direction
        markers, dirs = [], {}
        for k, c in enumerate(order):
            ang = turn + k * np.pi / 2
            u = np.array([np.cos(ang), np.sin(ang)])
            cx, cy = np.array([bx, by]) + DISTANCE * u
            th = TARGET_HALF * scene.scales["ro"]
            markers.append(add_marker(scene, (th, th, 0.0005), (cx, cy, TABLE_TOP_Z + 0.0005),
                                      (*TARGETS[names[c]], 1.0), yaw=ang))
            dirs[names[c]] = (float(ang), (float(cx), float(cy)))
        half = BLOCK * scene.scales["mo"]
        block = add_box(scene, (half,) * 3, (bx, by, TABLE_TOP_Z + half), (0.9, 0.1, 0.1, 1.0), mass=0.1,
                        yaw=turn, friction=0.4)
        texts = templates(TEMPLATES, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"block": block, "targets": markers},
                     info={"colour": colour, "angle": dirs[colour][0], "target": dirs[colour][1], "half": half,
                           "target_half": TARGET_HALF * scene.scales["ro"]})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["block"])
        ang = ep.info["angle"]
        u = np.array([np.cos(ang), np.sin(ang)])
        goal = np.asarray(ep.info["target"])
        z = TABLE_TOP_Z + 0.02
        q = down_quat(symmetric_yaw(ang + np.pi / 2))  # fingers across the push direction: a flat pusher
        half = ep.info["half"]
        start = pos[:2] - (half + PUSHER + 0.03) * u
        end = goal - (half + PUSHER) * u
        acts = [((start[0], start[1], z + 0.12), q, False, False), ((start[0], start[1], z), q, False, False)]
        # push in short straight steps: each move is interpolated in joint space
        for t in (0.25, 0.5, 0.75, 1.0):
            xy = start + t * (end - start)
            acts.append(((xy[0], xy[1], z), q, False, False))
        acts.append(((end[0], end[1], z + 0.12), q, False, True))
        return acts

    def success(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["block"])
        tx, ty = ep.info["target"]
        return bool(np.hypot(pos[0] - tx, pos[1] - ty) < ep.info["target_half"] and pos[2] < TABLE_TOP_Z + 3 * ep.info["half"])
