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
from mvpdata.core.location import location
from mvpdata.store.common import ConcatStores, check_schema, expand_stores, open_group_read, read_error, read_strings

FRAME_FIELDS = ("joints", "velocities", "gripper_pos", "gripper_quat", "gripper_open", "ignore_collisions")
CAMERA_FIELDS = ("rgb", "depth", "intrinsics", "extrinsics")
PROPRIO_DIM, MAX_KEYFRAMES = contract.PROPRIO_DIM, contract.MAX_KEYFRAMES  # names readers used before


def time_input(step: int) -> float:
    """The proprioception's time at keyframe index step: (1 - step / 25) * 2 - 1 (1 at the first)."""
    return (1.0 - step / MAX_KEYFRAMES) * 2.0 - 1.0


def proprio(gripper_open: float, fingers: np.ndarray, step: int) -> np.ndarray:
    """[open, finger 1, finger 2, time] (contract.PROPRIO_DIM), fingers clipped to [0, 0.04] m."""
    f = np.clip(np.asarray(fingers, np.float32), 0.0, 0.04)
    return np.array([float(gripper_open), f[0], f[1], time_input(step)], np.float32)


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


def write_demos(root, staged: list, metas: list[dict], *, cameras: list[str], image_size: int) -> tuple[dict, dict]:
    """Write episodes into an open, empty demos group (the layout above), in the given order.

    staged: per episode a mapping of arrays: frame_<field> (T, ...) for FRAME_FIELDS, cam_<field>
    (C, n_cameras, ...) for CAMERA_FIELDS, cam_frame (C,) and keyframe (K,) frame indices within the
    episode, action (K, 9); metas: per episode its JSON record. Each array is written in whole
    chunks/shards, its content hash taken from the rows in memory. Returns (the manifest's output
    records, totals {"frames", "camera_frames", "keyframes"})."""
    from mvpdata.core.manifest import array_hash, block_digest, combine_digests, output_record
    from mvpdata.store.common import create_array, write_strings

    if not staged:
        raise ValueError("no episodes to write")
    totals = {"frame": sum(len(z["frame_joints"]) for z in staged), "cam": sum(len(z["cam_frame"]) for z in staged),
              "kf": sum(len(z["keyframe"]) for z in staged)}
    specs = {f"{k}": ("frame", z_key, 4096) for k, z_key in ((k, f"frame_{k}") for k in FRAME_FIELDS)}
    specs.update({k: ("cam", f"cam_{k}", 1) for k in CAMERA_FIELDS})
    specs.update({"cam_frame": ("cam", "cam_frame", 4096), "keyframe": ("kf", "keyframe", 4096), "action": ("kf", "action", 4096)})
    arrays = {}
    for name, (kind, key, chunk) in specs.items():
        sample = staged[0][key]
        shape = (totals[kind], *sample.shape[1:])
        shards = (16, *sample.shape[1:]) if chunk == 1 else None
        arrays[name] = create_array(root, name, shape=shape, dtype=sample.dtype, chunks=(chunk, *sample.shape[1:]),
                                    shards=shards, level=3, cname="zstd")
    # write in episode order, each array in whole chunks/shards: buffer rows until a block is full
    offsets = {"frame": 0, "cam": 0, "kf": 0}
    ends = {"frame": [], "cam": [], "kf": []}
    pending = {name: [] for name in specs}
    written = {name: 0 for name in specs}
    digests = {name: [] for name in specs}  # the content hash's blocks, taken while the rows are here

    def block_of(name: str) -> int:
        return arrays[name].shards[0] if arrays[name].shards else arrays[name].chunks[0]

    def flush(name: str, final: bool = False) -> None:
        block = block_of(name)
        rows = np.concatenate(pending[name]) if pending[name] else None
        if rows is None:
            return
        n_out = len(rows) if final else (len(rows) // block) * block
        if n_out:
            arrays[name][written[name]:written[name] + n_out] = rows[:n_out]
            written[name] += n_out
            digests[name] += [block_digest(rows[i:i + block]) for i in range(0, n_out, block)]
        pending[name] = [rows[n_out:]] if n_out < len(rows) else []

    for z in staged:
        n = {"frame": len(z["frame_joints"]), "cam": len(z["cam_frame"]), "kf": len(z["keyframe"])}
        for name, (kind, key, _) in specs.items():
            val = z[key]
            if name in ("cam_frame", "keyframe"):
                val = val + offsets["frame"]  # global frame indices
            if n[kind]:
                pending[name].append(val)
                flush(name)
        for kind in offsets:
            offsets[kind] += n[kind]
            ends[kind].append(offsets[kind])
    for name in specs:
        flush(name, final=True)
    for name, kind in (("episode_ends", "frame"), ("cam_ends", "cam"), ("keyframe_ends", "kf")):
        e = np.asarray(ends[kind], np.int64)
        create_array(root, name, shape=e.shape, dtype=np.int64, chunks=(max(1, len(e)),))[:] = e
    write_strings(root, "episodes", [json.dumps(m, sort_keys=True) for m in metas])
    stats = statistics({k: np.concatenate([z[f"frame_{k}"] for z in staged]) for k in ("joints", "gripper_pos", "gripper_quat")}
                       | {"action": np.concatenate([z["action"] for z in staged])})
    root.attrs.update({"schema": contract.DEMOS_SCHEMA, "schema_version": contract.DEMOS_SCHEMA_VERSION,
                       "cameras": list(cameras), "image_size": int(image_size), "stats": stats, "complete": True})
    outputs = {}
    for name in specs:
        outputs[name] = output_record(root[name], combine_digests(digests[name] or [block_digest(arrays[name][:0])]),
                                      block_of(name))
    for name in ["episode_ends", "cam_ends", "keyframe_ends", "episodes"]:
        arr = root[name]
        outputs[name] = output_record(arr, array_hash(arr, max(1, arr.shape[0])), max(1, arr.shape[0]))
    return outputs, {"frames": totals["frame"], "camera_frames": totals["cam"], "keyframes": totals["kf"]}


class DemosDataset(torch.utils.data.Dataset):
    """Training samples of a demos store: each camera frame paired with the next keyframe's action.

    Item: dict with rgb (4, H, W, 3) uint8, depth (4, H, W) float32 m, points (4, H, W, 3) float32
    world metres, intrinsics, extrinsics, proprio (4,), action (9,), instruction, task, episode.
    Frames after an episode's last keyframe are not samples; only successful episodes are used."""

    def __init__(self, path: str | Path):

        self.path = location(path)
        root = open_group_read(self.path, "demos store")
        check_schema(root, self.path, contract.DEMOS_SCHEMA, contract.DEMOS_SCHEMA_VERSION)
        if not root.attrs.get("complete"):
            raise ValueError(f"{self.path}: the collection is not finished (rerun the same command to resume it)")
        self.attrs = dict(root.attrs)
        self.episodes = [json.loads(s) for s in read_strings(root["episodes"])]
        bad = next((e for e, m in enumerate(self.episodes) if not isinstance(m, dict)), None)
        if bad is not None:
            raise ValueError(f"{self.path}: episode {bad}'s record must be a JSON object, not "
                             f"{type(self.episodes[bad]).__name__}; the store is damaged")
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

    def item_keys(self) -> list:
        """What names an episode across stores: its task, variation, split, seed, perturbation and
        source (an imported episode's folder)."""
        return [tuple(str(m.get(k)) for k in ("task", "variation", "split", "seed", "perturbation", "source", "index"))
                for m in self.episodes if m.get("success")]

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_root"] = None
        return state

    def sample_info(self, i: int) -> dict:
        """Sample i's labels without reading its images: task, episode, step (the keyframe index
        its action leads to, the proprioception's time), open (the gripper now) and target_open
        (at the next keyframe)."""
        c, k, step, e = self._samples[int(i)]
        return {"task": self.episodes[e]["task"], "episode": e, "step": step,
                "open": bool(self._open[int(self._cam_frame[c])] > 0.5), "target_open": bool(self._action[k][7] > 0.5)}

    def __getitem__(self, i: int) -> dict:
        import zarr

        from mvpdata.ops.geometry import unproject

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

    def sample_info(self, i: int) -> dict:
        k, j = self._locate(int(i))
        info = self.parts[k].sample_info(j)
        info["episode"] += self._ep_offset[k]
        return info


def open_demos(path):
    """Open a demos store written by collect-demos as a torch Dataset of training samples; a list
    of stores or a glob pattern opens them as one (ManyDemos), in order."""
    paths = expand_stores(path, "demos store")
    if len(paths) == 1:
        return DemosDataset(paths[0])
    return ManyDemos(paths)
