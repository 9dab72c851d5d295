"""turn_tap: turn the left or the right tap (RLBench: 2 variations). The tap has two lever
handles on vertical revolute joints; the expert grips the named lever's hub between its fingers
and turns its wrist by 100 degrees about the hub's axis: one motion, as RLBench's expert turns
the tap between two waypoints (the lever's start and end).

Why a wrist turn and not a push: an earlier expert pushed the lever round in 25-degree steps
along its tip's arc, keyframes 2.2 cm apart, under 1.5 pixels of a 66 px view, so a learnt
translation heatmap could not tell one step from the next (docs/log/2026-12-19-09-3000-steps.md).
The wrist turn's keyframes differ in the gripper's state and a 100-degree yaw instead."""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_compound, body_pose, down_quat, rot2, symmetric_yaw, templates

BASE_HALF = (0.04, 0.12, 0.03)
HANDLE_Y = 0.075  # the levers' axes, either side of the spout
LEVER = 0.06  # lever length from its axis
LEVER_Z = 2 * BASE_HALF[2] + 0.012  # lever centre height above the table
WRIST_TURN_DEG = 100.0  # the expert's turn (the joint stops at 90 + 11 degrees)
# RLBench's turn_tap: JointCondition(the chosen tap's joint, 1.57), met when the revolute joint has
# turned more than 1.57 rad either way from where it started (rlbench/tasks/turn_tap.py)
TURNED = 1.57
METAL, RED, BLUE = (0.75, 0.75, 0.78, 1.0), (0.8, 0.1, 0.1, 1.0), (0.1, 0.2, 0.8, 1.0)


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/turn_tap.py), in its order; the first is RVT's.
TEMPLATES = ('turn {0} tap',
    'rotate the {0} tap',
    'grasp the {0} tap and turn it')


class TurnTap(Task):
    name = "turn_tap"
    n_variations = 2
    manipulated, receivers, colour_cues = ("tap",), (), ()

    def setup(self, scene, rng, variation):
        x, y = rng.uniform(0.3, 0.42), rng.uniform(-0.15, 0.15)
        yaw = float(rng.uniform(-0.4, 0.4))
        base = [(BASE_HALF, (0, 0, 0), METAL), ((0.015, 0.015, 0.05), (0.0, 0.0, BASE_HALF[2] + 0.05), METAL),
                ((0.05, 0.012, 0.012), (-0.04, 0.0, BASE_HALF[2] + 0.088), METAL)]  # the spout, over the front
        links = []
        for side, colour in ((1, RED), (-1, BLUE)):  # left (+y) hot, right (-y) cold
            parts = [((0.01, 0.01, 0.012), (0, 0, 0), METAL),  # hub
                     ((LEVER / 2, 0.007, 0.008), (-LEVER / 2, 0, 0), colour)]  # the lever, towards the robot
            links.append(dict(parts=parts, mass=0.05, offset=(0.0, side * HANDLE_Y, LEVER_Z - BASE_HALF[2]),
                              joint="revolute", axis=(0, 0, 1), lower=-np.pi / 2 - 0.2, upper=np.pi / 2 + 0.2,
                              friction_force=0.05))
        tap = add_compound(scene, base, (x, y, TABLE_TOP_Z + BASE_HALF[2]), yaw=yaw, links=links)
        side = ("left", "right")[variation % 2]
        texts = templates(TEMPLATES, side)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts, bodies={"tap": tap},
                     info={"joint": variation % 2, "side": side})
        scene.bodies.update(ep.bodies)
        return ep

    def _lever(self, scene, ep, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Axis (2,), lever direction and its direction of motion (2,) at lever angle theta."""
        pos, yaw = body_pose(scene, ep.bodies["tap"])
        sign = 1.0 if ep.info["joint"] == 0 else -1.0
        axis = pos[:2] + rot2(yaw) @ np.array([0.0, sign * HANDLE_Y])
        d = rot2(yaw + theta) @ np.array([-1.0, 0.0])
        t = rot2(yaw + theta) @ np.array([0.0, -1.0])
        return axis, d, t

    def expert(self, scene, ep):
        _, yaw = body_pose(scene, ep.bodies["tap"])
        # the left lever turns clockwise seen from above (outwards), the right one anticlockwise
        turn = -1.0 if ep.info["joint"] == 0 else 1.0
        axis, _, _ = self._lever(scene, ep, 0.0)
        # fingers closing across the lever onto the hub's sides; of the two equivalent grasps (a
        # half turn apart) the one whose turn is centred on the wrist's middle
        half = np.deg2rad(WRIST_TURN_DEG) / 2
        mid = symmetric_yaw(yaw + np.pi / 2 + turn * half)
        start, end = down_quat(mid - turn * half), down_quat(mid + turn * half)
        x, y, z = axis[0], axis[1], TABLE_TOP_Z + LEVER_Z
        return [((x, y, z + 0.1), start, True, False),  # above the hub
                ((x, y, z), start, True, False),  # fingers either side of it
                ((x, y, z), start, False, False),  # grip
                ((x, y, z), end, False, False),  # turn the wrist, the lever with it
                ((x, y, z), end, True, False),  # let go
                ((x, y, z + 0.1), end, True, True)]

    def success(self, scene, ep):
        import pybullet as p

        angle = p.getJointState(ep.bodies["tap"], ep.info["joint"], physicsClientId=scene.client)[0]
        return bool(abs(angle) > TURNED)  # the joint starts at 0
