"""Open an `mvpdata export lerobot` folder with LeRobot's own reader and compare it with its store.

    python scripts/check_lerobot.py EXPORT DEMOS [--site DIR] [--items 40]

LeRobot's reader: `ledataset.LeRobotDataset` from the `lerobot-dataset` package (LeRobot 0.4.4's
dataset code, v3.0), importable from --site (e.g. `pip install --target DIR lerobot-dataset==0.4.4
"datasets>=4,<4.2" "huggingface-hub<0.36" "av>=15,<16" deepdiff jsonlines termcolor --no-deps` and
their dependencies). On machines where `import torchvision` fails (the registry's torchvision
wheels are built against CUDA torch), a minimal stand-in module is installed first, providing only
what the dataset code touches when no image transforms are asked for: `torchvision.transforms`
(names only), `torchvision.set_video_backend` and `torchvision.io.VideoReader` implemented on PyAV
as torchvision's pyav backend behaves (seek to the key frame at or before a time, then frames with
"pts" in seconds and "data" as (3, H, W) uint8). Everything else, from metadata loading to
timestamp queries and the tolerance check, is LeRobot's. Runs nothing from the hub.
"""

from __future__ import annotations

import argparse
import sys
import types
from pathlib import Path

import numpy as np


def _torchvision_stand_in() -> None:
    import av
    import torch

    tv = types.ModuleType("torchvision")
    transforms = types.ModuleType("torchvision.transforms")
    v2 = types.ModuleType("torchvision.transforms.v2")

    class Transform(torch.nn.Module):
        pass

    v2.Transform = Transform
    v2.functional = types.ModuleType("torchvision.transforms.v2.functional")
    transforms.v2 = v2
    transforms.ToTensor = None  # only used for image (not video) features
    io = types.ModuleType("torchvision.io")

    class VideoReader:
        def __init__(self, path: str, stream: str = "video"):
            self.container = av.open(path)
            self.stream = self.container.streams.video[0]
            self._start = 0.0

        def seek(self, ts: float, keyframes_only: bool = True):
            self.container.seek(int(ts / self.stream.time_base), stream=self.stream, backward=True, any_frame=False)
            return self

        def __iter__(self):
            for fr in self.container.decode(self.stream):
                yield {"data": torch.from_numpy(fr.to_ndarray(format="rgb24")).permute(2, 0, 1).contiguous(),
                       "pts": float(fr.pts * self.stream.time_base)}

    io.VideoReader = VideoReader
    tv.transforms, tv.io = transforms, io
    tv.set_video_backend = lambda name: None
    import importlib.machinery

    for m in (tv, transforms, v2, v2.functional, io):
        m.__spec__ = importlib.machinery.ModuleSpec(m.__name__, None)
    sys.modules.update({"torchvision": tv, "torchvision.transforms": transforms, "torchvision.transforms.v2": v2,
                        "torchvision.transforms.v2.functional": v2.functional, "torchvision.io": io})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("export", type=Path)
    ap.add_argument("demos", type=Path)
    ap.add_argument("--site", default=None, help="Where lerobot-dataset and its dependencies are installed.")
    ap.add_argument("--items", type=int, default=40)
    a = ap.parse_args()
    if a.site:
        sys.path.insert(0, a.site)
    try:
        import torchvision  # noqa: F401
        stand_in = False
    except Exception:
        for k in [k for k in sys.modules if k.startswith("torchvision")]:
            del sys.modules[k]
        _torchvision_stand_in()
        stand_in = True
    import ledataset
    from ledataset.datasets.lerobot_dataset import LeRobotDataset

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import zarr

    ds = LeRobotDataset("local/mvpdata-export", root=a.export, video_backend="pyav")
    root = zarr.open_group(str(a.demos), mode="r")
    import json

    from mvpdata.store.common import read_strings

    metas = [json.loads(s) for s in read_strings(root["episodes"])]
    cams = list(root.attrs["cameras"])
    cam_ends, kf_ends = root["cam_ends"][:], root["keyframe_ends"][:]
    cam_frame, kf, act, joints = root["cam_frame"][:], root["keyframe"][:], root["action"][:], root["joints"][:]
    import pyarrow.parquet as pq

    src = pq.read_table(a.export / "meta/episodes/chunk-000/file-000.parquet").to_pydict()["source/demos_episode"]
    print(f"ledataset {getattr(ledataset, '__version__', '?')} (torchvision stand-in: {stand_in}): "
          f"{ds.num_episodes} episodes, {ds.num_frames} frames, fps {ds.fps}, cameras {ds.meta.video_keys}")
    idx = np.linspace(0, len(ds) - 1, min(a.items, len(ds))).round().astype(int)
    worst = {"state": 0.0, "action": 0.0, "image": 0.0}
    tasks_ok = 0
    for i in idx:
        item = ds[int(i)]
        ep, fi = int(item["episode_index"]), int(item["frame_index"])
        e = src[ep]
        c = (int(cam_ends[e - 1]) if e else 0) + fi
        k0, k1 = (int(kf_ends[e - 1]) if e else 0), int(kf_ends[e])
        nxt = min(int(np.searchsorted(kf[k0:k1], cam_frame[c], side="right")), k1 - k0 - 1)
        worst["state"] = max(worst["state"], float(np.abs(item["observation.state"].numpy() - joints[cam_frame[c]]).max()))
        worst["action"] = max(worst["action"], float(np.abs(item["action"].numpy() - act[k0 + nxt]).max()))
        for key in ds.meta.video_keys:
            v = cams.index(key.rsplit(".", 1)[1])
            img = (item[key].numpy().transpose(1, 2, 0) * 255).round()
            worst["image"] = max(worst["image"], float(np.abs(img - root["rgb"][c, v].astype(np.float64)).mean()))
        tasks_ok += item["task"] == metas[e]["instruction"]
    print(f"{len(idx)} items through LeRobotDataset.__getitem__: largest |state| difference {worst['state']:.2g}, "
          f"|action| {worst['action']:.2g}, mean |pixel| difference per image at most {worst['image']:.2f} of 255; "
          f"task strings equal: {tasks_ok}/{len(idx)}")
    if worst["state"] > 1e-6 or worst["action"] > 1e-6 or worst["image"] > 10 or tasks_ok != len(idx):
        raise SystemExit("MISMATCH")


if __name__ == "__main__":
    main()
