"""export lerobot: a demos store -> a LeRobot dataset folder (format codebase_version v3.0).

Followed: LeRobot v0.4.4 (huggingface/lerobot, src/lerobot/datasets/utils.py, lerobot_dataset.py,
video_utils.py, compute_stats.py; the newest release on the package registry, and v3.0 is still
the format of its main branch). Layout, as LeRobotDataset.create + save_episode write it:

    meta/info.json                          codebase_version, fps, totals, paths, features
    meta/stats.json                         per feature: min, max, mean, std, count, q01 ... q99
    meta/tasks.parquet                      pandas frame: index = task string, column task_index
    meta/episodes/chunk-000/file-000.parquet  per episode: episode_index, tasks, length, where its
                                            rows and video segments are, its own stats
    data/chunk-000/file-000.parquet         per frame: the features + timestamp, frame_index,
                                            episode_index, index, task_index
    videos/<key>/chunk-000/file-000.mp4     each camera, episodes one after another

Many episodes share a file; a new file starts when one would pass 100 MB (data) or 200 MB
(video), a new chunk after 1000 files (LeRobot's defaults).

What a frame is: each camera frame of a successful episode (collect-demos keeps the cameras every
--camera-every-th simulation frame and at keyframes; import-rlbench every recorded frame),
numbered consecutively at --fps. Its features: observation.state (the 7 arm + 2 finger joint
positions), observation.gripper_pose (xyz + quaternion xyzw), observation.gripper_open, one video
per camera (observation.images.<camera>, RGB), and action: the next keyframe's action as RVT and
PerAct train on it (xyz, quaternion xyzw, gripper open, ignore collisions); the task is the
episode's instruction. Depth is not exported: LeRobot v0.4.4's video features carry no depth maps
(video.is_depth_map is always false there).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np

from mvpdata.configs.stages import CANONICAL, CODECS, ExportParams
from mvpdata.core.errors import StageError
from mvpdata.core.files import atomic_write
from mvpdata.core.manifest import file_record, new_manifest, read_manifest
from mvpdata.core.outputs import check_input, finish_output, prepare_output

CODEBASE_VERSION = "v3.0"
LEROBOT_VERSION = "0.4.4"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # LeRobot's DEFAULT_QUANTILES
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
JOINT_NAMES = [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1", "panda_finger_joint2"]
POSE_NAMES = ["x", "y", "z", "qx", "qy", "qz", "qw"]
ACTION_NAMES = POSE_NAMES + ["gripper_open", "ignore_collisions"]
def _next_keyframe_actions(frames: np.ndarray, kf: np.ndarray, act: np.ndarray) -> np.ndarray:
    """(C, 9): for each camera frame, the action of the first keyframe after it (the last
    keyframe's for frames at or after it): the sample train policy makes of that frame."""
    i = np.minimum(np.searchsorted(kf, frames, side="right"), len(kf) - 1)
    return act[i]


def _stats(x: np.ndarray, image: bool = False) -> dict:
    """LeRobot's per-feature statistics (compute_stats.get_feature_stats): over frames (axis 0),
    or per channel in [0, 1] with shape (3, 1, 1) for uint8 images (N, H, W, 3), over every pixel;
    quantiles exact (images': the inverted CDF of each channel's 256-bin histogram)."""
    count = len(x)
    if image:
        c = x.shape[-1]
        hist = np.stack([np.bincount(x[..., k].reshape(-1), minlength=256) for k in range(c)]).astype(np.float64)
        levels = np.arange(256) / 255.0
        total = hist.sum(1, keepdims=True)
        mean = (hist * levels).sum(1) / total[:, 0]
        var = (hist * (levels[None] - mean[:, None]) ** 2).sum(1) / total[:, 0]
        cdf = np.cumsum(hist, 1) / total
        out = {"min": levels[(hist > 0).argmax(1)], "max": levels[255 - (hist[:, ::-1] > 0).argmax(1)],
               "mean": mean, "std": np.sqrt(var)}
        for q in QUANTILES:
            out[f"q{int(round(q * 100)):02d}"] = levels[(cdf >= q).argmax(1)]
        shape = (c, 1, 1)
    else:
        x = x.reshape(len(x), -1).astype(np.float64)
        shape = (x.shape[-1],)
        out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}
        for q in QUANTILES:
            out[f"q{int(round(q * 100)):02d}"] = np.quantile(x, q, axis=0)
    out = {k: np.asarray(v).reshape(shape).tolist() for k, v in out.items()}
    out["count"] = [int(count)]
    return out


def _merge_stats(parts: list[dict], counts: list[int]) -> dict:
    """Statistics of the whole from episodes' (LeRobot's aggregate_stats: weighted mean and
    variance; quantiles as the count-weighted mean of the episodes')."""
    w = np.asarray(counts, np.float64)
    arr = {k: [np.asarray(p[k], np.float64) for p in parts] for k in parts[0] if k != "count"}
    mean = sum(wi * m for wi, m in zip(w, arr["mean"])) / w.sum()
    var = sum(wi * (s ** 2 + (m - mean) ** 2) for wi, s, m in zip(w, arr["std"], arr["mean"])) / w.sum()
    out = {"min": np.min(arr["min"], 0), "max": np.max(arr["max"], 0), "mean": mean, "std": np.sqrt(var)}
    for k in arr:
        if k.startswith("q"):
            out[k] = sum(wi * q for wi, q in zip(w, arr[k])) / w.sum()
    out = {k: v.tolist() for k, v in out.items()}
    out["count"] = [int(sum(p["count"][0] for p in parts))]
    return out


class _VideoWriter:
    """One camera's mp4 files: episodes encoded one after another, a new file past the size limit."""

    def __init__(self, root: Path, key: str, size: int, params: ExportParams, limit_bytes: int):
        self.root, self.key, self.size, self.p, self.limit = root, key, size, params, limit_bytes
        self.chunk, self.file = 0, 0
        self.container = None
        self.frames = 0
        self.bytes = 0

    def _open(self) -> None:
        import os

        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's banner and settings to stderr: errors only

        path = self.root / VIDEO_PATH.format(video_key=self.key, chunk_index=self.chunk, file_index=self.file)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), "w")
        opts = {"g": "2", "crf": str(self.p.crf)}
        if self.p.vcodec == "libsvtav1":
            opts.update({"preset": "12", "svtav1-params": "lp=1"})  # one thread: the same bytes on any machine
        else:
            opts["threads"] = "1"
        self.stream = self.container.add_stream(CODECS[self.p.vcodec], rate=self.p.fps, options=opts)
        self.stream.width = self.stream.height = self.size
        self.stream.pix_fmt = "yuv420p"
        self.frames = self.bytes = 0

    def _mux(self, packets) -> None:
        for pk in packets:
            self.bytes += pk.size
            self.container.mux(pk)

    def add_episode(self, rgb: np.ndarray) -> dict:
        """Encode (T, H, W, 3) uint8 frames; returns the episode's video metadata columns."""
        import av

        if self.container is not None and self.bytes + self.bytes / max(self.frames, 1) * len(rgb) >= self.limit:
            self.close()
            self.chunk, self.file = (self.chunk + 1, 0) if self.file == CHUNKS_SIZE - 1 else (self.chunk, self.file + 1)
        if self.container is None:
            self._open()
        start = self.frames
        for img in rgb:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            frame.pts = self.frames
            self._mux(self.stream.encode(frame))
            self.frames += 1
        k = f"videos/{self.key}"
        return {f"{k}/chunk_index": self.chunk, f"{k}/file_index": self.file,
                f"{k}/from_timestamp": start / self.p.fps, f"{k}/to_timestamp": self.frames / self.p.fps}

    def close(self) -> None:
        if self.container is not None:
            self._mux(self.stream.encode())
            self.container.close()
            self.container = None


def _features(cameras: list[str], size: int, params: ExportParams) -> dict:
    feats = {"observation.state": {"dtype": "float32", "shape": [9], "names": JOINT_NAMES},
             "observation.gripper_pose": {"dtype": "float32", "shape": [7], "names": POSE_NAMES},
             "observation.gripper_open": {"dtype": "float32", "shape": [1], "names": ["gripper_open"]},
             "action": {"dtype": "float32", "shape": [9], "names": ACTION_NAMES}}
    for cam in cameras:
        feats[f"observation.images.{cam}"] = {
            "dtype": "video", "shape": [size, size, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": size, "video.width": size, "video.codec": CANONICAL[params.vcodec],
                     "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": params.fps,
                     "video.channels": 3, "has_audio": False}}
    for name in ("timestamp",):
        feats[name] = {"dtype": "float32", "shape": [1], "names": None}
    for name in ("frame_index", "episode_index", "index", "task_index"):
        feats[name] = {"dtype": "int64", "shape": [1], "names": None}
    return feats


def _arrow_table(cols: dict, feats: dict):
    import pyarrow as pa

    arrays, names = [], []
    for key, ft in feats.items():
        if ft["dtype"] == "video":
            continue
        v = np.asarray(cols[key])
        if ft["shape"] == [1]:
            arrays.append(pa.array(v.reshape(-1).astype(ft["dtype"])))
        else:
            flat = pa.array(v.reshape(-1).astype(ft["dtype"]))
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, ft["shape"][0]))
        names.append(key)
    return pa.Table.from_arrays(arrays, names=names)


def _chosen_episodes(demos: Path, params: ExportParams, metas: list[dict], cam_ends: np.ndarray) -> list[int]:
    """The demos store's episodes exported: params.episodes (each a successful episode with
    camera frames), else every such episode."""
    usable = [e for e, m in enumerate(metas) if m.get("success") and cam_ends[e] > (cam_ends[e - 1] if e else 0)]
    if params.episodes is not None:
        missing = [e for e in params.episodes if e not in usable]
        if missing:
            raise StageError(f"{demos}: episodes {missing} are not successful episodes with camera frames "
                             f"(there are {len(metas)}; usable: {len(usable)})")
        chosen = list(params.episodes)
    else:
        chosen = usable
    if not chosen:
        raise StageError(f"{demos}: no successful episode with camera frames to export")
    return chosen


def _write_meta(out: Path, params: ExportParams, ep_rows: list[dict], ep_stats: list[tuple[dict, int]],
                tasks: dict[str, int], episodes: int, total: int, feats: dict) -> None:
    """LeRobot's meta/ folder: the episodes' parquet, tasks.parquet, info.json and stats.json
    (each feature's statistics merged over the episodes, weighted by their frames)."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = out / "meta"
    (meta / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    cols = {k: [r[k] for r in ep_rows] for k in ep_rows[0]}
    pq.write_table(pa.Table.from_pydict(cols), str(out / EPISODES_PATH.format(chunk_index=0, file_index=0)),
                   compression="snappy")
    pd.DataFrame({"task_index": list(tasks.values())}, index=list(tasks)).to_parquet(meta / "tasks.parquet")
    names = list(ep_stats[0][0])
    stats = {k: _merge_stats([s[k] for s, _ in ep_stats], [c for _, c in ep_stats]) for k in names}
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": params.robot_type, "total_episodes": episodes,
            "total_frames": total, "total_tasks": len(tasks), "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB, "video_files_size_in_mb": VIDEO_FILE_MB, "fps": params.fps,
            "splits": {"train": f"0:{episodes}"}, "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": feats}
    atomic_write(meta / "info.json", json.dumps(info, indent=4))
    atomic_write(meta / "stats.json", json.dumps(stats, indent=4))


def _lerobot_manifest(out: Path, params: ExportParams, cameras: list[str], demos: Path, identity: dict, src: dict,
                      episodes: int, total: int, tasks: int) -> dict:
    """The export's manifest: its identity, the demos store's outputs it read, and every file of
    meta/, data/ and videos/ with its sha256."""
    man = new_manifest("export-lerobot", {**asdict(params), "cameras": cameras}, seed=0,
                       source={"kind": "demos", "path": str(demos.resolve())})
    man["identity"] = identity
    man["inputs"] = [{"path": str(demos / "manifest.json"), "outputs": src["outputs"]}]
    man["outputs"] = {str(p.relative_to(out)): {**file_record(p), "file": str(p.relative_to(out))}
                      for p in sorted(out.rglob("*")) if p.is_file() and p.parts[len(out.parts)] in ("meta", "data", "videos")}
    man["summary"] = {"episodes": episodes, "frames": total, "tasks": tasks, "cameras": cameras,
                      "codebase_version": CODEBASE_VERSION, "lerobot": LEROBOT_VERSION}
    return man


def export_lerobot(demos: str | Path, out: str | Path, *, params: ExportParams = ExportParams(),
                   overwrite: bool = False, progress: bool = True) -> dict:
    """Write the demos store's successful episodes (or params.episodes) as a LeRobot v3.0 dataset
    at out (a folder, written whole again on a rerun after a kill). Returns the manifest."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from mvpdata.store.common import open_group_read, read_strings

    demos, out = Path(demos), Path(out)
    check_input(demos, "demos store")
    root = open_group_read(demos, "demos store")
    metas = [json.loads(s) for s in read_strings(root["episodes"])]
    store_cams = list(root.attrs["cameras"])
    cameras = list(params.cameras) if params.cameras else store_cams
    bad = [c for c in cameras if c not in store_cams]
    if bad:
        raise StageError(f"{demos}: no camera {', '.join(bad)} (it has {', '.join(store_cams)})")
    cam_ends = root["cam_ends"][:]
    kf_ends = root["keyframe_ends"][:]
    chosen = _chosen_episodes(demos, params, metas, cam_ends)
    src = read_manifest(demos, items=False)
    identity = {**params.identity(), "cameras": cameras, "episodes": chosen, "stage": "export-lerobot",
                "demos": str(demos.resolve()), "demos_outputs": {k: v["sha256"] for k, v in src["outputs"].items()},
                "lerobot": LEROBOT_VERSION}
    done = prepare_output(out, identity, overwrite=overwrite, inputs=[demos], stage="export-lerobot", create=lambda: out.mkdir(parents=True))
    if done is not None:
        return done
    for sub in ("meta", "data", "videos"):  # a rerun after a kill writes everything again
        shutil.rmtree(out / sub, ignore_errors=True)

    size = int(root.attrs["image_size"])
    feats = _features(cameras, size, params)
    cam_frame, kf, action = root["cam_frame"][:], root["keyframe"][:], root["action"][:]
    joints, gpos, gquat, gopen = (root[k][:] for k in ("joints", "gripper_pos", "gripper_quat", "gripper_open"))
    cam_idx = [store_cams.index(c) for c in cameras]
    videos = {c: _VideoWriter(out, f"observation.images.{c}", size, params, VIDEO_FILE_MB * 2 ** 20) for c in cameras}
    tasks: dict[str, int] = {}
    ep_rows, ep_stats, data_tables = [], [], []
    data_file, data_rows_in_file, total = 0, 0, 0
    row_bytes = 4 * (9 + 7 + 1 + 9 + 1) + 8 * 4
    rows_per_file = max(1, DATA_FILE_MB * 2 ** 20 // row_bytes)
    writer = None

    def flush_data(final: bool = False):
        nonlocal writer
        if data_tables:
            tbl = pa.concat_tables(data_tables)
            data_tables.clear()
            if writer is None:
                path = out / DATA_PATH.format(chunk_index=data_file // CHUNKS_SIZE, file_index=data_file % CHUNKS_SIZE)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(str(path), tbl.schema, compression="snappy", use_dictionary=True)
            writer.write_table(tbl)
        if final and writer is not None:
            writer.close()
            writer = None

    for n, e in enumerate(tqdm(chosen, desc="export lerobot", unit="ep", disable=not progress)):
        m = metas[e]
        c0, c1 = (int(cam_ends[e - 1]) if e else 0), int(cam_ends[e])
        k0, k1 = (int(kf_ends[e - 1]) if e else 0), int(kf_ends[e])
        f = cam_frame[c0:c1]
        t = len(f)
        if data_rows_in_file and data_rows_in_file + t > rows_per_file:
            flush_data(final=True)
            data_file, data_rows_in_file = data_file + 1, 0
        task_index = tasks.setdefault(m["instruction"], len(tasks))
        cols = {"observation.state": joints[f], "observation.gripper_pose": np.concatenate([gpos[f], gquat[f]], 1),
                "observation.gripper_open": gopen[f].astype(np.float32),
                "action": _next_keyframe_actions(f, kf[k0:k1], action[k0:k1]),
                "timestamp": np.arange(t, dtype=np.float32) / params.fps, "frame_index": np.arange(t),
                "episode_index": np.full(t, n), "index": np.arange(total, total + t), "task_index": np.full(t, task_index)}
        data_tables.append(_arrow_table(cols, feats))
        row = {"episode_index": n, "tasks": [m["instruction"]], "length": t,
               "data/chunk_index": data_file // CHUNKS_SIZE, "data/file_index": data_file % CHUNKS_SIZE,
               "dataset_from_index": total, "dataset_to_index": total + t}
        stats = {k: _stats(np.asarray(v)) for k, v in cols.items()}
        rgb = root["rgb"][c0:c1]
        for c, v in zip(cameras, cam_idx):
            row.update(videos[c].add_episode(rgb[:, v]))
            stats[f"observation.images.{c}"] = _stats(rgb[:, v], image=True)
        row.update({f"stats/{k}/{s}": val for k, st in stats.items() for s, val in st.items()})
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        row.update({"source/demos_episode": e, "source/task": m["task"], "source/variation": int(m["variation"])})
        ep_rows.append(row)
        ep_stats.append((stats, t))
        total += t
        data_rows_in_file += t
        flush_data()
    flush_data(final=True)
    for w in videos.values():
        w.close()

    _write_meta(out, params, ep_rows, ep_stats, tasks, len(chosen), total, feats)

    return finish_output(out, _lerobot_manifest(out, params, cameras, demos, identity, src, len(chosen), total,
                                                len(tasks)))
