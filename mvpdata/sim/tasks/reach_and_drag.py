"""reach_and_drag: pick up the stick and use it to drag the cube onto the target of the named
colour (RLBench: 20 colours; the paper's "drag stick").

RLBench's scene: a stick lying on the table, a cube out of easy reach, a target square of the
named colour between the cube and the robot and, in PerAct's fork, three distractor squares of
other colours. Here the same, from boxes: the expert grasps the stick near one
end, lifts it, turns it across the drag direction, lowers it behind the cube (the cube's far side
from the target) and drags the cube onto the target in three straight moves, as RLBench's expert
moves between its waypoints. RLBench's success: DetectedCondition(cube, the target's sensor),
no NothingGrasped (rlbench/tasks/reach_and_drag.py); here the cube's centre over the target
square, resting on the table.
"""

from __future__ import annotations

import numpy as np

from mvpdata.contract import COLOUR_NAMES, COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import (
    Episode,
    Task,
    add_box,
    add_marker,
    body_pose,
    down_quat,
    rot2,
    templates,
    tool_actions,
)

STICK_HALF = (0.15, 0.008, 0.012)  # along its length, across, up
GRIP = 0.03  # the grasp point from the stick's end
CUBE = 0.02  # half size
TARGET_HALF = 0.045
DRAG = 0.17  # from the cube's start to the target's centre
CLEAR = 0.012  # between the cube's face and the stick's side when the stick comes down
TEMPLATES = ("use the stick to drag the cube onto the {} target",
             "pick up the stick and use it to push or pull the cube onto the {} target",
             "drag the block towards the {} square on the table top",
             "grasping the stick by one end, pick it up and use the its other end to move the block onto the {} target")


class ReachAndDrag(Task):
    name = "reach_and_drag"
    n_variations = 20
    manipulated, receivers, colour_cues = ("cube",), ("targets",), ("targets",)
    scalable = ("mo", "ro")  # the cube's size and the squares' are read by the expert and the rule

    def setup(self, scene, rng, variation):
        colour = COLOUR_NAMES[variation % len(COLOUR_NAMES)]
        # the cube far out, four targets between it and the robot, fanned out; the named one at a
        # random place among them, the other three coloured as PerAct's fork colours its
        # distractors (colours index + 5, + 6, + 7)
        cx, cy = rng.uniform(0.33, 0.42), rng.uniform(-0.08, 0.08)
        fan = np.pi + np.array([-0.9, -0.3, 0.3, 0.9]) + rng.uniform(-0.1, 0.1)
        slot = int(rng.integers(4))
        others = [COLOUR_NAMES[(variation + k) % len(COLOUR_NAMES)] for k in (5, 6, 7)]
        colours = others[:slot] + [colour] + others[slot:]
        th = TARGET_HALF * scene.scales["ro"]
        targets = []
        for a, c in zip(fan, colours):
            xy = np.array([cx, cy]) + DRAG * np.array([np.cos(a), np.sin(a)])
            targets.append(add_marker(scene, (th, th, 0.0005), (xy[0], xy[1], TABLE_TOP_Z + 0.0005), (*COLOURS[c], 1.0),
                                      yaw=float(a)))
        ang = float(fan[slot])  # the drag direction
        tx, ty = np.array([cx, cy]) + DRAG * np.array([np.cos(ang), np.sin(ang)])
        half = CUBE * scene.scales["mo"]
        cube = add_box(scene, (half,) * 3, (cx, cy, TABLE_TOP_Z + half), (0.1, 0.1, 0.8, 1.0), mass=0.05,
                       yaw=float(rng.uniform(-0.6, 0.6)), friction=0.5)
        # the stick on the near side of the table, to the left or right, lying roughly along x
        side = -1.0 if cy > 0 else 1.0
        sx, sy = rng.uniform(0.1, 0.2), side * rng.uniform(0.2, 0.28)
        syaw = float(rng.uniform(-0.4, 0.4))
        stick = add_box(scene, STICK_HALF, (sx, sy, TABLE_TOP_Z + STICK_HALF[2]), (0.55, 0.35, 0.15, 1.0), mass=0.1,
                        yaw=syaw, friction=1.0)
        texts = templates(TEMPLATES, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"cube": cube, "targets": targets, "stick": stick},
                     info={"colour": colour, "angle": ang, "target": (float(tx), float(ty)), "target_half": th,
                           "half": half})
        scene.bodies.update(ep.bodies)
        return ep

    def _behind(self, scene, ep) -> np.ndarray:
        """Where the stick meets the cube's far side at the drag's start (xy, m)."""
        cube, _ = body_pose(scene, ep.bodies["cube"])
        u = np.array([np.cos(ep.info["angle"]), np.sin(ep.info["angle"])])
        return cube[:2] - (ep.info["half"] + STICK_HALF[1] + CLEAR) * u

    def expert(self, scene, ep):
        spos, syaw = body_pose(scene, ep.bodies["stick"])
        cube, _ = body_pose(scene, ep.bodies["cube"])
        ang = ep.info["angle"]
        u = np.array([np.cos(ang), np.sin(ang)])
        # grasp the stick at its robot-side end (the end nearer x = 0): the stick then reaches
        # along +a from the grasp, a its axis pointing away from that end
        a = rot2(syaw) @ np.array([1.0, 0.0])
        if a[0] < 0:
            a, syaw = -a, syaw + np.pi
        grasp_xy = spos[:2] - (STICK_HALF[0] - GRIP) * a
        z_grasp = TABLE_TOP_Z + STICK_HALF[2] + 0.004
        q0 = down_quat(syaw)
        # at the drag the stick lies across u, reaching from the grasp towards the cube's side
        # that keeps the wrist nearer its start: of the two perpendiculars, the one nearer a
        perps = [np.array([-u[1], u[0]]), np.array([u[1], -u[0]])]
        s = max(perps, key=lambda v: float(v @ a))
        turn = float(np.arctan2(a[0] * s[1] - a[1] * s[0], a @ s))
        q1 = down_quat(syaw + turn)
        reach = 0.6 * 2 * STICK_HALF[0] - GRIP  # the cube meets the stick there, past its middle
        behind = self._behind(scene, ep)
        start = behind - reach * s
        end = np.asarray(ep.info["target"]) - (ep.info["half"] + STICK_HALF[1]) * u - reach * s
        z_drag = TABLE_TOP_Z + STICK_HALF[2] + 0.006
        return tool_actions(grasp_xy, z_grasp, q0, start, end, z_drag, q1, lift=TABLE_TOP_Z + 0.09)

    def keep_clear(self, scene, ep):
        """The box the held stick sweeps from the start of the drag to its end: both ends of
        the stick at both places, 3 cm round."""
        acts = self.expert(scene, ep)
        start, end = np.asarray(acts[4][0][:2]), np.asarray(acts[-1][0][:2])
        behind = np.asarray(self._behind(scene, ep))
        s = (behind - start) / max(np.linalg.norm(behind - start), 1e-9)  # along the stick, from the grasp
        ends = [p + d * s for p in (start, end) for d in (-GRIP, 2 * STICK_HALF[0] - GRIP)]
        return [(np.min(ends, axis=0) - 0.03, np.max(ends, axis=0) + 0.03)]

    def success(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["cube"])
        tx, ty = ep.info["target"]
        local = rot2(-ep.info["angle"]) @ (pos[:2] - np.array([tx, ty]))
        th = ep.info["target_half"]
        return bool(abs(local[0]) < th and abs(local[1]) < th and pos[2] < TABLE_TOP_Z + 2 * ep.info["half"])
