"""stack_cups: stack the other two cups in the cup of the named colour (RLBench: 20 colours, three
cups, the other two of other colours drawn at random).

The cups are square and tapered (four walls leaning out by 7.6 degrees and a floor), so that one
nests in another 3 cm up, as RLBench's round cups do. As in RLBench all three stand square to
the task's base (its spawn draws no turn), so a cup goes into another without a turn. The expert
picks each other cup by its rim and sets it into the stack, as RLBench's waypoints do.
RLBench's success: DetectedCondition(cup1, the sensor in the target cup), the same for cup3, and
NothingGrasped (rlbench/tasks/stack_cups.py); here both other cups' centres within 2 cm of the
target cup's axis, above its floor, and nothing in the gripper.
"""

from __future__ import annotations

import numpy as np

from mvpdata.contract import COLOUR_NAMES, COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, body_pose, pick_and_place, templates

BOTTOM, TOP, HEIGHT, WALL = 0.018, 0.026, 0.06, 0.004  # half widths at the floor and the rim (inside), m
NEST = WALL * HEIGHT / (TOP - BOTTOM)  # how far above another's floor a nested cup's floor rests
GRASP_Z = 0.045  # the grasp height above a cup's floor
TEMPLATES = ("stack the other cups on top of the {} cup", "place two of the cups onto the odd cup out",
             "put the remaining two cups on top of the {} cup", "pick up and set the cups down into the {} cup",
             "create a stack of cups with the {} cup as its base",
             "keeping the {} cup on the table, stack the other two onto it")


def add_cup(scene, pos, yaw: float, rgba, *, mass: float = 0.15) -> int:
    """A tapered square cup, its frame at the middle of its floor's underside."""
    import pybullet as p

    cid = scene.client
    lean = float(np.arctan2(TOP - BOTTOM, HEIGHT))
    slant = float(np.hypot(HEIGHT, TOP - BOTTOM))
    mid = (BOTTOM + TOP) / 2 + WALL / 2
    halves, frames, orns = [(BOTTOM + WALL, BOTTOM + WALL, WALL / 2)], [(0, 0, WALL / 2)], [(0, 0, 0, 1)]
    for k in range(4):
        ang = k * np.pi / 2
        c, s = np.cos(ang), np.sin(ang)
        halves.append((WALL / 2, BOTTOM + WALL, slant / 2))
        frames.append((mid * c, mid * s, HEIGHT / 2))
        # the wall's plane leans out: a turn about its own horizontal axis, then about z to its side
        orns.append(p.getQuaternionFromEuler((0.0, lean, ang)))
    # a box cannot taper: each wall collides as wide as the floor (so that a cup's foot fits
    # another's mouth), and is drawn as wide as the rim (no gaps at the corners)
    drawn = [halves[0]] + [(WALL / 2, TOP + WALL, slant / 2)] * 4
    col = p.createCollisionShapeArray([p.GEOM_BOX] * 5, halfExtents=halves, collisionFramePositions=frames,
                                      collisionFrameOrientations=orns, physicsClientId=cid)
    vis = p.createVisualShapeArray([p.GEOM_BOX] * 5, halfExtents=drawn, visualFramePositions=frames,
                                   visualFrameOrientations=orns, rgbaColors=[rgba] * 5, physicsClientId=cid)
    body = p.createMultiBody(mass, col, vis, basePosition=pos, baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
                             physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=cid)
    return body


class StackCups(Task):
    name = "stack_cups"
    n_variations = 20
    manipulated, receivers, colour_cues = ("cups",), ("target",), ("target", "cups")

    def setup(self, scene, rng, variation):
        from mvpdata.sim.tasks.base import free_spots

        colour = COLOUR_NAMES[variation % len(COLOUR_NAMES)]
        # RLBench draws the other two colours independently among the other nineteen
        others = [COLOUR_NAMES[i] for i in rng.choice([k for k in range(len(COLOUR_NAMES)) if COLOUR_NAMES[k] != colour],
                                                       size=2, replace=True)]
        yaw = float(rng.uniform(-0.3, 0.3))
        spots = free_spots(rng, 3, x=(0.05, 0.38), y=(-0.25, 0.25), min_dist=0.13)
        target = add_cup(scene, (spots[0][0], spots[0][1], TABLE_TOP_Z), yaw, (*COLOURS[colour], 1.0))
        cups = [add_cup(scene, (x, y, TABLE_TOP_Z), yaw, (*COLOURS[c], 1.0)) for (x, y), c in zip(spots[1:], others)]
        texts = templates(TEMPLATES, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"target": target, "cups": cups}, info={"colour": colour, "others": others})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        tpos, tyaw = body_pose(scene, ep.bodies["target"])
        acts = []
        for level, cup in enumerate(ep.bodies["cups"], start=1):
            pos, yaw = body_pose(scene, cup)
            grasp = (pos[0], pos[1], pos[2] + GRASP_Z)
            place = (tpos[0], tpos[1], tpos[2] + level * NEST + GRASP_Z + 0.006)
            acts += pick_and_place(grasp, yaw, place, lift=0.2, place_yaw=tyaw, compact=True)
        return acts

    def success(self, scene, ep):
        from mvpdata.sim.tasks.base import grasped_bodies

        tpos, _ = body_pose(scene, ep.bodies["target"])
        for cup in ep.bodies["cups"]:
            pos, _ = body_pose(scene, cup)
            if not (np.hypot(pos[0] - tpos[0], pos[1] - tpos[1]) < 0.02 and tpos[2] + 0.01 < pos[2] < tpos[2] + 3 * NEST + 0.01):
                return False
        return not grasped_bodies(scene)


