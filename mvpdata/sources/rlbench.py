"""RLBench (and COLOSSEUM, PerAct's, RVT's) demonstrations on disk: where the episodes are, and
each one's arrays in mvpdata's demos layout (mvpdata.store.demos), without RLBench installed.

Facts followed (stepjam/RLBench: rlbench/backend/const.py, rlbench/backend/utils.py,
rlbench/utils.py get_stored_demos, rlbench/dataset_generator.py; PyRep's
VisionSensor.pointcloud_from_depth_and_camera_params):
- Layouts: `<task>/variation<N>/episodes/episode<K>/` with `<task>/variation<N>/
  variation_descriptions.pkl` (RLBench's generator), and `<task>/all_variations/episodes/
  episode<K>/` with `variation_descriptions.pkl` and `variation_number.pkl` in each episode
  (PerAct's fork, used by PerAct's, RVT's and COLOSSEUM's data).
- Per episode: `low_dim_obs.pkl`, a pickled rlbench.demo.Demo (`_observations`: a list of
  rlbench.backend.observation.Observation with every image set to None), and for every frame i
  `<camera>_rgb/<i>.png` and `<camera>_depth/<i>.png`.
- Depth PNGs: the depth normalised between the camera's near and far planes, times 2^24 - 1,
  rounded, packed into 24-bit RGB with R the high byte; metres = near + d * (far - near).
- Cameras (each Observation's misc): `<camera>_camera_extrinsics` (4, 4) camera-to-world,
  `<camera>_camera_intrinsics` (3, 3) with CoppeliaSim's negative focal lengths, `_near`, `_far`.
  PyRep unprojects pixel (u, v) (integer column, row) at depth z as K^-1 [u z, v z, z] in the
  camera frame; mvpdata's unprojection (mvpdata.ops.geometry.unproject: pixel centres u + 0.5, x right,
  y down, positive focal lengths) gives the same world points with the conversion in
  `camera_to_mvpdata`.

The pickles are read by a restricted unpickler: RLBench's Demo and Observation become plain
records and numpy's array reconstruction is allowed; every other global is refused with an error
naming it, so a crafted pickle runs nothing.
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
import pickle
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpdata.contract import RLBENCH_CAMERAS  # noqa: F401  (rlbench/backend/const.py's names, read from here too)

#: rlbench/backend/const.py DEPTH_SCALE.
DEPTH_SCALE = 2 ** 24 - 1
LOW_DIM_PICKLE = "low_dim_obs.pkl"
VARIATION_DESCRIPTIONS = "variation_descriptions.pkl"
VARIATION_NUMBER = "variation_number.pkl"
ALL_VARIATIONS = "all_variations"


class RLBenchError(ValueError):
    """An episode that cannot be read: the message names the file and the reason."""


# --- the restricted unpickler -------------------------------------------------------------------

class Record:
    """An RLBench object read from a pickle: its attributes, nothing of its code."""

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2:  # (dict, slots dict)
            state = {**(state[0] or {}), **(state[1] or {})}
        if not isinstance(state, dict):
            raise pickle.UnpicklingError(f"{type(self).__name__}: unexpected state of type {type(state).__name__}")
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(sorted(self.__dict__))})"


class Demo(Record):
    """rlbench.demo.Demo: `_observations`, `random_seed`, `num_reset_attempts`."""


class Observation(Record):
    """rlbench.backend.observation.Observation: the low-dimensional fields and misc."""


def _array_reconstruct(subtype, shape, dtype, *, limit: int):
    if subtype is not np.ndarray:
        raise pickle.UnpicklingError(f"numpy _reconstruct of {subtype!r} refused (only numpy.ndarray)")
    try:
        n = int(np.prod([int(x) for x in (shape if isinstance(shape, (tuple, list)) else (shape,))], dtype=object))
        nbytes = n * np.dtype(dtype).itemsize
    except (TypeError, ValueError, OverflowError) as exc:
        raise pickle.UnpicklingError(f"numpy _reconstruct with shape {shape!r}: {exc}") from None
    # numpy pickles an array as an empty one (shape (0,)) whose state then brings the data, so an
    # honest file never asks for more than it holds: a larger request is a crafted allocation
    if nbytes > limit:
        raise pickle.UnpicklingError(f"numpy _reconstruct asks for a {shape!r} {np.dtype(dtype)} array "
                                     f"({nbytes:,} bytes), more than the {limit:,}-byte file holds")
    return np.ndarray.__new__(np.ndarray, shape, dtype)


def _frombuffer(buf, dtype, shape, order):
    if np.dtype(dtype).hasobject:
        raise pickle.UnpicklingError("numpy _frombuffer of an object array refused")
    return np.frombuffer(buf, dtype=dtype).reshape(shape, order=order).copy()


def _scalar(dtype, data=None):
    dtype = np.dtype(dtype)
    if dtype.hasobject:
        raise pickle.UnpicklingError("numpy scalar of object dtype refused")
    return np.frombuffer(data, dtype=dtype, count=1)[0]


def _reconstructor(cls, base, state):  # copyreg._reconstructor (pickle protocols 0 and 1)
    if cls not in (Demo, Observation) or base is not object or state is not None:
        raise pickle.UnpicklingError(f"copyreg._reconstructor of {cls!r} refused")
    return cls.__new__(cls)


_ALLOWED = {
    ("rlbench.demo", "Demo"): Demo,
    ("rlbench.backend.observation", "Observation"): Observation,
    ("copyreg", "_reconstructor"): _reconstructor,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}
for _mod in ("numpy.core", "numpy._core"):
    _ALLOWED[(f"{_mod}.multiarray", "_reconstruct")] = _array_reconstruct
    _ALLOWED[(f"{_mod}.multiarray", "scalar")] = _scalar
    _ALLOWED[(f"{_mod}.numeric", "_frombuffer")] = _frombuffer
_ALLOWED[("builtins", "object")] = object


class _Unpickler(pickle.Unpickler):
    def __init__(self, data: bytes):
        super().__init__(io.BytesIO(data))
        self.limit = len(data)

    def find_class(self, module: str, name: str):
        try:
            found = _ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"refused to load {module}.{name}: an RLBench pickle holds only "
                                         "Demo, Observation and numpy arrays") from None
        if found is _array_reconstruct:
            return functools.partial(_array_reconstruct, limit=self.limit)
        return found


def load_pickle(path: str | Path):
    """The object in an RLBench pickle, Demo and Observation as Records; raises RLBenchError naming
    the file (a refused global, a truncated or unreadable file, an array larger than the file)."""
    path = Path(path)
    try:
        data = path.read_bytes()
        return _Unpickler(data).load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError, TypeError, ValueError,
            OSError, OverflowError, MemoryError, RecursionError) as exc:
        raise RLBenchError(f"{path}: cannot read this pickle: {type(exc).__name__}: {exc}") from None


# --- layouts --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EpisodeRef:
    """One episode folder: task, variation (None when the episode's variation_number.pkl holds
    it), episode number, the folder and the descriptions pickle."""

    task: str
    variation: int | None
    index: int
    path: Path
    descriptions: Path

    @property
    def uid(self) -> str:
        var = "all_variations" if self.variation is None else f"variation{self.variation}"
        return f"{self.task}/{var}/episode{self.index}"


def printable(path: Path | str) -> str:
    """A path as text that any file, terminal or JSON takes (bytes that are not UTF-8 shown as \\xNN)."""
    return os.fsencode(str(path)).decode("utf-8", "backslashreplace")


def _utf8(name: str) -> bool:
    try:
        name.encode("utf-8")
        return True
    except UnicodeEncodeError:  # os.listdir's surrogate escapes of bytes that are not UTF-8
        return False


def outside(path: Path, root: Path) -> bool:
    """Whether path, its links followed, lies outside root (its links followed too)."""
    try:
        Path(path).resolve().relative_to(Path(root).resolve())
        return False
    except ValueError:
        return True


def _numbered(folder: Path, prefix: str, skipped: list) -> list[tuple[int, Path]]:
    """The folders <prefix><N> in folder by N. Where two spell one number (episode1, episode01),
    the one RLBench's loader reads (`prefix%d`, rlbench/utils.py get_stored_demos) is kept and the
    others are left out (skipped: (path, reason))."""
    found: dict[int, list[Path]] = {}
    for p in folder.iterdir() if folder.is_dir() else ():
        m = re.fullmatch(re.escape(prefix) + r"(\d+)", p.name)
        if m and p.is_dir():
            found.setdefault(int(m.group(1)), []).append(p)
    out = []
    for n, paths in sorted(found.items()):
        if len(paths) > 1:
            keep = next((p for p in paths if p.name == f"{prefix}{n}"), None)
            for p in sorted(paths):
                if p is not keep:
                    skipped.append((p, f"{printable(p)}: spells {prefix} number {n} as "
                                       + ", ".join(printable(q.name) for q in sorted(paths))
                                       + f" do; RLBench reads {prefix}{n}"
                                       + ("" if keep else ", which is not there: none of them is imported")))
            if keep is None:
                continue
            paths = [keep]
        out.append((n, paths[0]))
    return out


def find_episodes(root: str | Path, tasks: list[str] | None = None) -> list[EpisodeRef]:
    """Every episode under root (a folder of task folders), both layouts, sorted by task,
    variation and episode number. tasks: only these (each must exist)."""
    return scan_episodes(root, tasks)[0]


def scan_episodes(root: str | Path, tasks: list[str] | None = None) -> tuple[list[EpisodeRef], list[tuple[Path, str]]]:
    """(episodes, skipped) under root: find_episodes' episodes, and the folders left out with
    their reasons (a name that is not UTF-8, a second spelling of one episode number)."""
    root = Path(root)
    if not root.is_dir():
        raise RLBenchError(f"{root}: not a folder")
    skipped: list[tuple[Path, str]] = []
    task_dirs = []
    for p in sorted(root.iterdir()):
        if not p.is_dir() or p.name.startswith((".", "_")):
            continue
        if not _utf8(p.name):
            skipped.append((p, f"{printable(p)}: a task folder whose name is not UTF-8 (RLBench's task names are "
                               "ASCII): left out"))
            continue
        task_dirs.append(p)
    if tasks:
        names = {p.name for p in task_dirs}
        missing = [t for t in tasks if t not in names]
        if missing:
            raise RLBenchError(f"{root}: no task folder {', '.join(missing)} (found: {', '.join(sorted(names)) or 'none'})")
        task_dirs = [p for p in task_dirs if p.name in tasks]
    refs: list[EpisodeRef] = []
    for tdir in task_dirs:
        for var, vdir in _numbered(tdir, "variation", skipped):
            for k, edir in _numbered(vdir / "episodes", "episode", skipped):
                refs.append(EpisodeRef(tdir.name, var, k, edir, vdir / VARIATION_DESCRIPTIONS))
        for k, edir in _numbered(tdir / ALL_VARIATIONS / "episodes", "episode", skipped):
            refs.append(EpisodeRef(tdir.name, None, k, edir, edir / VARIATION_DESCRIPTIONS))
    if not refs:
        raise RLBenchError(f"{root}: no episodes (expected <task>/variation<N>/episodes/episode<K>/ or "
                           f"<task>/all_variations/episodes/episode<K>/)"
                           + (f"; left out: {skipped[0][1]}" if skipped else ""))
    return refs, skipped


# --- cameras and depth ----------------------------------------------------------------------------

def decode_depth(png_rgb: np.ndarray, near: float, far: float) -> np.ndarray:
    """(H, W) float32 metres of an RLBench depth PNG's (H, W, 3) uint8 pixels."""
    a = np.asarray(png_rgb)
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"a depth PNG must be RGB, got shape {a.shape}")
    d = (a[..., 0].astype(np.int64) << 16) | (a[..., 1].astype(np.int64) << 8) | a[..., 2].astype(np.int64)
    return (near + (d / DEPTH_SCALE) * (far - near)).astype(np.float32)


def encode_depth(metres: np.ndarray, near: float, far: float) -> np.ndarray:
    """The inverse of decode_depth, as RLBench's generator writes it (for fixtures and tests)."""
    d = np.clip((np.asarray(metres, np.float64) - near) / (far - near), 0, 1)
    i = np.round(d * DEPTH_SCALE).astype(np.int64)
    return np.stack([(i >> 16) & 255, (i >> 8) & 255, i & 255], axis=-1).astype(np.uint8)


def camera_to_mvpdata(intrinsics: np.ndarray, extrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RLBench's (3, 3) intrinsics and (4, 4) camera-to-world extrinsics -> mvpdata's (positive
    focal lengths, principal point at pixel-centre coordinates, x right / y down / z forward),
    so that mvpdata.ops.geometry.unproject gives PyRep's world points."""
    k = np.asarray(intrinsics, np.float64)
    e = np.asarray(extrinsics, np.float64)
    sx, sy = np.sign(k[0, 0]) or 1.0, np.sign(k[1, 1]) or 1.0
    k2 = np.array([[abs(k[0, 0]), 0.0, k[0, 2] + 0.5], [0.0, abs(k[1, 1]), k[1, 2] + 0.5], [0.0, 0.0, 1.0]])
    pose = e.copy()
    pose[:3, :3] = e[:3, :3] @ np.diag([sx, sy, 1.0])
    return k2.astype(np.float32), pose.astype(np.float32)


# --- one episode ----------------------------------------------------------------------------------

def _field(obs, name: str, i: int, path: Path, shape=None, default=None):
    v = getattr(obs, name, default)
    if v is None:
        raise RLBenchError(f"{path}: observation {i} has no {name}")
    try:
        a = np.asarray(v, np.float64)
    except (ValueError, TypeError, OverflowError) as exc:
        raise RLBenchError(f"{path}: observation {i}: {name} is not numbers ({type(v).__name__}: {exc})") from None
    if shape is not None and a.shape != shape:
        raise RLBenchError(f"{path}: observation {i}: {name} has shape {a.shape}, expected {shape}")
    if not np.isfinite(a).all():
        raise RLBenchError(f"{path}: observation {i}: {name} holds NaN or infinity")
    return a


def _flag(obs, name: str, i: int, path: Path, default=None) -> bool:
    """A per-observation 0/1 field (gripper_open, ignore_collisions): a number, not an array."""
    v = getattr(obs, name, default)
    if v is None:
        raise RLBenchError(f"{path}: observation {i} has no {name}")
    a = np.asarray(v) if not isinstance(v, (str, bytes)) else None
    if a is None or a.ndim != 0 or a.dtype.kind not in "biuf" or not np.isfinite(a):
        raise RLBenchError(f"{path}: observation {i}: {name} must be one number, not {type(v).__name__} {v!r:.40}")
    return bool(float(a) > 0.5)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _camera_parameters(misc: dict, cam: str, low: Path, f: int) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(intrinsics (3, 3), extrinsics (4, 4), near, far in metres) of camera cam at observation f,
    as RLBench's misc dict holds them; RLBenchError where they are missing or cannot be a camera."""
    try:
        k = np.asarray(misc[f"{cam}_camera_intrinsics"], np.float64).reshape(3, 3)
        e = np.asarray(misc[f"{cam}_camera_extrinsics"], np.float64).reshape(4, 4)
        near, far = float(misc[f"{cam}_camera_near"]), float(misc[f"{cam}_camera_far"])
    except (KeyError, ValueError, TypeError) as exc:
        raise RLBenchError(f"{low}: observation {f}: camera {cam}'s parameters unreadable ({exc})") from None
    if not (np.isfinite(k).all() and np.isfinite(e).all() and np.isfinite([near, far]).all()):
        raise RLBenchError(f"{low}: observation {f}: camera {cam}'s parameters hold NaN or infinity")
    if not 0 <= near < far:
        raise RLBenchError(f"{low}: observation {f}: camera {cam}'s near {near} and far {far} planes: "
                           "need 0 <= near < far")
    if k[0, 0] == 0 or k[1, 1] == 0 or abs(np.linalg.det(e[:3, :3])) < 1e-6:
        raise RLBenchError(f"{low}: observation {f}: camera {cam}'s intrinsics have a zero focal length or "
                           "its extrinsics a singular rotation")
    return k, e, near, far


def _robot_frames(obs: list, low: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """The robot's state at every observation as the demos store keeps it (joints and fingers,
    velocities, gripper pose and opening, ignore_collisions), with the opening and the joint
    velocities the keyframes are found from."""
    t = len(obs)
    jp = np.stack([_field(o, "joint_positions", i, low, (7,)) for i, o in enumerate(obs)])
    jv = np.stack([_field(o, "joint_velocities", i, low, (7,)) for i, o in enumerate(obs)])
    fingers = np.stack([_field(o, "gripper_joint_positions", i, low, (2,)) for i, o in enumerate(obs)])
    pose = np.stack([_field(o, "gripper_pose", i, low, (7,)) for i, o in enumerate(obs)])
    grip = np.array([_flag(o, "gripper_open", i, low) for i, o in enumerate(obs)])
    # PerAct's fork records ignore_collisions per observation; RLBench's own Observation has none (then 0)
    ignore = np.array([_flag(o, "ignore_collisions", i, low, default=0) for i, o in enumerate(obs)])
    frames = {"joints": np.concatenate([jp, fingers], 1).astype(np.float32),
              "velocities": np.concatenate([jv, np.zeros((t, 2))], 1).astype(np.float32),
              "gripper_pos": pose[:, :3].astype(np.float32), "gripper_quat": pose[:, 3:7].astype(np.float32),
              "gripper_open": grip.astype(np.uint8), "ignore_collisions": ignore.astype(np.uint8)}
    return frames, grip, jv


def _read_png(p: Path, t: int) -> np.ndarray:
    """An episode's PNG as RGB (h, w, 3) uint8; RLBenchError where it is missing or damaged."""
    from PIL import Image

    if not p.is_file():
        raise RLBenchError(f"{p}: missing (the episode has {t} observations)")
    try:
        with Image.open(p) as im:
            return np.asarray(im.convert("RGB"))
    except Exception as exc:  # PIL raises many kinds on a damaged file
        raise RLBenchError(f"{p}: unreadable PNG ({exc})") from None


def _files_digest(files: list[Path], root: Path) -> str:
    """sha256 over every file an episode was read from: its path under the data set and its sha256."""
    digest = hashlib.sha256()
    for p in files:
        digest.update(f"{p.relative_to(root)} {_sha256(p)}\n".encode())
    return digest.hexdigest()


def _instruction(descriptions: list[str], seed: int, uid: str) -> str:
    """The one of an episode's instructions the store keeps, drawn from (seed, uid). This draw
    predates contract.key_digest and keeps its own key ("seed/uid"), so imported stores keep
    their bytes."""
    rng = np.random.default_rng(int.from_bytes(hashlib.sha256(f"{seed}/{uid}".encode()).digest()[:8], "little"))
    return descriptions[int(rng.integers(len(descriptions)))]


def read_episode(ref: EpisodeRef, *, cameras: tuple[str, ...], camera_every: int = 1, seed: int = 0,
                 follow_symlinks: bool = False) -> tuple[dict, dict]:
    """(arrays, meta) of one episode in the demos store's staging layout
    (mvpdata.store.demos.write_demos). Raises RLBenchError naming the file and the reason.

    Every file read must lie under the data set's root (<root>/<task>/<variation>/episodes/
    episode<K>) once links are followed, unless follow_symlinks: a link planted in a data set
    cannot bring a file from elsewhere into a store."""

    from mvpdata.ops.keyframes import keyframes

    root = ref.path.parents[3]  # <root>/<task>/<variation folder>/episodes/episode<K>
    real_root = root.resolve()  # once: check() runs for every PNG of the episode

    def check(p: Path) -> Path:
        if not follow_symlinks and outside(p, real_root):
            raise RLBenchError(f"{printable(p)}: a link to {printable(Path(p).resolve())}, outside the data set "
                               f"{printable(root)}: left out (pass --follow-symlinks if the data set is linked "
                               "on purpose)")
        return p

    check(ref.path)
    low = ref.path / LOW_DIM_PICKLE
    if not low.is_file():
        raise RLBenchError(f"{low}: missing")
    check(low)
    demo = load_pickle(low)
    obs = getattr(demo, "_observations", None) if isinstance(demo, Demo) else None
    if not isinstance(obs, list) or not obs or not all(isinstance(o, Observation) for o in obs):
        raise RLBenchError(f"{low}: not an RLBench Demo of Observations")
    if not ref.descriptions.is_file():
        raise RLBenchError(f"{ref.descriptions}: missing")
    check(ref.descriptions)
    descriptions = load_pickle(ref.descriptions)
    if not isinstance(descriptions, (list, tuple)) or not descriptions or not all(isinstance(d, str) for d in descriptions):
        raise RLBenchError(f"{ref.descriptions}: expected a list of instruction strings")
    variation = ref.variation
    if variation is None:
        vfile = ref.path / VARIATION_NUMBER
        if not vfile.is_file():
            raise RLBenchError(f"{vfile}: missing (the all_variations layout keeps each episode's variation there)")
        v = load_pickle(check(vfile))
        if not isinstance(v, (int, np.integer)):
            raise RLBenchError(f"{vfile}: expected an integer, got {type(v).__name__}")
        variation = int(v)
    t = len(obs)
    frames, grip, jv = _robot_frames(obs, low)
    kf = np.asarray(keyframes(grip, jv), np.int64)
    if len(kf) == 0:
        raise RLBenchError(f"{low}: {t} observation(s) and no keyframe (the gripper never changes and the arm never "
                           "stops): not a demonstration a policy can learn from")
    chosen = np.array(sorted(set(range(0, t, camera_every)) | set(kf.tolist())), np.int64)

    files = [low, ref.descriptions] + ([ref.path / VARIATION_NUMBER] if ref.variation is None else [])
    rgbs, depths, intrs, extrs = [], [], [], []
    size = None
    for f in chosen:
        misc = getattr(obs[f], "misc", None)
        if not isinstance(misc, dict):
            raise RLBenchError(f"{low}: observation {f} has no misc (the cameras' parameters)")
        row_rgb, row_depth, row_k, row_e = [], [], [], []
        for cam in cameras:
            k, e, near, far = _camera_parameters(misc, cam, low, f)
            imgs = []
            for kind in ("rgb", "depth"):
                p = ref.path / f"{cam}_{kind}" / f"{f}.png"
                a = _read_png(check(p) if p.is_file() else p, t)
                if size is None:
                    size = a.shape[:2]
                if a.shape[:2] != size or size[0] != size[1]:
                    raise RLBenchError(f"{p}: image of {a.shape[1]} x {a.shape[0]} px; this episode's first is "
                                       f"{size[1]} x {size[0]} (mvpdata keeps square images of one size)")
                imgs.append(a)
                files.append(p)
            row_rgb.append(imgs[0])
            row_depth.append(decode_depth(imgs[1], near, far))
            k2, e2 = camera_to_mvpdata(k, e)
            row_k.append(k2)
            row_e.append(e2)
        rgbs.append(np.stack(row_rgb))
        depths.append(np.stack(row_depth))
        intrs.append(np.stack(row_k))
        extrs.append(np.stack(row_e))
    from mvpdata.store.demos import keyframe_actions

    arrays = {**{f"frame_{k}": v for k, v in frames.items()},
              "cam_rgb": np.stack(rgbs).astype(np.uint8), "cam_depth": np.stack(depths).astype(np.float32),
              "cam_intrinsics": np.stack(intrs), "cam_extrinsics": np.stack(extrs),
              "cam_frame": chosen, "keyframe": kf, "action": keyframe_actions(frames, kf)}
    instruction = _instruction(descriptions, seed, ref.uid)
    meta = {"task": ref.task, "variation": variation, "index": ref.index, "seed": None, "origin": "rlbench",
            "source": str(ref.path), "instruction": instruction, "success": True, "retries": 0,
            "split": None, "perturbation": None, "n_frames": t, "n_camera_frames": int(len(chosen)),
            "n_keyframes": int(len(kf)), "image_size": int(size[0]) if size else None,
            "files": {"count": len(files), "sha256": _files_digest(files, root),
                      "low_dim_obs.pkl": _sha256(low), "variation_descriptions.pkl": _sha256(ref.descriptions)}}
    return arrays, meta
