"""put_money_in_safe: put the stack of bank notes on the bottom, middle or top shelf of the safe
(RLBench: 3 variations, one a shelf).

RLBench's safe stands open, its three shelves facing the robot; the expert grasps the stack and
pushes it onto the named shelf. Here the safe is a box open at the front with two shelves and its
floor (the bottom shelf), its door left out (RLBench's stands open and plays no part). The expert
grasps the stack from above near one end, turns it end-on to the safe, brings it in front of the
shelf at the shelf's height and slides it in, the hand staying in front of the safe, lets go and
backs off. RLBench's success: DetectedCondition(the stack, the shelf's sensor) and NothingGrasped
(rlbench/tasks/put_money_in_safe.py); here the stack's centre inside the named shelf's space and
nothing in the gripper.
"""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import (
    Episode,
    Task,
    add_box,
    add_compound,
    body_pose,
    down_quat,
    rot2,
    symmetric_yaw,
    templates,
)

MONEY_HALF = (0.08, 0.033, 0.01)  # a bundle of notes 16 by 6.6 cm
GRIP = 0.02  # the grasp point from the stack's end
INNER = (0.08, 0.09)  # the safe's inner half depth and half width
SHELF_Z = (0.01, 0.09, 0.17)  # shelf surfaces above the table: bottom (the floor), middle, top
SHELF_T = 0.004  # half thickness
TOP_Z = 0.25
WALL = 0.008
SHELVES = ("bottom", "middle", "top")
TEMPLATES = ("put the money away in the safe on the {} shelf", "leave the money on the {} shelf on the safe",
             "place the stack of bank notes on the {} shelf of the safe")
STEEL, NOTES = (0.3, 0.32, 0.35, 1.0), (0.45, 0.7, 0.45, 1.0)


def safe_parts():
    """The safe in its frame: its front opening at x = -INNER[0], facing -x; z from the table."""
    d, w = INNER
    parts = [((WALL, w + 2 * WALL, TOP_Z / 2), (d + WALL, 0.0, TOP_Z / 2), STEEL)]  # back
    parts += [((d, WALL, TOP_Z / 2), (0.0, s * (w + WALL), TOP_Z / 2), STEEL) for s in (-1, 1)]  # sides
    parts += [((d, w, SHELF_T), (0.0, 0.0, z - SHELF_T), (0.4, 0.42, 0.45, 1.0)) for z in SHELF_Z]  # floor, shelves
    parts += [((d, w + 2 * WALL, WALL), (0.0, 0.0, TOP_Z - WALL), STEEL)]  # top
    return parts


class PutMoneyInSafe(Task):
    name = "put_money_in_safe"
    n_variations = 3
    manipulated, receivers = ("money",), ("safe",)

    def setup(self, scene, rng, variation):
        shelf = variation % 3
        side = 1.0 if rng.random() < 0.5 else -1.0  # the safe on one side, the money on the other
        sx, sy = rng.uniform(0.42, 0.48), side * rng.uniform(0.1, 0.16)
        syaw = float(rng.uniform(-0.3, 0.3))  # facing the robot, turned a little
        safe = add_compound(scene, safe_parts(), (sx, sy, TABLE_TOP_Z), yaw=syaw)
        mx, my = rng.uniform(0.12, 0.24), -side * rng.uniform(0.12, 0.2)
        money = add_box(scene, MONEY_HALF, (mx, my, TABLE_TOP_Z + MONEY_HALF[2]), NOTES, mass=0.05,
                        yaw=float(rng.uniform(0.0, np.pi / 2)))
        texts = templates(TEMPLATES, SHELVES[shelf])
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"safe": safe, "money": money}, info={"shelf": shelf})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        mpos, myaw = body_pose(scene, ep.bodies["money"])
        spos, syaw = body_pose(scene, ep.bodies["safe"])
        into = rot2(syaw) @ np.array([1.0, 0.0])  # into the safe
        # grasp the end that leaves the stack pointing into the safe with the smaller turn
        ends = [myaw, myaw + np.pi]
        pointing = min(ends, key=lambda t: abs((syaw - t + np.pi) % (2 * np.pi) - np.pi))
        a = np.array([np.cos(pointing), np.sin(pointing)])  # from the grasped end along the stack
        grasp = mpos[:2] - (MONEY_HALF[0] - GRIP) * a
        turn = float((syaw - pointing + np.pi) % (2 * np.pi) - np.pi)
        g_yaw = symmetric_yaw(pointing)
        q0, q1 = down_quat(g_yaw), down_quat(g_yaw + turn)
        z_grasp = TABLE_TOP_Z + MONEY_HALF[2] + 0.004
        z_shelf = TABLE_TOP_Z + SHELF_Z[ep.info["shelf"]] + MONEY_HALF[2] + 0.006 + 0.004
        front = spos[:2] - INNER[0] * into  # the middle of the safe's opening
        reach = 2 * MONEY_HALF[0] - GRIP  # from the grasp to the stack's far end
        # the grasp 3.5 cm in front of the opening (the hand, 3 cm deep each side of the fingers, stays
        # out): the stack's centre 2.5 cm in, its far end 10.5 cm
        inside = front - 0.035 * into
        approach = inside - (reach + 0.03) * into
        lift = TABLE_TOP_Z + 0.12
        back = inside - 0.08 * into
        g = (grasp[0], grasp[1])
        return [((*g, lift), q0, True, False), ((*g, z_grasp), q0, False, False), ((*g, lift), q0, False, True),
                ((approach[0], approach[1], max(z_shelf, lift)), q1, False, True),
                ((approach[0], approach[1], z_shelf), q1, False, True),
                ((inside[0], inside[1], z_shelf), q1, True, False),
                ((back[0], back[1], z_shelf + 0.04), q1, True, True)]

    def success(self, scene, ep):
        from mvpdata.sim.tasks.base import grasped_bodies

        pos, _ = body_pose(scene, ep.bodies["money"])
        spos, syaw = body_pose(scene, ep.bodies["safe"])
        local = rot2(-syaw) @ (pos[:2] - spos[:2])
        floor = TABLE_TOP_Z + SHELF_Z[ep.info["shelf"]]
        return bool(abs(local[0]) < INNER[0] and abs(local[1]) < INNER[1] and floor < pos[2] < floor + 0.04
                    and not grasped_bodies(scene))

