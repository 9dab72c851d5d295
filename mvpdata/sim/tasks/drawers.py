"""open_drawer and put_item_in_drawer: a cabinet of three drawers on prismatic joints (RLBench:
bottom, middle, top; one variation each).

The cabinet's front faces the robot. Each drawer is a tray with a front panel and a vertical bar
handle; the expert grasps the handle with the gripper pointing into the cabinet and 45 degrees
down (the Panda cannot hold its hand level this low and near), and pulls.
"""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_box, add_compound, body_pose, pick_and_place, rot2, templates

BODY_HALF = (0.1, 0.16, 0.2)  # the cabinet; its front face at x = -0.1 in its frame
LEVELS = ("bottom", "middle", "top")
DRAWER_Z = (0.1, 0.2, 0.3)  # drawer centres above the table
HANDLE_X = -0.135  # the handle bar's axis, in the cabinet frame (a drawer closed)
PULL = 0.16  # the expert's pull (the joint stops at 0.17)
# RLBench's open_drawer: JointCondition(drawer joint, 0.15), met when the prismatic joint has moved
# more than 0.15 m from where it started (rlbench/tasks/open_drawer.py, rlbench/backend/conditions.py)
OPENED = 0.15
TILT = np.pi / 4  # the gripper points this far below the horizontal
WOOD, DARK = (0.55, 0.4, 0.3, 1.0), (0.2, 0.2, 0.2, 1.0)


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/open_drawer.py), in its order; the first is RVT's.
TEMPLATES_OPEN_DRAWER = ('open the {0} drawer',
    'grip the {0} handle and pull the {0} drawer open',
    'slide the {0} drawer open')


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/put_item_in_drawer.py), in its order; the first is RVT's.
TEMPLATES_PUT_ITEM_IN_DRAWER = ('put the item in the {0} drawer',
    'put the block away in the {0} drawer',
    'open the {0} drawer and place the block inside of it',
    'leave the block in the {0} drawer')


def drawer_parts():
    """The tray, front panel and handle of one drawer, in its joint frame (its centre, closed)."""
    return [((0.085, 0.13, 0.005), (0.0, 0.0, -0.04), WOOD),  # bottom
            ((0.085, 0.005, 0.03), (0.0, 0.125, -0.005), WOOD), ((0.085, 0.005, 0.03), (0.0, -0.125, -0.005), WOOD),
            ((0.005, 0.13, 0.03), (0.08, 0.0, -0.005), WOOD),  # back
            ((0.01, 0.145, 0.045), (-0.09, 0.0, 0.0), (0.75, 0.6, 0.45, 1.0)),  # front panel, its face at -0.1
            ((0.007, 0.007, 0.03), (HANDLE_X, 0.0, 0.0), DARK),  # the bar
            ((0.0175, 0.005, 0.005), (-0.1175, 0.0, 0.027), DARK), ((0.0175, 0.005, 0.005), (-0.1175, 0.0, -0.027), DARK)]


def make_cabinet(scene, rng) -> tuple[int, float]:
    """The cabinet at a random place and turn; returns (body, yaw). Joint k: drawer LEVELS[k]."""
    x, y = rng.uniform(0.57, 0.61), rng.uniform(-0.1, 0.1)
    yaw = float(rng.uniform(-0.25, 0.25))
    links = [dict(parts=drawer_parts(), mass=0.3, offset=(0.0, 0.0, z - BODY_HALF[2]), joint="prismatic",
                  axis=(1, 0, 0), lower=-0.17, upper=0.0, friction_force=3.0) for z in DRAWER_Z]
    body = add_compound(scene, [(BODY_HALF, (0, 0, 0), WOOD)], (x, y, TABLE_TOP_Z + BODY_HALF[2]), yaw=yaw, links=links)
    return body, yaw


def handle_quat(yaw: float) -> tuple:
    """The gripper pointing along the cabinet's +x (into it) and TILT down, fingers closing sideways."""
    import pybullet as p

    return p.getQuaternionFromEuler((np.pi, -(np.pi / 2 - TILT), yaw))


def handle_point(scene, cabinet: int, level: int, opened: float = 0.0) -> np.ndarray:
    """World position of a drawer's handle with the drawer pulled out by `opened` metres."""
    pos, yaw = body_pose(scene, cabinet)
    xy = pos[:2] + rot2(yaw) @ np.array([HANDLE_X - opened, 0.0])
    return np.array([xy[0], xy[1], TABLE_TOP_Z + DRAWER_Z[level]])


def open_actions(scene, cabinet: int, level: int) -> list[tuple]:
    """Approach the handle, grasp it, pull the drawer out in three steps, let go and back off."""
    _, yaw = body_pose(scene, cabinet)
    q = handle_quat(yaw)
    h = handle_point(scene, cabinet, level)
    acts = [(tuple(handle_point(scene, cabinet, level, 0.1)), q, True, False), (tuple(h), q, True, False),
            (tuple(h), q, False, False)]
    for t in (1 / 3, 2 / 3, 1.0):
        acts.append((tuple(handle_point(scene, cabinet, level, t * PULL)), q, False, False))
    end = handle_point(scene, cabinet, level, PULL)
    acts.append((tuple(end), q, True, False))
    back = handle_point(scene, cabinet, level, PULL + 0.06)
    acts.append(((back[0], back[1], back[2] + 0.04), q, True, False))
    return acts


def drawer_opening(scene, cabinet: int, level: int) -> float:
    import pybullet as p

    return -float(p.getJointState(cabinet, level, physicsClientId=scene.client)[0])


class OpenDrawer(Task):
    name = "open_drawer"
    n_variations = 3
    manipulated = ("cabinet",)

    def setup(self, scene, rng, variation):
        cabinet, _ = make_cabinet(scene, rng)
        level = variation % 3
        texts = templates(TEMPLATES_OPEN_DRAWER, LEVELS[level])
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"cabinet": cabinet}, info={"level": level})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        return open_actions(scene, ep.bodies["cabinet"], ep.info["level"])

    def success(self, scene, ep):
        return drawer_opening(scene, ep.bodies["cabinet"], ep.info["level"]) > OPENED


ITEM = 0.02  # half size of the item, a cube


class PutItemInDrawer(Task):
    name = "put_item_in_drawer"
    n_variations = 3
    manipulated, receivers = ("item",), ("cabinet",)

    def setup(self, scene, rng, variation):
        cabinet, yaw = make_cabinet(scene, rng)
        level = variation % 3
        pos, _ = body_pose(scene, cabinet)
        # the item on the table beside the cabinet, on the roomier side
        side = -1.0 if pos[1] > 0 else 1.0
        ix, iy = rng.uniform(0.1, 0.25), pos[1] + side * rng.uniform(0.25, 0.32)
        item = add_box(scene, (ITEM,) * 3, (ix, iy, TABLE_TOP_Z + ITEM), (0.1, 0.3, 0.9, 1.0), mass=0.05,
                       yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)))
        texts = templates(TEMPLATES_PUT_ITEM_IN_DRAWER, LEVELS[level])
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"cabinet": cabinet, "item": item}, info={"level": level})
        scene.bodies.update(ep.bodies)
        return ep

    def _inside(self, scene, ep, opened: float) -> np.ndarray:
        """World point at the middle of the drawer's floor (pulled out by `opened`)."""
        pos, yaw = body_pose(scene, ep.bodies["cabinet"])
        xy = pos[:2] + rot2(yaw) @ np.array([-0.03 - opened, 0.0])  # the tray spans -0.08 .. 0.075
        return np.array([xy[0], xy[1], TABLE_TOP_Z + DRAWER_Z[ep.info["level"]] - 0.035])

    def expert(self, scene, ep):
        acts = open_actions(scene, ep.bodies["cabinet"], ep.info["level"])
        ipos, iyaw = body_pose(scene, ep.bodies["item"])
        _, cyaw = body_pose(scene, ep.bodies["cabinet"])
        drop = self._inside(scene, ep, PULL)
        lift = max(0.25, DRAWER_Z[ep.info["level"]] + 0.15)  # carry the item above the open drawer, not through it
        return acts + pick_and_place(ipos, iyaw, (drop[0], drop[1], drop[2] + ITEM + 0.01), lift=lift, place_yaw=cyaw)

    def success(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["item"])
        cab, yaw = body_pose(scene, ep.bodies["cabinet"])
        opened = drawer_opening(scene, ep.bodies["cabinet"], ep.info["level"])
        local = rot2(-yaw) @ (pos[:2] - cab[:2])
        in_tray = -0.08 - opened < local[0] < 0.075 - opened and abs(local[1]) < 0.125
        floor = TABLE_TOP_Z + DRAWER_Z[ep.info["level"]] - 0.035
        return bool(in_tray and floor - 0.01 < pos[2] < floor + 0.05)
