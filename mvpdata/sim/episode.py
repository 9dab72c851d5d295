"""Run one demonstration: set up a task, let the expert act through the controller, record every
frame's state and the objects' poses, find the keyframes, then render the chosen frames.

Rendering four cameras costs about 100 ms a frame, so only keyframes and every `camera_every`-th
frame are rendered, after the episode, by putting the robot and the objects back where they were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpdata.contract import key_digest
from mvpdata.ops.keyframes import keyframes
from mvpdata.sim import cameras
from mvpdata.sim.controller import ActionError, Recorder, execute
from mvpdata.sim.scene import ARM_JOINTS, FINGER_JOINTS, Scene, gripper_pose, make_scene
from mvpdata.sim.tasks import Task


def episode_seed(seed: int, split: str, task: str, variation: int, index: int, attempt: int) -> int:
    """The simulator seed of one episode: a stable hash of the data set's seed, its split, the
    task, the variation, the episode's index and the attempt (collect-demos retries a failed
    one); eval draws its val and test episodes from the same function. The split's name is part
    of the hash, so the splits' seeds are disjoint streams (contract.SPLITS)."""
    return int.from_bytes(key_digest(seed, split, task, variation, index, attempt)[:8], "little") % (2 ** 63)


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
    detours: int = 0  # waypoints the expert made before its first action (run_episode's detours)
    descriptions: tuple = ()  # every phrasing of the variation, RLBench's order (instruction is the first)


#: The seed stream of an episode's detours, apart from its scene's and its perturbation's.
DETOUR_STREAM = 0x44455452


def detour_actions(start, first_action, n: int, rng: np.random.Generator) -> list[tuple]:
    """n waypoints on the way from the gripper's start position (3,) m to the expert's first
    action: each a point spread evenly along the segment, moved by up to 6 cm sideways and raised
    by up to 8 cm (uniform draws from rng), the gripper open and turned as in the first action.

    Why: every expert of the suite makes the same number of moves before it grasps, so the
    keyframe index (the time input) alone tells a policy when to close the gripper. Detours
    make that index vary from one demonstration to the next without changing what is grasped."""
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(first_action[0], dtype=np.float64)
    out = []
    for i in range(n):
        point = start + (goal - start) * (i + 1) / (n + 1)
        point = point + np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.06, 0.06), rng.uniform(0.0, 0.08)])
        out.append((tuple(float(v) for v in point), tuple(first_action[1]), True, False))
    return out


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
                perturb: str | None = None, detours: int = 0, render_failed: bool = True) -> EpisodeResult:
    """One seeded episode of task at variation, the expert acting; cameras rendered afterwards.

    perturb: a COLOSSEUM factor or all_mixed (mvpdata.sim.perturb), drawn from its own generator
    seeded by `seed`, so the scene is otherwise the unperturbed episode's.
    detours: the expert first makes between 0 and this many extra waypoints (detour_actions; the
    number and the points drawn from their own generator seeded by `seed`), so that its grasp
    falls at a keyframe index that varies; the scene is the one without detours.
    render_failed False: an episode the expert failed gets no camera frames rendered (their
    arrays are zeros): collect-demos keeps no frames of a failed attempt."""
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
        n_detours = 0
        try:
            actions = task.expert(scene, ep)
            if detours > 0:
                drng = np.random.default_rng([seed, DETOUR_STREAM])
                n_detours = int(drng.integers(0, detours + 1))
                actions = detour_actions(gripper_pose(scene)[0], actions[0], n_detours, drng) + list(actions)
            for action in actions:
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
        if render and (success or render_failed):
            for c, f in enumerate(chosen):
                _restore(scene, bodies, poses[f], frames["joints"][f])
                for k, (name, fr) in enumerate(cameras.render_all(scene, size=image_size, points=False).items()):
                    cams["rgb"][c, k], cams["depth"][c, k] = fr.rgb, fr.depth
                    cams["intrinsics"][c, k], cams["extrinsics"][c, k] = fr.intrinsics, fr.extrinsics
        return EpisodeResult(frames=frames, camera_frames=chosen, cams=cams, keyframes=kf, instruction=ep.instruction,
                             variation=variation, success=bool(success), error=error,
                             perturbation=None if perturb is None else {"factor": perturb, "values": values},
                             detours=n_detours, descriptions=tuple(ep.descriptions))
    finally:
        scene.close()
