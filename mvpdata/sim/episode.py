"""Run one demonstration: set up a task, let the expert act through the controller, record every
frame's state and the objects' poses, find the keyframes, then render the chosen frames.

Rendering four cameras costs about 100 ms a frame, so only keyframes and every `camera_every`-th
frame are rendered, after the episode, by putting the robot and the objects back where they were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpdata.sim import cameras
from mvpdata.sim.controller import ActionError, Recorder, execute
from mvpdata.keyframes import keyframes
from mvpdata.sim.scene import ARM_JOINTS, FINGER_JOINTS, Scene, make_scene
from mvpdata.sim.tasks import Task


@dataclass
class EpisodeResult:
    """Arrays of one episode (T frames, C camera frames, K keyframes) and what happened."""

    frames: dict  # joints (T, 9), velocities (T, 9), gripper_pos (T, 3), gripper_quat (T, 4),
    #               gripper_open (T,), ignore_collisions (T,)
    camera_frames: np.ndarray  # (C,) frame indices
    cams: dict  # rgb (C, 4, H, W, 3) uint8, depth (C, 4, H, W) float32 m, intrinsics (C, 4, 3, 3), extrinsics (C, 4, 4, 4)
    keyframes: np.ndarray  # (K,) frame indices
    instruction: str
    variation: int
    success: bool
    error: str | None = None
    perturbation: dict | None = None  # {"factor": name, "values": {factor: drawn values}}


def _bodies(scene: Scene) -> list[int]:
    out = []
    for v in scene.bodies.values():
        out += list(v) if isinstance(v, (list, tuple)) else [v]
    return out


def _snapshot(scene: Scene, bodies: list[int]) -> list:
    import pybullet as p

    cid = scene.client
    snap = []
    for b in bodies:
        pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=cid)
        joints = [p.getJointState(b, j, physicsClientId=cid)[0] for j in range(p.getNumJoints(b, physicsClientId=cid))]
        snap.append((pos, orn, joints))
    return snap


def _restore(scene: Scene, bodies: list[int], snap: list, robot_q: np.ndarray) -> None:
    import pybullet as p

    cid = scene.client
    for b, (pos, orn, joints) in zip(bodies, snap):
        p.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=cid)
        for j, q in enumerate(joints):
            p.resetJointState(b, j, q, physicsClientId=cid)
    for j, q in zip(ARM_JOINTS + FINGER_JOINTS, robot_q):
        p.resetJointState(scene.robot, j, q, physicsClientId=cid)


def setup_episode(scene: Scene, task: Task, seed: int, variation: int, perturb: str | None = None):
    """Set task up in scene for episode seed (with perturbation perturb drawn from its own generator
    seeded by seed), then let the objects settle: (Episode, the perturbation's drawn values)."""
    import pybullet as p

    from mvpdata.sim import perturb as perturbations

    rng = np.random.default_rng(seed)
    values: dict = {}
    if perturb is not None:
        prng = np.random.default_rng([seed, 0x50455254])
        values = perturbations.sample(perturbations.factors_for(task, perturb), prng)
        scene.scales = perturbations.scales(values)
    ep = task.setup(scene, rng, variation)
    if perturb is not None:
        perturbations.apply(scene, task, ep, values, prng)
    for _ in range(20):  # let objects settle
        p.stepSimulation(physicsClientId=scene.client)
    return ep, values


def run_episode(task: Task, seed: int, variation: int, *, camera_every: int = 10,
                image_size: int = cameras.IMAGE_SIZE, render: bool = True, robot_visuals: str = "lowpoly",
                perturb: str | None = None) -> EpisodeResult:
    """One seeded episode of task at variation, the expert acting; cameras rendered afterwards.

    perturb: a COLOSSEUM factor or all_mixed (mvpdata.sim.perturb), drawn from its own generator
    seeded by `seed`, so the scene is otherwise the unperturbed episode's."""
    scene = make_scene(robot_visuals=robot_visuals)
    try:
        ep, values = setup_episode(scene, task, seed, variation, perturb)
        bodies = _bodies(scene)
        rec = Recorder()
        ignore: list[bool] = []
        poses: list = []

        def on_frame():
            task.on_frame(scene, ep)
            poses.append(_snapshot(scene, bodies))
            while len(ignore) < len(rec):
                ignore.append(current_ignore[0])

        current_ignore = [False]
        rec.record(scene, True)
        poses.append(_snapshot(scene, bodies))
        ignore.append(False)
        error = None
        try:
            for action in task.expert(scene, ep):
                current_ignore[0] = bool(action[3])
                execute(scene, action, rec, on_frame=on_frame)
        except ActionError as exc:
            error = str(exc)
        success = error is None and task.success(scene, ep)
        vel = np.asarray(rec.velocities)
        kf = np.asarray(keyframes(rec.gripper_open, vel[:, :7]), dtype=np.int64)
        frames = {
            "joints": np.asarray(rec.joints, np.float32), "velocities": vel.astype(np.float32),
            "gripper_pos": np.asarray(rec.gripper_pos, np.float32), "gripper_quat": np.asarray(rec.gripper_quat, np.float32),
            "gripper_open": np.asarray(rec.gripper_open, np.uint8), "ignore_collisions": np.asarray(ignore, np.uint8),
        }
        t = len(rec)
        chosen = np.array(sorted(set(range(0, t, camera_every)) | set(kf.tolist())), dtype=np.int64)
        n_cam = len(cameras.CAMERAS)
        cams = {"rgb": np.zeros((len(chosen), n_cam, image_size, image_size, 3), np.uint8),
                "depth": np.zeros((len(chosen), n_cam, image_size, image_size), np.float32),
                "intrinsics": np.zeros((len(chosen), n_cam, 3, 3), np.float32),
                "extrinsics": np.zeros((len(chosen), n_cam, 4, 4), np.float32)}
        if render:
            for c, f in enumerate(chosen):
                _restore(scene, bodies, poses[f], frames["joints"][f])
                for k, (name, fr) in enumerate(cameras.render_all(scene, size=image_size).items()):
                    cams["rgb"][c, k], cams["depth"][c, k] = fr.rgb, fr.depth
                    cams["intrinsics"][c, k], cams["extrinsics"][c, k] = fr.intrinsics, fr.extrinsics
        return EpisodeResult(frames=frames, camera_frames=chosen, cams=cams, keyframes=kf, instruction=ep.instruction,
                             variation=variation, success=bool(success), error=error,
                             perturbation=None if perturb is None else {"factor": perturb, "values": values})
    finally:
        scene.close()
