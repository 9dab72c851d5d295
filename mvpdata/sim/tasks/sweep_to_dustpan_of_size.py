"""sweep_to_dustpan_of_size: sweep the dirt into the tall or the short dustpan (PerAct's RLBench
fork: 2 variations, five pieces of dirt, a broom, two dustpans).

Here one dustpan stands beyond the dirt and the other to its left or right (which is which is
drawn per episode), both open towards it, and differ in their back wall: 7 cm (tall) or 2.5 cm (short). The broom is a handle
with a head across its far end. The expert grasps the handle near its free end, lifts the broom,
turns it so the handle points from the grasp to the named dustpan, lowers the head behind the
dirt and sweeps it in, in three straight moves, as the fork's expert sweeps between its
waypoints. PerAct's success: DetectedCondition(each of the five pieces, the dustpan's sensor)
(MohitShridhar/RLBench, branch peract, rlbench/tasks/sweep_to_dustpan_of_size.py); here every
piece's centre inside the named dustpan's walls.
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
    templates,
    tool_actions,
)

HANDLE_HALF = (0.09, 0.008, 0.01)
HEAD_HALF = (0.012, 0.05, 0.015)
HEAD_LIFT = 0.003  # the head's bottom above the table while sweeping
GRIP = 0.03
DIRT, N_DIRT = 0.006, 5
PAN_NEAR, PAN_FAR, PAN_HALF_W = 0.1, 0.21, 0.075  # the mouth and the back wall from the dirt, half width
WALL = 0.004
BACK_H = {"tall": 0.07, "short": 0.025}
SIDE_H = 0.02
SIZES = ("tall", "short")
TEMPLATES = ("sweep dirt to the {} dustpan", "sweep the dirt up into the {} dustpan",
             "use the broom to brush the dirt into the {} dustpan", "clean up the dirt with the {} pan")
PAN_RGBA, BROOM_RGBA, HEAD_RGBA, DIRT_RGBA = (0.2, 0.3, 0.7, 1.0), (0.6, 0.4, 0.2, 1.0), (0.9, 0.8, 0.2, 1.0), \
    (0.25, 0.2, 0.15, 1.0)


def pan_parts(back_h: float):
    """A dustpan in its frame: x from its mouth (0) to its back wall (depth), walls on three sides."""
    depth = PAN_FAR - PAN_NEAR
    return [((WALL, PAN_HALF_W + WALL, back_h / 2), (depth + WALL, 0.0, back_h / 2), PAN_RGBA)] + \
        [((depth / 2, WALL, SIDE_H / 2), (depth / 2, s * (PAN_HALF_W + WALL), SIDE_H / 2), PAN_RGBA) for s in (-1, 1)] + \
        [((depth / 2, PAN_HALF_W, 0.0005), (depth / 2, 0.0, 0.0005), (0.35, 0.45, 0.8, 1.0), False)]  # the floor, drawn


class SweepToDustpanOfSize(Task):
    name = "sweep_to_dustpan_of_size"
    n_variations = 2
    manipulated, receivers, colour_cues = ("dirt",), ("pans",), ()

    def setup(self, scene, rng, variation):
        size = SIZES[variation % 2]
        dx, dy = rng.uniform(0.33, 0.38), rng.uniform(-0.04, 0.04)
        # one dustpan beyond the dirt, the other to its left or right (not opposite each other:
        # the broom starts on the far side of the dirt from the named one)
        base = float(rng.uniform(-0.2, 0.2))
        lateral = 1.0 if rng.random() < 0.5 else -1.0
        far_first = rng.random() < 0.5
        pans, angles = {}, {}
        other = SIZES[1 - variation % 2]
        for name, ang in ((size, base if far_first else base + lateral * np.pi / 2),
                          (other, base + lateral * np.pi / 2 if far_first else base)):
            mouth = np.array([dx, dy]) + PAN_NEAR * np.array([np.cos(ang), np.sin(ang)])
            pans[name] = add_compound(scene, pan_parts(BACK_H[name]), (mouth[0], mouth[1], TABLE_TOP_Z), yaw=float(ang))
            angles[name] = float(ang)
        dirt = []
        for k in range(N_DIRT):
            off = rng.uniform(-0.022, 0.022, size=2)
            dirt.append(add_box(scene, (DIRT,) * 3, (dx + off[0], dy + off[1], TABLE_TOP_Z + DIRT + 0.001 + 0.013 * (k % 2)),
                                DIRT_RGBA, mass=0.005, yaw=float(rng.uniform(-0.8, 0.8)), friction=0.5))
        byaw = float(rng.uniform(-0.3, 0.3))
        bx, by = rng.uniform(0.12, 0.16), rng.uniform(-0.06, 0.06)
        parts = [(HANDLE_HALF, (0, 0, 0), BROOM_RGBA),
                 (HEAD_HALF, (HANDLE_HALF[0] + HEAD_HALF[0], 0.0, HEAD_HALF[2] - HANDLE_HALF[2] - 0.0), HEAD_RGBA)]
        broom = add_compound(scene, parts, (bx, by, TABLE_TOP_Z + HANDLE_HALF[2]), mass=0.12,
                             yaw=byaw)
        texts = templates(TEMPLATES, size)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"broom": broom, "dirt": dirt, "pans": [pans[size], pans[other]]},
                     info={"size": size, "angle": angles[size], "centre": (float(dx), float(dy))})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        pos, yaw = body_pose(scene, ep.bodies["broom"])
        a = rot2(yaw) @ np.array([1.0, 0.0])  # from the handle's free end to the head
        grasp = pos[:2] - (HANDLE_HALF[0] - GRIP) * a
        z_handle = pos[2]  # the handle's centre height, resting
        ang = ep.info["angle"]
        u = np.array([np.cos(ang), np.sin(ang)])
        turn = float((ang - yaw + np.pi) % (2 * np.pi) - np.pi)
        q0, q1 = down_quat(yaw), down_quat(yaw + turn)
        reach = 2 * HANDLE_HALF[0] - GRIP + HEAD_HALF[0]  # from the grasp to the head's centre
        centre = np.asarray(ep.info["centre"])
        start = centre - (0.03 + DIRT + HEAD_HALF[0] + 0.012) * u - reach * u
        end = centre + (PAN_FAR - WALL - HEAD_HALF[0] - 0.03) * u - reach * u
        z_grasp = z_handle + 0.004
        z_sweep = z_grasp + HEAD_LIFT
        return tool_actions(grasp, z_grasp, q0, start, end, z_sweep, q1, lift=TABLE_TOP_Z + 0.1)

    def keep_clear(self, scene, ep):
        """The box the held tool sweeps from the start of the sweep to its end (its whole length
        either side of the gripper's path)."""
        acts = self.expert(scene, ep)
        path = np.array([a[0][:2] for a in acts[4:]])
        reach = 2 * HANDLE_HALF[0] + 2 * HEAD_HALF[0] + HEAD_HALF[1]
        lo, hi = path.min(axis=0) - reach, path.max(axis=0) + reach
        return [(lo, hi)]

    def success(self, scene, ep):
        pan, yaw = body_pose(scene, ep.bodies["pans"][0])
        depth = PAN_FAR - PAN_NEAR
        for d in ep.bodies["dirt"]:
            pos, _ = body_pose(scene, d)
            local = rot2(-yaw) @ (pos[:2] - pan[:2])
            if not (0.0 < local[0] < depth and abs(local[1]) < PAN_HALF_W and pos[2] < TABLE_TOP_Z + 0.05):
                return False
        return True
