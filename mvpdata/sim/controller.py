"""One controller for the expert and a learned policy: execute a keyframe action.

An action is (gripper position (3,) m, quaternion xyzw (4,), gripper open (bool), ignore
collisions (bool)), as RLBench's planning action mode takes it. The controller solves IK for the
target pose, interpolates the joints from where they are, steps the simulation, then opens or
closes the gripper. Each simulation frame's joint state is recorded (the cameras are rendered
later, for the frames chosen). An unreachable pose is an ActionError, not a crash.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mvpdata.sim.scene import ARM_JOINTS, FINGER_JOINTS, HAND_LINK, Scene, gripper_pose, joint_state

FINGER_OPEN, FINGER_CLOSED = 0.04, 0.0
#: Arm poses IK also starts from when it fails from the present one: the hand pointing forward
#: and down (wrist bent up), for handles on vertical faces.
SEEDS = ((0.0, 0.2, 0.0, -2.0, 0.0, 3.0, 0.785), (0.0, 0.5, 0.0, -2.4, 0.0, 3.6, 0.785),
         (0.0, 0.8, 0.0, -1.0, 0.0, 3.4, 0.785))


class ActionError(RuntimeError):
    """An action the robot cannot execute (unreachable pose, a collision it may not ignore)."""


@dataclass
class Recorder:
    """Per-frame state: joint positions and velocities (9,), gripper pose, gripper open."""

    joints: list = field(default_factory=list)
    velocities: list = field(default_factory=list)
    gripper_pos: list = field(default_factory=list)
    gripper_quat: list = field(default_factory=list)
    gripper_open: list = field(default_factory=list)

    def record(self, scene: Scene, is_open: bool) -> None:
        q, dq = joint_state(scene)
        pos, quat = gripper_pose(scene)
        self.joints.append(q)
        self.velocities.append(dq)
        self.gripper_pos.append(pos)
        self.gripper_quat.append(quat)
        self.gripper_open.append(bool(is_open))

    def __len__(self) -> int:
        return len(self.joints)


def solve_ik(scene: Scene, pos, quat, *, tolerance: float = 0.01, iterations: int = 200) -> np.ndarray:
    """Arm joint angles (7,) within the joint limits that put the gripper at pos/quat, or ActionError.

    pybullet's IK stops short from far away and may step past a joint limit near a wrist flip:
    it is refined from each solution (clipped into the limits) a few times, starting from the
    arm's present joints, then, if that fails, from the rest pose and from SEEDS."""
    import pybullet as p

    from mvpdata.sim.scene import REST_JOINTS

    cid = scene.client
    saved = [s[0] for s in p.getJointStates(scene.robot, ARM_JOINTS, physicsClientId=cid)]
    lower = np.array([p.getJointInfo(scene.robot, j, physicsClientId=cid)[8] for j in ARM_JOINTS])
    upper = np.array([p.getJointInfo(scene.robot, j, physicsClientId=cid)[9] for j in ARM_JOINTS])
    want_q = np.asarray(quat, float) / np.linalg.norm(quat)
    best = None
    try:
        for seed in (saved, list(REST_JOINTS[:7]), *SEEDS):
            start = np.clip(seed, lower, upper)
            for j, v in zip(ARM_JOINTS, start):
                p.resetJointState(scene.robot, j, v, physicsClientId=cid)
            for _ in range(8):
                sol = p.calculateInverseKinematics(scene.robot, HAND_LINK, list(pos), list(quat), lowerLimits=lower.tolist(),
                                                   upperLimits=upper.tolist(), jointRanges=(upper - lower).tolist(),
                                                   restPoses=list(start), maxNumIterations=iterations,
                                                   residualThreshold=1e-5, physicsClientId=cid)
                q = np.clip(np.asarray(sol[:7]), lower, upper)
                for j, v in zip(ARM_JOINTS, q):
                    p.resetJointState(scene.robot, j, v, physicsClientId=cid)
                got, got_q = gripper_pose(scene)
                err = float(np.linalg.norm(got - np.asarray(pos)))
                ang = 2 * np.arccos(min(1.0, abs(float(np.dot(got_q, want_q)))))
                if best is None or err + 0.1 * ang < best[1] + 0.1 * best[2]:
                    best = (q, err, ang)
                if err < tolerance / 10 and ang < 0.01:
                    break
            if best[1] <= tolerance and best[2] <= 0.1:
                break
    finally:
        for j, v in zip(ARM_JOINTS, saved):
            p.resetJointState(scene.robot, j, v, physicsClientId=cid)
    q, err, ang = best
    if err > tolerance or ang > 0.1:
        raise ActionError(f"pose {np.round(pos, 3).tolist()} unreachable (IK error {err * 100:.1f} cm, {np.degrees(ang):.0f} deg)")
    return q


def execute(scene: Scene, action, recorder: Recorder | None = None, *, speed: float = 0.6, settle: int = 15,
            on_frame=None) -> None:
    """Move to a keyframe action (pos, quat, gripper_open, ignore_collisions), recording frames.

    The joints move towards the IK solution at a constant rate (the joint that has furthest to go
    at `speed` rad/s), in frames of 1/60 s (4 physics steps of 1/240 s each); on_frame() is called
    after every recorded frame (a task tracks events, a recorder of object poses listens). Then,
    if the action changes the gripper, the fingers move for `settle` frames with the arm still,
    recorded as one frame at the end. Each move ends by holding the target until the arm is still.

    Why constant rate and one gripper frame: the PerAct keyframe rule marks every 5th frame of
    stillness as a stop; an arm that eases in and out, or waits for its fingers frame by frame,
    shows three or four "stops" per waypoint instead of one."""
    import pybullet as p

    pos, quat, want_open, ignore_collisions = action
    cid = scene.client
    target = solve_ik(scene, pos, quat)
    q0, _ = joint_state(scene)
    start = q0[:7]
    n = max(2, int(np.ceil(np.abs(target - start).max() / (speed / 60))))
    is_open = scene.gripper_open
    for t in np.linspace(0, 1, n)[1:]:
        goal = start + (target - start) * t
        p.setJointMotorControlArray(scene.robot, ARM_JOINTS, p.POSITION_CONTROL, targetPositions=goal,
                                    forces=[240.0] * 7, physicsClientId=cid)
        for _ in range(4):
            p.stepSimulation(physicsClientId=cid)
        if recorder is not None:
            recorder.record(scene, is_open)
        if on_frame is not None:
            on_frame()
    # arrive: hold the target until the arm is still (a few frames), so that the keyframe rule
    # sees one stop here
    for _ in range(12):
        if np.all(np.abs(joint_state(scene)[1][:7]) <= 0.05):
            break
        for _ in range(4):
            p.stepSimulation(physicsClientId=cid)
        if recorder is not None:
            recorder.record(scene, is_open)
        if on_frame is not None:
            on_frame()
    if bool(want_open) == is_open:
        return
    scene.gripper_open = bool(want_open)
    finger = FINGER_OPEN if want_open else FINGER_CLOSED
    p.setJointMotorControlArray(scene.robot, FINGER_JOINTS, p.POSITION_CONTROL, targetPositions=[finger] * 2,
                                forces=[60.0] * 2, physicsClientId=cid)
    for _ in range(settle * 4):
        p.stepSimulation(physicsClientId=cid)
    if recorder is not None:
        recorder.record(scene, bool(want_open))
    if on_frame is not None:
        on_frame()
