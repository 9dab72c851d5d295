"""The demonstrations store: per-frame state concatenated over episodes, cameras at chosen frames,
keyframes with their actions, per-episode metadata and data statistics.

Layout (zarr v3 group, see docs/demos.md), for E episodes, F frames, C camera frames, K keyframes:
  joints (F, 9) f32, velocities (F, 9) f32, gripper_pos (F, 3) f32, gripper_quat (F, 4) f32 xyzw,
  gripper_open (F,) u8, ignore_collisions (F,) u8      per frame;  episode_ends (E,) i64 (cumulative)
  cam_frame (C,) i64 (global frame index), rgb (C, 4, H, W, 3) u8, depth (C, 4, H, W) f32 metres,
  intrinsics (C, 4, 3, 3) f32, extrinsics (C, 4, 4, 4) f32 camera-to-world (OpenCV axes);
  cam_ends (E,) i64
  keyframe (K,) i64 (global frame index), action (K, 9) f32: gripper position, quaternion xyzw,
  gripper open, ignore collisions (from the frame before the keyframe); keyframe_ends (E,) i64
  episodes (E,) str: JSON per episode (task, variation, seed, instruction, success, retries, ...)
Attributes hold the camera names and per-field statistics (mean, std, min, max).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from mvpdata import contract
from mvpdata.store.common import ConcatStores, check_schema, expand_stores, open_group_read, read_error, read_strings

FRAME_FIELDS = ("joints", "velocities", "gripper_pos", "gripper_quat", "gripper_open", "ignore_collisions")
CAMERA_FIELDS = ("rgb", "depth", "intrinsics", "extrinsics")
#: Proprioception of RVT/PerAct: gripper open, the two finger joints clipped to [0, 0.04], time.
PROPRIO_DIM = 4
MAX_KEYFRAMES = 25


def proprio(gripper_open: float, fingers: np.ndarray, step: int) -> np.ndarray:
    """[open, finger 1, finger 2, time] with time = (1 - step / 25) * 2 - 1."""
    f = np.clip(np.asarray(fingers, np.float32), 0.0, 0.04)
    return np.array([float(gripper_open), f[0], f[1], (1.0 - step / MAX_KEYFRAMES) * 2.0 - 1.0], np.float32)


def keyframe_actions(frames: dict, kf: np.ndarray) -> np.ndarray:
    """(K, 9) actions of the keyframes of one episode."""
    if len(kf) == 0:
        return np.zeros((0, 9), np.float32)
    prev = np.maximum(kf - 1, 0)
    return np.concatenate([frames["gripper_pos"][kf], frames["gripper_quat"][kf],
                           frames["gripper_open"][kf, None].astype(np.float32),
                           frames["ignore_collisions"][prev, None].astype(np.float32)], axis=1).astype(np.float32)


def statistics(arrays: dict[str, np.ndarray]) -> dict:
    out = {}
    for name, a in arrays.items():
        a = np.asarray(a, np.float64).reshape(len(a), -1)
        if len(a):
            out[name] = {"mean": a.mean(0).tolist(), "std": a.std(0).tolist(), "min": a.min(0).tolist(), "max": a.max(0).tolist()}
    return out


class DemosDataset(torch.utils.data.Dataset):
    """Training samples of a demos store: each camera frame paired with the next keyframe's action.

    Item: dict with rgb (4, H, W, 3) uint8, depth (4, H, W) float32 m, points (4, H, W, 3) float32
    world metres, intrinsics, extrinsics, proprio (4,), action (9,), instruction, task, episode.
    Frames after an episode's last keyframe are not samples; only successful episodes are used."""

    def __init__(self, path: str | Path):
        import zarr

        self.path = Path(path)
        root = open_group_read(self.path, "demos store")
        check_schema(root, self.path, contract.DEMOS_SCHEMA, contract.DEMOS_SCHEMA_VERSION)
        if not root.attrs.get("complete"):
            raise ValueError(f"{self.path}: the collection is not finished (rerun the same command to resume it)")
        self.attrs = dict(root.attrs)
        self.episodes = [json.loads(s) for s in read_strings(root["episodes"])]
        ep_ends = root["episode_ends"][:]
        cam_ends = root["cam_ends"][:]
        kf_ends = root["keyframe_ends"][:]
        cam_frame = root["cam_frame"][:]
        kf = root["keyframe"][:]
        self._action = root["action"][:]
        self._open = root["gripper_open"][:]
        self._joints = root["joints"][:]
        self._samples = []  # (camera row, keyframe row, step, episode)
        for e, meta in enumerate(self.episodes):
            if not meta.get("success"):
                continue
            c0, c1 = (cam_ends[e - 1] if e else 0), cam_ends[e]
            k0, k1 = (kf_ends[e - 1] if e else 0), kf_ends[e]
            ks = kf[k0:k1]
            for c in range(c0, c1):
                nxt = np.searchsorted(ks, cam_frame[c], side="right")
                if nxt < len(ks):
                    self._samples.append((c, k0 + nxt, int(nxt), e))
        self._cam_frame = cam_frame
        self._root = None
        del ep_ends

    def __len__(self) -> int:
        return len(self._samples)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_root"] = None
        return state

    def __getitem__(self, i: int) -> dict:
        import zarr

        from mvpdata.geometry import unproject

        if self._root is None:
            self._root = zarr.open_group(str(self.path), mode="r")
        c, k, step, e = self._samples[i]
        try:
            return self._read(c, k, step, e, unproject)
        except Exception as exc:
            raise read_error(self.path, f"sample {i} (episode {e})", exc) from None

    def _read(self, c: int, k: int, step: int, e: int, unproject) -> dict:
        r = self._root
        depth = r["depth"][c]
        intr, extr = r["intrinsics"][c], r["extrinsics"][c]
        points = np.stack([unproject(depth[v], intr[v], extr[v]) for v in range(depth.shape[0])])
        f = int(self._cam_frame[c])
        meta = self.episodes[e]
        return {"rgb": torch.from_numpy(r["rgb"][c]), "depth": torch.from_numpy(depth), "points": torch.from_numpy(points),
                "intrinsics": torch.from_numpy(intr), "extrinsics": torch.from_numpy(extr),
                "proprio": torch.from_numpy(proprio(self._open[f], self._joints[f, 7:9], step)),
                "action": torch.from_numpy(self._action[k]), "instruction": meta["instruction"], "task": meta["task"],
                "episode": e}


class ManyDemos(ConcatStores, torch.utils.data.Dataset):
    """Several demos stores (e.g. collected in shards) as one DemosDataset: episodes concatenated
    in store order (an item's "episode" counts across the stores)."""

    def __init__(self, paths: list[Path]):
        parts = [DemosDataset(p) for p in paths]
        super().__init__(parts, paths, same=("image_size",))
        self.episodes = [e for p in parts for e in p.episodes]
        self._ep_offset = []
        n = 0
        for p in parts:
            self._ep_offset.append(n)
            n += len(p.episodes)

    def __getitem__(self, i: int) -> dict:
        k, j = self._locate(int(i))
        item = self.parts[k][j]
        item["episode"] += self._ep_offset[k]
        return item


def open_demos(path):
    """Open a demos store written by collect-demos as a torch Dataset of training samples; a list
    of stores or a glob pattern opens them as one (ManyDemos), in order."""
    paths = expand_stores(path, "demos store")
    if len(paths) == 1:
        return DemosDataset(paths[0])
    return ManyDemos(paths)
