"""RLBench-format episodes written for tests, as RLBench's dataset generator writes them.

Pickles hold stand-in classes registered under RLBench's own module paths (rlbench.demo.Demo,
rlbench.backend.observation.Observation), so the bytes name the same globals as real RLBench
data. Each camera sees a table plane at TABLE_Z; its depth PNG is packed as RLBench packs it
(24-bit, R the high byte, between near and far) and `world_points` gives the points PyRep's
unprojection (VisionSensor.pointcloud_from_depth_and_camera_params) makes of each pixel. The arm
stops at STOP_FRAME and the gripper closes at GRASP_FRAME: with the last frame, the keyframes.
"""

from __future__ import annotations

import contextlib
import pickle
import sys
import types
from pathlib import Path

import numpy as np
from PIL import Image

from mvpdata.contract import RLBENCH_CAMERAS
from mvpdata.sources.rlbench import encode_depth

TABLE_Z = 0.752
SIZE = 16
FRAMES = 30
STOP_FRAME = 8  # joint velocities are zero over frames 8-11
GRASP_FRAME = 16  # the gripper closes here
KEYFRAMES = [STOP_FRAME, GRASP_FRAME, FRAMES - 1]
NEAR, FAR = 0.01, 3.5
DESCRIPTIONS = {0: ["close the red jar", "screw on the red jar lid"], 1: ["close the blue jar"]}


@contextlib.contextmanager
def rlbench_modules():
    """Stand-in Demo and Observation classes under RLBench's module names, for pickling."""
    names = ["rlbench", "rlbench.demo", "rlbench.backend", "rlbench.backend.observation"]
    saved = {n: sys.modules.get(n) for n in names}
    mods = {n: types.ModuleType(n) for n in names}

    class Demo:
        def __init__(self, observations, random_seed=None, num_reset_attempts=None):
            self._observations = observations
            self.random_seed = random_seed
            self.num_reset_attempts = num_reset_attempts

    class Observation:
        def __init__(self, **fields):
            self.__dict__.update(fields)

    Demo.__module__, Demo.__qualname__ = "rlbench.demo", "Demo"
    Observation.__module__, Observation.__qualname__ = "rlbench.backend.observation", "Observation"
    mods["rlbench.demo"].Demo = Demo
    mods["rlbench.backend.observation"].Observation = Observation
    sys.modules.update(mods)
    try:
        yield Demo, Observation
    finally:
        for n, m in saved.items():
            if m is None:
                sys.modules.pop(n, None)
            else:
                sys.modules[n] = m


def camera(cam: str, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(intrinsics with CoppeliaSim's negative focal lengths, camera-to-world extrinsics)."""
    f = SIZE / (2 * np.tan(np.radians(60) / 2))
    k = np.array([[-f, 0, SIZE / 2], [0, -f, SIZE / 2], [0, 0, 1]])
    i = RLBENCH_CAMERAS.index(cam)
    ang = 2 * np.pi * i / len(RLBENCH_CAMERAS)
    c = np.array([0.3 + 0.8 * np.cos(ang), 0.8 * np.sin(ang), 1.6])
    if cam == "wrist":  # the wrist camera moves with the arm
        c = np.array([0.2 + 0.01 * frame, 0.05, 1.2])
    if cam == "overhead":
        c = np.array([0.25, 0.02, 2.0])
    z = np.array([0.25, 0.0, TABLE_Z]) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0, 0])
    y = np.cross(z, x)
    e = np.eye(4)
    e[:3, :3] = np.stack([x, y, z], 1)
    e[:3, 3] = c
    return k, e


def table_depth(k: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(H, W) metres along the optical axis to the plane z = TABLE_Z, in PyRep's pixel model."""
    u, v = np.meshgrid(np.arange(SIZE), np.arange(SIZE))
    rays = np.stack([u, v, np.ones_like(u)], -1).astype(np.float64) @ np.linalg.inv(k).T  # camera, z = 1
    dz = rays @ e[:3, :3].T
    return (TABLE_Z - e[2, 3]) / dz[..., 2]


def world_points(depth: np.ndarray, k: np.ndarray, e: np.ndarray) -> np.ndarray:
    """PyRep's pointcloud_from_depth_and_camera_params, as written there."""
    h, w = depth.shape
    upc = np.stack([*np.meshgrid(np.arange(w), np.arange(h)), np.ones((h, w))], -1).astype(np.float64)
    pc = upc * depth[..., None]
    c = e[:3, 3:4]
    r_inv = e[:3, :3].T
    ext = np.concatenate([r_inv, -r_inv @ c], -1)
    proj = np.concatenate([k @ ext, [[0, 0, 0, 1]]])
    inv = np.linalg.inv(proj)[:3]
    homo = np.concatenate([pc, np.ones((h, w, 1))], -1)
    return homo @ inv.T


def observations(Observation, seed: int, ignore_collisions: bool) -> list:
    rng = np.random.default_rng(seed)
    obs = []
    for t in range(FRAMES):
        vel = np.full(7, 0.5)
        if STOP_FRAME <= t < STOP_FRAME + 4 or t == 0:
            vel = np.zeros(7)
        misc = {}
        for cam in RLBENCH_CAMERAS:
            k, e = camera(cam, t)
            misc.update({f"{cam}_camera_intrinsics": k, f"{cam}_camera_extrinsics": e,
                         f"{cam}_camera_near": NEAR, f"{cam}_camera_far": FAR})
        q = np.array([1.0, 0.0, 0.0, 0.0]) + 0.01 * t * np.array([0, 0, 1.0, 0])
        fields = dict(joint_positions=rng.normal(size=7) * 0.1 + 0.01 * t, joint_velocities=vel,
                      joint_forces=np.zeros(7), gripper_open=1.0 if t < GRASP_FRAME else 0.0,
                      gripper_pose=np.concatenate([[0.3 + 0.005 * t, -0.1 + 0.004 * t, 0.9 - 0.003 * t],
                                                   q / np.linalg.norm(q)]),
                      gripper_matrix=np.eye(4), gripper_joint_positions=np.array([0.04, 0.04]) * (t < GRASP_FRAME),
                      gripper_touch_forces=np.zeros(6), task_low_dim_state=np.zeros(3), misc=misc,
                      left_shoulder_rgb=None, left_shoulder_depth=None, front_rgb=None, front_depth=None)
        if ignore_collisions:
            fields["ignore_collisions"] = np.array(float(t % 2))
        obs.append(Observation(**fields))
    return obs


def rgb_image(cam: str, t: int) -> np.ndarray:
    u, v = np.meshgrid(np.arange(SIZE), np.arange(SIZE))
    i = RLBENCH_CAMERAS.index(cam)
    return np.stack([u * 15, v * 15, np.full_like(u, 40 * i + t)], -1).astype(np.uint8)


def write_episode(edir: Path, seed: int, *, ignore_collisions: bool = False) -> None:
    edir.mkdir(parents=True, exist_ok=True)
    with rlbench_modules() as (Demo, Observation):
        demo = Demo(observations(Observation, seed, ignore_collisions), random_seed=np.random.RandomState(seed).get_state())
        (edir / "low_dim_obs.pkl").write_bytes(pickle.dumps(demo))
    for cam in RLBENCH_CAMERAS:
        for kind in ("rgb", "depth", "mask"):
            (edir / f"{cam}_{kind}").mkdir(exist_ok=True)
        for t in range(FRAMES):
            k, e = camera(cam, t)
            Image.fromarray(rgb_image(cam, t)).save(edir / f"{cam}_rgb" / f"{t}.png")
            Image.fromarray(encode_depth(table_depth(k, e), NEAR, FAR)).save(edir / f"{cam}_depth" / f"{t}.png")
            Image.fromarray(np.zeros((SIZE, SIZE, 3), np.uint8)).save(edir / f"{cam}_mask" / f"{t}.png")


def write_dataset(root: Path) -> Path:
    """close_jar in RLBench's generator layout (variation0: 2 episodes, variation1: 1), push_buttons
    in PerAct's all_variations layout (2 episodes, variations 0 and 1). Returns root."""
    for var, n in ((0, 2), (1, 1)):
        vdir = root / "close_jar" / f"variation{var}"
        for k in range(n):
            write_episode(vdir / "episodes" / f"episode{k}", seed=10 * var + k)
        vdir.mkdir(parents=True, exist_ok=True)
        (vdir / "variation_descriptions.pkl").write_bytes(pickle.dumps(DESCRIPTIONS[var]))
    for k in range(2):
        edir = root / "push_buttons" / "all_variations" / "episodes" / f"episode{k}"
        write_episode(edir, seed=100 + k, ignore_collisions=True)
        (edir / "variation_descriptions.pkl").write_bytes(pickle.dumps(DESCRIPTIONS[k]))
        (edir / "variation_number.pkl").write_bytes(pickle.dumps(k))
    return root
