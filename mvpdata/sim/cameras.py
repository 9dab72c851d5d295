"""RLBench's four cameras in pybullet: front, left_shoulder, right_shoulder, wrist.

Each frame gives RGB uint8 (H, W, 3), metric depth float32 (H, W) in metres, the intrinsics K
(3, 3) and the extrinsics (4, 4): the camera-to-world pose, OpenCV axes (x right, y down, z
forward), and the world-frame point cloud (H, W, 3). Rendering is headless (TinyRenderer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpdata import contract
from mvpdata.ops.geometry import unproject
from mvpdata.sim.scene import HAND_LINK, Scene

CAMERAS = contract.DEMO_CAMERAS
IMAGE_SIZE = 128
NEAR, FAR = contract.CAMERA_NEAR, contract.CAMERA_FAR
#: Fixed cameras: eye and target in world metres, vertical field of view in degrees.
FIXED = {
    "front": ((1.35, 0.0, 1.58), (0.2, 0.0, 0.85), 40.0),
    "left_shoulder": ((-0.25, 0.55, 1.55), (0.35, 0.0, 0.8), 50.0),
    "right_shoulder": ((-0.25, -0.55, 1.55), (0.35, 0.0, 0.8), 50.0),
}
WRIST_FOV = 60.0


@dataclass
class CameraFrame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis
    intrinsics: np.ndarray  # (3, 3)
    extrinsics: np.ndarray  # (4, 4) camera-to-world, OpenCV axes
    points: np.ndarray | None  # (H, W, 3) float32 world metres (None: not asked for)


def intrinsics(fov_deg: float, size: int = IMAGE_SIZE) -> np.ndarray:
    f = (size / 2) / np.tan(np.deg2rad(fov_deg) / 2)
    return np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])


def look_at(eye, target, up=(0, 0, 1.0)) -> np.ndarray:
    """Camera-to-world (4, 4) with OpenCV axes: z toward the target, x right, y down."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, (1.0, 0.0, 0.0))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = eye
    return pose


def camera_pose(scene: Scene, name: str, offset: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """(camera-to-world pose, fov) of a camera now; offset (4, 4) perturbs a fixed camera."""
    import pybullet as p

    if name == "wrist":
        state = p.getLinkState(scene.robot, HAND_LINK, computeForwardKinematics=True, physicsClientId=scene.client)
        rot = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        pose = np.eye(4)
        pose[:3, :3] = rot  # the hand's z axis points out of the gripper: the optical axis
        pose[:3, 3] = np.asarray(state[4]) - 0.1 * rot[:, 2] + 0.05 * rot[:, 0]
        return pose, WRIST_FOV
    eye, target, fov = FIXED[name]
    pose = look_at(eye, target)
    if offset is not None:
        pose = pose @ offset
    return pose, fov


def render_camera(scene: Scene, pose: np.ndarray, fov: float, size: int = IMAGE_SIZE, light_color=None,
                  points: bool = True) -> CameraFrame:
    """Render one camera (pose camera-to-world, OpenCV axes) with pybullet's TinyRenderer.

    light_color: the light's RGB in [0, 1] (pybullet's default: white). points False: the world
    points are not computed (a demonstration stores depth and the camera, not the points)."""
    import pybullet as p

    eye = pose[:3, 3]
    forward, down = pose[:3, 2], pose[:3, 1]
    view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), (-down).tolist())
    proj = p.computeProjectionMatrixFOV(fov, 1.0, NEAR, FAR)
    extra = {} if light_color is None else {"lightColor": list(light_color)}
    _, _, rgba, zbuf, _ = p.getCameraImage(size, size, view, proj, renderer=p.ER_TINY_RENDERER,
                                           flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=scene.client, **extra)
    rgb = np.asarray(rgba, np.uint8).reshape(size, size, 4)[:, :, :3]
    zbuf = np.asarray(zbuf, np.float64).reshape(size, size)
    depth = (FAR * NEAR / (FAR - (FAR - NEAR) * zbuf)).astype(np.float32)
    k = intrinsics(fov, size)
    return CameraFrame(rgb=rgb, depth=depth, intrinsics=k, extrinsics=pose,
                       points=unproject(depth, k, pose) if points else None)


def render_all(scene: Scene, names=CAMERAS, size: int = IMAGE_SIZE, offsets: dict | None = None,
               light_color=None, points: bool = True) -> dict[str, CameraFrame]:
    """Every named camera now. offsets: {name: (4, 4)} perturbations of fixed cameras (in the
    camera's frame); light_color, points: see render_camera. offsets and light_color default to
    the scene's render_options (set by a perturbation), if any."""
    opts = getattr(scene, "render_options", None) or {}
    offsets = offsets if offsets is not None else opts.get("offsets")
    light_color = light_color if light_color is not None else opts.get("light_color")
    out = {}
    for name in names:
        pose, fov = camera_pose(scene, name, (offsets or {}).get(name))
        out[name] = render_camera(scene, pose, fov, size, light_color=light_color, points=points)
    return out
