"""export lerobot: the folder read back as LeRobot v0.4.4's LeRobotDataset reads it.

LeRobot itself cannot be imported on these machines (it needs torchvision, whose registry wheels
do not load with the CPU torch here: ../shared/reference/datasets.md), so its reading path is
followed by hand: info.json's features and paths, the data parquet's rows, the episodes parquet's
index ranges and video segments (LeRobotDataset._get_query_indices / _query_videos: frame at
from_timestamp + timestamp), tasks.parquet through pandas (meta.tasks.iloc[task_index].name)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr

sys.path.insert(0, str(Path(__file__).parents[1]))

import rlbench_fixture as F  # noqa: E402

from mvpdata.configs.stages import ExportParams  # noqa: E402
from mvpdata.stages.export_lerobot import export_lerobot  # noqa: E402
from mvpdata.stages.import_rlbench import import_rlbench  # noqa: E402

pq = pytest.importorskip("pyarrow.parquet")
pd = pytest.importorskip("pandas")
av = pytest.importorskip("av")


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("lr")
    out = base / "demos.zarr"
    import_rlbench(F.write_dataset(base / "rlbench"), out, progress=False)
    return out


@pytest.fixture(scope="module")
def exported(demos, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lrout") / "ds"
    export_lerobot(demos, out, params=ExportParams(fps=10, crf=10), progress=False)
    return out


def _decode(path: Path) -> dict[float, np.ndarray]:
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return {round(float(fr.pts * s.time_base), 6): fr.to_ndarray(format="rgb24") for fr in c.decode(s)}


def test_info_json_as_lerobot_reads_it(exported):
    info = json.loads((exported / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 5 and info["total_frames"] == 5 * F.FRAMES and info["total_tasks"] == 3
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    f = info["features"]
    for k in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert f[k]["shape"] == [1]
    assert f["action"]["names"][-2:] == ["gripper_open", "ignore_collisions"] and f["action"]["shape"] == [9]
    vid = f["observation.images.front"]
    assert vid["dtype"] == "video" and vid["shape"] == [F.SIZE, F.SIZE, 3] and vid["info"]["video.codec"] == "av1"
    stats = json.loads((exported / "meta/stats.json").read_text())
    assert set(stats["action"]) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    assert np.asarray(stats["observation.images.front"]["mean"]).shape == (3, 1, 1)


def test_frames_actions_and_tasks_match_the_store(exported, demos):
    info = json.loads((exported / "meta/info.json").read_text())
    data = pq.read_table(exported / "data/chunk-000/file-000.parquet")
    non_video = [k for k, v in info["features"].items() if v["dtype"] != "video"]
    assert data.column_names == non_video
    eps = pq.read_table(exported / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    tasks = pd.read_parquet(exported / "meta/tasks.parquet")
    root = zarr.open_group(str(demos), mode="r")
    from mvpdata.store.demos import open_demos

    store_eps = open_demos(demos).episodes
    cam_frame, kf, act, rgb = root["cam_frame"][:], root["keyframe"][:], root["action"][:], root["rgb"][:]
    cam_ends, kf_ends = root["cam_ends"][:], root["keyframe_ends"][:]
    rows = data.to_pydict()
    assert rows["index"] == list(range(len(rows["index"])))
    videos = {c: _decode(exported / f"videos/observation.images.{c}/chunk-000/file-000.mp4")
              for c in ("front", "wrist")}
    for ep in eps:
        e = ep["episode_index"]
        lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
        assert hi - lo == ep["length"] == F.FRAMES
        assert rows["episode_index"][lo:hi] == [e] * F.FRAMES and rows["frame_index"][lo:hi] == list(range(F.FRAMES))
        np.testing.assert_allclose(rows["timestamp"][lo:hi], np.arange(F.FRAMES) / 10, atol=1e-6)
        # the task as LeRobot looks it up
        assert tasks.iloc[rows["task_index"][lo]].name == store_eps[e]["instruction"] == ep["tasks"][0]
        c0 = int(cam_ends[e - 1]) if e else 0
        k0, k1 = (int(kf_ends[e - 1]) if e else 0), int(kf_ends[e])
        for i in range(F.FRAMES):
            frame = cam_frame[c0 + i]
            nxt = min(np.searchsorted(kf[k0:k1], frame, side="right"), k1 - k0 - 1)
            np.testing.assert_array_equal(np.asarray(rows["action"][lo + i], np.float32), act[k0 + nxt])
        for c, v in (("front", 0), ("wrist", 3)):
            start = ep[f"videos/observation.images.{c}/from_timestamp"]
            assert ep[f"videos/observation.images.{c}/to_timestamp"] == pytest.approx(start + F.FRAMES / 10)
            for i in (0, 7, F.FRAMES - 1):
                got = videos[c][round(start + rows["timestamp"][lo + i], 6)]
                err = np.abs(got.astype(int) - rgb[c0 + i, v].astype(int)).mean()
                assert err < 6, (c, e, i, err)


def test_same_bytes_again_and_options(exported, demos, tmp_path):
    again = tmp_path / "again"
    export_lerobot(demos, again, params=ExportParams(fps=10, crf=10), progress=False)
    a = json.loads((exported / "manifest.json").read_text())["outputs"]
    b = json.loads((again / "manifest.json").read_text())["outputs"]
    assert {k: v["sha256"] for k, v in a.items()} == {k: v["sha256"] for k, v in b.items()}
    r = subprocess.run([sys.executable, "-m", "mvpdata", "export", "lerobot", str(demos), "--out", str(tmp_path / "x"),
                        "--episodes", "1,3-4", "--cameras", "wrist", "--vcodec", "h264", "--fps", "20", "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    info = json.loads((tmp_path / "x/meta/info.json").read_text())
    assert info["total_episodes"] == 3 and info["fps"] == 20
    assert [k for k in info["features"] if k.startswith("observation.images")] == ["observation.images.wrist"]
    eps = pq.read_table(tmp_path / "x/meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert eps["source/demos_episode"] == [1, 3, 4]
    r = subprocess.run([sys.executable, "-m", "mvpdata", "export", "lerobot", str(demos), "--out", str(tmp_path / "y"),
                        "--cameras", "overhead"], capture_output=True, text=True)
    assert r.returncode == 1 and "no camera overhead" in r.stderr
