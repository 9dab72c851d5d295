"""place_cups: hang 1, 2 or 3 mugs on the cup holder (RLBench: 3 variations; 3 mugs on the table,
a holder with three spokes).

RLBench's mugs hang by their handles on the spokes of a mug tree. Here the holder has three upright
spokes round a post, and a mug's handle is a flat ring on its side: a mug is hung by lowering its
ring over a spoke, turned so its handle faces the spoke, until it stands on the table beside it.
The expert takes the mugs in turn, each to the free spoke that needs the smallest turn of the
wrist, in six keyframes a mug (as RLBench's expert repeats its waypoints for each cup).
RLBench's success: NothingGrasped, and for each of cups 0 .. n-1 an OrConditions of
DetectedCondition(the cup, any spoke's sensor) (rlbench/tasks/place_cups.py). Here n mugs with
their rings round a spoke, whichever mugs they are (the three are alike, so a policy could not
tell RLBench's cup 0 from cup 2), and nothing in the gripper.
"""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_compound, body_pose, free_spots, pick_and_place, rot2, templates

MUG, MUG_H, WALL = 0.022, 0.06, 0.004  # the mug's inner half width, height, wall
RING_IN, RING_BAR, RING_H = 0.012, 0.005, 0.006  # the handle ring's inner half width, bar, half height
RING_Z = 0.03  # the ring's centre above the mug's floor
HANDLE = MUG + WALL + RING_BAR + RING_IN  # from the mug's axis to its ring's centre
SPOKE, SPOKE_H, SPOKE_R = 0.005, 0.09, 0.05  # a spoke's half width, height, distance from the post
GRASP_Z = 0.045
TEMPLATES_ONE = ("place 1 cup on the cup holder", "pick up one cup and put it on the mug tree",
                 "move 1 mug from the table to the cup holder",
                 "pick up one cup and slide its handle onto a spoke on the mug holder")
TEMPLATES_MANY = ("place {} cups on the cup holder", "pick up {} cups and place them on the holder",
                  "move {} cups from the table to the mug tree",
                  "pick up {} mugs and slide their handles onto the cup holder spokes")
MUG_RGBA, WOOD = (0.9, 0.9, 0.92, 1.0), (0.55, 0.4, 0.25, 1.0)
#: Gripper yaws (rad, pointing down) the Panda's wrist cannot reach near the table: its last joint
#: spans 5.8 of the 6.3 rad round; where the gap lies was measured with solve_ik over the
#: task's workspace at 10 and 20 cm above the table.
WRIST_GAP = (2.9, 2 * np.pi - 1.85)  # from 166 degrees round to -106


def mug_parts():
    h = MUG_H / 2
    parts = [((MUG + WALL, MUG + WALL, WALL / 2), (0, 0, WALL / 2), MUG_RGBA)]
    parts += [((WALL / 2, MUG + WALL, h), (s * (MUG + WALL / 2), 0, h), MUG_RGBA) for s in (-1, 1)]
    parts += [((MUG, WALL / 2, h), (0, s * (MUG + WALL / 2), h), MUG_RGBA) for s in (-1, 1)]
    c = HANDLE
    parts += [((RING_BAR / 2, RING_IN + RING_BAR, RING_H), (c + s * (RING_IN + RING_BAR / 2), 0, RING_Z), MUG_RGBA)
              for s in (-1, 1)]
    parts += [((RING_IN, RING_BAR / 2, RING_H), (c, s * (RING_IN + RING_BAR / 2), RING_Z), MUG_RGBA) for s in (-1, 1)]
    return parts


def reachable(yaw: float) -> bool:
    w = yaw % (2 * np.pi)
    return not (WRIST_GAP[0] < w < WRIST_GAP[1])


class PlaceCups(Task):
    name = "place_cups"
    n_variations = 3
    manipulated, receivers = ("mugs",), ("holder",)

    def setup(self, scene, rng, variation):
        count = 1 + variation % 3
        hx, hy = rng.uniform(0.36, 0.42), rng.uniform(-0.06, 0.06)
        hyaw = float(rng.uniform(-np.pi, np.pi))
        parts = [((0.012, 0.012, 0.06), (0, 0, 0.06), WOOD)]  # the post
        for k in range(3):
            a = k * 2 * np.pi / 3
            d = np.array([np.cos(a), np.sin(a)])
            parts.append(((SPOKE, SPOKE, SPOKE_H / 2), (*(SPOKE_R * d), SPOKE_H / 2), WOOD))
            # a foot from the post to the spoke, flat on the table
            parts.append(((SPOKE_R / 2, 0.006, 0.002), (*(SPOKE_R / 2 * d), 0.002), WOOD))
        holder = add_compound(scene, parts[:1] + parts[1::2], (hx, hy, TABLE_TOP_Z), yaw=hyaw)
        for k, part in enumerate(parts[2::2]):  # the feet, turned with their spokes, drawn only
            a = hyaw + k * 2 * np.pi / 3
            xy = np.array([hx, hy]) + SPOKE_R / 2 * np.array([np.cos(a), np.sin(a)])
            add_compound(scene, [(part[0], (0, 0, 0.002), WOOD, False)], (xy[0], xy[1], TABLE_TOP_Z), yaw=float(a))
        # the mugs on the near half of the table, clear of the hung mugs' places (up to 0.14 m round the post)
        spots = free_spots(rng, 3, x=(0.0, 0.17), y=(-0.3, 0.3), min_dist=0.1)
        mugs = [add_compound(scene, mug_parts(), (x, y, TABLE_TOP_Z), mass=0.1, yaw=float(rng.uniform(-np.pi, np.pi)))
                for x, y in spots]
        texts = list(TEMPLATES_ONE) if count == 1 else templates(TEMPLATES_MANY, count)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"holder": holder, "mugs": mugs}, info={"count": count})
        scene.bodies.update(ep.bodies)
        return ep

    def spokes(self, scene, ep) -> list[np.ndarray]:
        pos, yaw = body_pose(scene, ep.bodies["holder"])
        return [pos[:2] + SPOKE_R * np.array([np.cos(yaw + k * 2 * np.pi / 3), np.sin(yaw + k * 2 * np.pi / 3)])
                for k in range(3)]

    @staticmethod
    def _reaches(scene, pos, g: float, centre, place_yaw: float) -> bool:
        """Whether the arm reaches the grasp from above at yaw g and the place's approach at
        place_yaw (solve_ik leaves the arm as it found it)."""
        from mvpdata.sim.controller import ActionError, solve_ik
        from mvpdata.sim.tasks.base import down_quat

        try:
            solve_ik(scene, (pos[0], pos[1], TABLE_TOP_Z + 0.16), down_quat(g))
            solve_ik(scene, (centre[0], centre[1], TABLE_TOP_Z + GRASP_Z + 0.126), down_quat(place_yaw))
        except ActionError:
            return False
        return True

    def expert(self, scene, ep):
        hpos, _ = body_pose(scene, ep.bodies["holder"])
        free = list(range(3))
        spokes = self.spokes(scene, ep)
        acts = []
        for mug in ep.bodies["mugs"][: ep.info["count"]]:
            pos, yaw = body_pose(scene, mug)
            best = None
            for j in free:
                out = (spokes[j] - hpos[:2]) / SPOKE_R
                want = float(np.arctan2(-out[1], -out[0]))  # the handle (the mug's +x) towards the spoke
                turn = float((want - yaw + np.pi) % (2 * np.pi) - np.pi)
                centre = spokes[j] + HANDLE * out
                for g in (yaw, yaw + np.pi):  # the fingers close across the mug either way round
                    if best is not None and abs(turn) >= best[0]:
                        continue
                    if reachable(g) and reachable(g + turn) and self._reaches(scene, pos, g, centre, g + turn):
                        best = (abs(turn), j, g, turn, out)
            if best is None:  # no grasp both ends of which the wrist reaches: try anyway
                j = free[0]
                out = (spokes[j] - hpos[:2]) / SPOKE_R
                turn = float((np.arctan2(-out[1], -out[0]) - yaw + np.pi) % (2 * np.pi) - np.pi)
                best = (0.0, j, yaw, turn, out)
            _, j, g, turn, out = best
            free.remove(j)
            centre = spokes[j] + HANDLE * out
            grasp = (pos[0], pos[1], pos[2] + GRASP_Z)
            place = (centre[0], centre[1], TABLE_TOP_Z + GRASP_Z + 0.006)
            acts += pick_and_place(grasp, g, place, lift=0.16, place_yaw=g + turn, compact=True)
        return acts

    def success(self, scene, ep):
        from mvpdata.sim.tasks.base import grasped_bodies

        spokes = self.spokes(scene, ep)
        hung = 0
        for mug in ep.bodies["mugs"]:
            pos, yaw = body_pose(scene, mug)
            ring = pos[:2] + rot2(yaw) @ np.array([HANDLE, 0.0])
            ring_z = pos[2] + RING_Z
            if ring_z < TABLE_TOP_Z + SPOKE_H and any(np.hypot(*(ring - s)) < RING_IN for s in spokes):
                hung += 1
        return hung >= ep.info["count"] and not grasped_bodies(scene)
