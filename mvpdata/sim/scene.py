"""The scene of every task: a Franka Panda at a table whose top lies inside the RLBench workspace.

World frame: metres, z up, as mvpdata.contract. The table top is at TABLE_TOP_Z (RLBench's is at
about 0.75 m); the robot stands at its -x edge facing +x, so the workspace x in [-0.3, 0.7] lies
in front of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TABLE_TOP_Z = 0.752
TABLE_CENTER_XY = (0.25, 0.0)
TABLE_HALF_EXTENTS = (0.6, 0.65, TABLE_TOP_Z / 2)
ROBOT_BASE = (-0.3, 0.0, TABLE_TOP_Z)
#: The Panda's rest pose: 7 arm joints (rad), then the two fingers (m, open).
REST_JOINTS = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785, 0.04, 0.04)
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
HAND_LINK = 11  # panda_grasptarget: between the fingertips


@dataclass
class Scene:
    """A live pybullet scene: client id, body ids, and the table's colour."""

    client: int
    robot: int
    table: int
    plane: int
    bodies: dict = field(default_factory=dict)
    gripper_open: bool = True  # the last gripper command (the fingers' width cannot tell: a grasp stops them)
    scales: dict = field(default_factory=lambda: {"mo": 1.0, "ro": 1.0})  # size perturbations, for set-up
    render_options: dict = field(default_factory=dict)  # camera offsets, light colour (perturbations)

    def close(self) -> None:
        import pybullet as p

        p.disconnect(self.client)


def make_scene(*, table_rgba=(0.62, 0.5, 0.38, 1.0), time_step: float = 1 / 240, robot_visuals: str = "lowpoly") -> Scene:
    """A headless (DIRECT) pybullet world with the plane, the table and the Panda at rest.

    robot_visuals: "lowpoly" (mvpdata.sim.assets: the same robot with decimated visual meshes,
    four-camera frames 2.5x faster) or "full" (pybullet_data's meshes as they are)."""
    import pybullet as p
    import pybullet_data

    if robot_visuals == "lowpoly":
        from mvpdata.sim.assets import panda_urdf

        robot_file = panda_urdf()
    elif robot_visuals == "full":
        robot_file = "franka_panda/panda.urdf"
    else:
        raise ValueError(f"robot_visuals must be 'lowpoly' or 'full', not {robot_visuals!r}")

    cid = p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    p.setTimeStep(time_step, physicsClientId=cid)
    plane = p.loadURDF("plane.urdf", physicsClientId=cid)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS, rgbaColor=table_rgba, physicsClientId=cid)
    table = p.createMultiBody(0, col, vis, basePosition=(*TABLE_CENTER_XY, TABLE_TOP_Z / 2), physicsClientId=cid)
    robot = p.loadURDF(robot_file, basePosition=ROBOT_BASE, useFixedBase=True,
                       flags=p.URDF_USE_SELF_COLLISION, physicsClientId=cid)
    for j, q in zip(ARM_JOINTS + FINGER_JOINTS, REST_JOINTS):
        p.resetJointState(robot, j, q, physicsClientId=cid)
    # the fingers move together, as the real gripper's do (a gear between them)
    gear = p.createConstraint(robot, FINGER_JOINTS[0], robot, FINGER_JOINTS[1], jointType=p.JOINT_GEAR,
                              jointAxis=(1, 0, 0), parentFramePosition=(0, 0, 0), childFramePosition=(0, 0, 0),
                              physicsClientId=cid)
    p.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50, physicsClientId=cid)
    for j in FINGER_JOINTS:
        p.changeDynamics(robot, j, lateralFriction=1.5, physicsClientId=cid)
    return Scene(client=cid, robot=robot, table=table, plane=plane)


def gripper_pose(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) and quaternion xyzw (4,) of the point between the fingertips."""
    import pybullet as p

    state = p.getLinkState(scene.robot, HAND_LINK, computeForwardKinematics=True, physicsClientId=scene.client)
    return np.asarray(state[4]), np.asarray(state[5])


def joint_state(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the 7 arm joints and the 2 fingers, (9,) each."""
    import pybullet as p

    states = p.getJointStates(scene.robot, ARM_JOINTS + FINGER_JOINTS, physicsClientId=scene.client)
    return np.array([s[0] for s in states]), np.array([s[1] for s in states])


def hide_floor(scene: Scene) -> None:
    """Hide the floor plane from the cameras (alpha 0: TinyRenderer skips it); its collisions stay.

    Why: the floor lies at z = 0, below the scene bounds (contract.SCENE_BOUNDS: z from 0.6 m),
    so none of its pixels reaches a cloud cropped to them, and its textured plane filling the
    background was half the time of every 128 px frame (docs/benchmarks.md, "eval"). Only for
    an actor that reads the cropped cloud alone (a policy in eval): the stored demonstrations'
    frames keep their floor."""
    import pybullet as p

    p.changeVisualShape(scene.plane, -1, rgbaColor=(1.0, 1.0, 1.0, 0.0), physicsClientId=scene.client)
