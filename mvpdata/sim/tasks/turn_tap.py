"""turn_tap: turn the left or the right tap (RLBench: 2 variations). The tap has two lever
handles on vertical revolute joints; the expert pushes the named lever round a quarter turn with
its closed fingers, in short steps along the lever tip's arc."""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_compound, body_pose, down_quat, rot2, symmetric_yaw

BASE_HALF = (0.04, 0.12, 0.03)
HANDLE_Y = 0.075  # the levers' axes, either side of the spout
LEVER = 0.06  # lever length from its axis
LEVER_Z = 2 * BASE_HALF[2] + 0.012  # lever centre height above the table
PUSH_R = 0.045  # where the fingers push along the lever
TURNED = np.pi / 3  # a tap counts as turned past this angle
METAL, RED, BLUE = (0.75, 0.75, 0.78, 1.0), (0.8, 0.1, 0.1, 1.0), (0.1, 0.2, 0.8, 1.0)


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
        ep = Episode(variation=variation, instruction=f"turn {side} tap", bodies={"tap": tap},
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
        q = down_quat(symmetric_yaw(yaw + np.pi / 2))  # the closed fingers lined up with the lever
        z = TABLE_TOP_Z + LEVER_Z
        acts = []
        for k, theta in enumerate(np.deg2rad([0, 0, 25, 50, 75, 100]) * turn):
            axis, d, t = self._lever(scene, ep, theta)
            xy = axis + PUSH_R * d - turn * 0.022 * t  # behind the lever, on the side it turns away from
            if k == 0:
                acts.append(((xy[0], xy[1], z + 0.1), q, False, False))
            else:
                acts.append(((xy[0], xy[1], z), q, False, False))
        acts.append(((acts[-1][0][0], acts[-1][0][1], z + 0.1), q, False, True))
        return acts

    def success(self, scene, ep):
        import pybullet as p

        angle = p.getJointState(ep.bodies["tap"], ep.info["joint"], physicsClientId=scene.client)[0]
        return bool(abs(angle) >= TURNED)
