"""The data contract: the one place where workspace, views, channels and store names are written.

Every stage imports these names instead of repeating them. This module imports nothing of mvpdata.

Frames and units
----------------
* World frame: metres, z up, as in RLBench/PerAct.
* Cube frame: the scene bounds mapped onto [-1, 1]^3 (RVT's ``place_with_mean: False``):
  ``cube = (world - SCENE_CENTER) * CUBE_SCALE``.
"""

from __future__ import annotations

import hashlib
import json
from typing import Literal, get_args

import numpy as np

# --------------------------------------------------------------------------- workspace
#: Scene bounds in world metres: (x_min, y_min, z_min, x_max, y_max, z_max).
SCENE_BOUNDS: tuple[float, float, float, float, float, float] = (-0.3, -0.5, 0.6, 0.7, 0.5, 1.6)
BOUNDS_MIN = np.array(SCENE_BOUNDS[:3], dtype=np.float64)
BOUNDS_MAX = np.array(SCENE_BOUNDS[3:], dtype=np.float64)
#: Centre of the scene bounds in world metres.
SCENE_CENTER = (BOUNDS_MIN + BOUNDS_MAX) / 2.0  # (0.2, 0.0, 1.1)
#: Side of the (cubic) workspace in metres.
SCENE_SIZE = float((BOUNDS_MAX - BOUNDS_MIN).max())  # 1.0
#: Cube units per metre.
CUBE_SCALE = 2.0 / SCENE_SIZE


def world_to_cube(xyz: np.ndarray) -> np.ndarray:
    """Map world points (..., 3) in metres to cube coordinates in [-1, 1]."""
    return (np.asarray(xyz, dtype=np.float64) - SCENE_CENTER) * CUBE_SCALE


def cube_to_world(cube: np.ndarray) -> np.ndarray:
    """Map cube coordinates (..., 3) back to world metres."""
    return np.asarray(cube, dtype=np.float64) / CUBE_SCALE + SCENE_CENTER


def in_bounds(xyz: np.ndarray) -> np.ndarray:
    """Boolean mask (N,) of world points (N, 3) that are finite and inside the scene bounds."""
    xyz = np.asarray(xyz)
    # per axis on the columns, in the points' own dtype: a comparison with NaN or an infinity is
    # False against finite bounds, so this is the finite-and-inside mask, at a quarter of the time
    # of whole-array comparisons upcast to float64 (the cameras' 65k points at every eval step)
    ok = np.ones(xyz.shape[:-1], dtype=bool)
    for k in range(3):
        col = xyz[..., k]
        ok &= (col >= BOUNDS_MIN[k]) & (col <= BOUNDS_MAX[k])
    return ok


# --------------------------------------------------------------------------- virtual views
#: The five orthographic virtual cameras of RVT-1, in tensor order.
VIEWS: tuple[str, ...] = ("top", "front", "back", "left", "right")
#: RVT-1 image size in pixels.
IMAGE_SIZE = 220
#: Per view: (axis, sign) of the image's right direction a, of its up direction b, and of the
#: depth d = 1 - sign * cube[axis] (0 at the camera's face of the cube, 2 at the far face).
#: Read off rvt-conventions.md's table: e.g. front: a = -x, b = +z, depth = 1 - y.
VIEW_AXES: dict[str, tuple[tuple[int, int], tuple[int, int], tuple[int, int]]] = {
    "top": ((0, +1), (1, +1), (2, +1)),
    "front": ((0, -1), (2, +1), (1, +1)),
    "back": ((0, +1), (2, +1), (1, -1)),
    "left": ((1, +1), (2, +1), (0, +1)),
    "right": ((1, -1), (2, +1), (0, -1)),
}
#: Disc radius of a rendered point in NDC units (about 1.3 px at 220 px).
POINT_RADIUS_NDC = 0.012
#: Points composited per pixel (the K nearest).
POINTS_PER_PIXEL = 5


def view_matrix(view: str) -> np.ndarray:
    """(3, 3) matrix M so that M @ cube_xyz = (a, b, depth - 1) for one view.

    a grows to the right of the image, b grows upwards; depth = 1 + (M @ xyz)[2]."""
    (ax, asg), (bx, bsg), (dx, dsg) = VIEW_AXES[view]
    m = np.zeros((3, 3))
    m[0, ax] = asg
    m[1, bx] = bsg
    m[2, dx] = -dsg
    return m


def cube_to_pixel(cube: np.ndarray, view: str, image_size: int = IMAGE_SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project cube points (N, 3) into one view: (column, row, depth), floats.

    column = (1 + a) * S/2 - 0.5, row = (1 - b) * S/2 - 0.5 (pixel centres at integers,
    (0, 0) the top-left pixel); depth in [0, 2]."""
    abd = np.asarray(cube, dtype=np.float64) @ view_matrix(view).T
    s = image_size
    col = (1.0 + abd[:, 0]) * s / 2.0 - 0.5
    row = (1.0 - abd[:, 1]) * s / 2.0 - 0.5
    return col, row, 1.0 + abd[:, 2]


# --------------------------------------------------------------------------- views store
#: How a views store keeps channels 0-2 (docs/views.md): recomputed from depth, or RVT's
#: composited xyz as float16.
XyzMode = Literal["depth", "composite"]
XYZ_MODES: tuple[str, ...] = get_args(XyzMode)


# --------------------------------------------------------------------------- 3D-FRONT
#: How build-3dfront crops a room into objects (mvpdata.sources.front3d): a cube around each
#: furniture item, random cubes, or the whole room.
FrontCrop = Literal["furniture", "random", "room"]
FRONT_CROPS: tuple[str, ...] = get_args(FrontCrop)


# --------------------------------------------------------------------------- episode splits
#: The simulator's episode splits: demonstrations are collected on train; every choice (recipe,
#: steps, checkpoint, augmentation, a default) is made on val; test reports a finished choice.
#: Each split's episode seeds are a hash of its name (mvpdata.sim.episode.episode_seed).
Split = Literal["train", "val", "test"]
SPLITS: tuple[str, ...] = get_args(Split)
#: the splits eval draws its episodes from (train's episodes are evaluated with --episodes-of)
EvalSplit = Literal["val", "test"]
EVAL_SPLITS: tuple[str, ...] = get_args(EvalSplit)
#: What an evaluation's actor is told: each episode's own instruction, or another variation's
#: (mvpdata.sim.plan.swapped_variation), to measure whether the chosen target follows the words.
Instruction = Literal["own", "swapped"]
INSTRUCTIONS: tuple[str, ...] = get_args(Instruction)


# --------------------------------------------------------------------------- demo cameras
#: The demonstrations' cameras (RLBench's four) and their near and far planes in metres: a depth
#: at the far plane is no hit.
DEMO_CAMERAS: tuple[str, ...] = ("front", "left_shoulder", "right_shoulder", "wrist")
#: RLBench's camera names (rlbench/backend/const.py), the ones import-rlbench can keep.
RLBENCH_CAMERAS: tuple[str, ...] = ("left_shoulder", "right_shoulder", "overhead", "wrist", "front")
CAMERA_NEAR, CAMERA_FAR = 0.01, 4.5

# --------------------------------------------------------------------------- proprioception
#: RVT's (and PerAct's) proprioception: [gripper open, finger 1, finger 2, time], fingers
#: clipped to [0, 0.04] m; time = (1 - keyframe index / MAX_KEYFRAMES) * 2 - 1, from 1 at the
#: first keyframe down (RVT's episode_length 25).
PROPRIO_DIM = 4
PROPRIO_TIME = 3
MAX_KEYFRAMES = 25

# --------------------------------------------------------------------------- language
#: RVT's language slot: CLIP's 77 token outputs of width 512 a sample.
LANG_LEN = 77
LANG_DIM = 512
#: The text encoders that fill it (mvpdata.models.language).
TextEncoder = Literal["hashed", "context", "lexicon", "clip"]
TEXT_ENCODERS: tuple[str, ...] = get_args(TextEncoder)
#: RLBench's colour names and RGB values in [0, 1] (rlbench/const.py `colors`), the words of the
#: suite's colour variations; the lexicon text encoder reads the RGB of each.
COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (1.0, 0.0, 0.0), "maroon": (0.5, 0.0, 0.0), "lime": (0.0, 1.0, 0.0), "green": (0.0, 0.5, 0.0),
    "blue": (0.0, 0.0, 1.0), "navy": (0.0, 0.0, 0.5), "yellow": (1.0, 1.0, 0.0), "cyan": (0.0, 1.0, 1.0),
    "magenta": (1.0, 0.0, 1.0), "silver": (0.75, 0.75, 0.75), "gray": (0.5, 0.5, 0.5), "orange": (1.0, 0.5, 0.0),
    "olive": (0.5, 0.5, 0.0), "purple": (0.5, 0.0, 0.5), "teal": (0, 0.5, 0.5), "azure": (0.0, 0.5, 1.0),
    "violet": (0.5, 0.0, 1.0), "rose": (1.0, 0.0, 0.5), "black": (0.0, 0.0, 0.0), "white": (1.0, 1.0, 1.0),
}
COLOUR_NAMES: tuple[str, ...] = tuple(COLOURS)

# --------------------------------------------------------------------------- channels
#: The ten channels of a virtual image, in order.
CHANNELS: tuple[str, ...] = ("x", "y", "z", "r", "g", "b", "depth", "view_loc", "row_loc", "col_loc")
CH_XYZ = slice(0, 3)
CH_RGB = slice(3, 6)
CH_DEPTH = 6
CH_LOC = slice(7, 10)
NUM_CHANNELS = len(CHANNELS)
#: Value of the depth channel on empty pixels (RVT).
EMPTY_DEPTH = -1.0

# --------------------------------------------------------------------------- stores
#: Schema names and versions, written into each store's attributes and checked by readers.
POINTS_SCHEMA = "mvpdata.points"
POINTS_SCHEMA_VERSION = 1
VIEWS_SCHEMA = "mvpdata.views"
VIEWS_SCHEMA_VERSION = 1
DEMOS_SCHEMA = "mvpdata.demos"
DEMOS_SCHEMA_VERSION = 1
#: Format name and version of the encoder checkpoint train mae writes (encoder.pt).
ENCODER_FORMAT = "mvpdata.encoder"
ENCODER_FORMAT_VERSION = 2  # 2: RVT's network (models/rvt.py); 1 was the earlier RVT-like encoder
#: Format name and version of the policy checkpoint train policy writes (policy.pt).
POLICY_FORMAT = "mvpdata.policy"
POLICY_FORMAT_VERSION = 2  # 2: RVT's network

#: Point-cloud store arrays (see docs/points.md).
POINTS_ARRAYS = {
    "xyz": "float32 (P, 3): concatenated world points in metres",
    "rgb": "uint8 (P, 3): sRGB colours",
    "normals": "float32 (P, 3): unit surface normals in the world frame",
    "offsets": "int64 (M, 2): [start, stop) of object i in the point arrays",
    "uids": "str (M,): object ids",
    "status": "uint8 (M,): 1 ok, 0 failed (the manifest holds the reason)",
}
MANIFEST_NAME = "manifest.json"
#: a manifest's per-item records and input files, by column, beside it (mvpdata.core.records)
RECORD_FILES = {"items": "items.parquet", "inputs": "inputs.parquet"}
#: Folder inside a store where finished work units are recorded (the resume ledger).
LEDGER_DIR = "_ledger"


# --------------------------------------------------------------------------- seeds
def key_digest(*parts) -> bytes:
    """The one rule that turns keys into draws: sha256 of the JSON list of parts (numbers and
    strings as JSON writes them). Every seed of the project derives from it (core.seeds.seed_for,
    core.seeds.item_rng, sim.episode.episode_seed), so the same keys give the same draws in any
    worker, order or machine."""
    return hashlib.sha256(json.dumps(list(parts)).encode()).digest()
