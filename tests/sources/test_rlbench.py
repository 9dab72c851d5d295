"""import-rlbench on episodes written in RLBench's exact on-disk format (tests/rlbench_fixture.py)."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr

from mvpdata.core.manifest import read_manifest

sys.path.insert(0, str(Path(__file__).parents[1]))

import rlbench_fixture as F  # noqa: E402

from mvpdata.configs.stages import ImportParams  # noqa: E402
from mvpdata.ops.geometry import unproject  # noqa: E402
from mvpdata.sources.rlbench import (  # noqa: E402
    RLBenchError,
    camera_to_mvpdata,
    decode_depth,
    encode_depth,
    find_episodes,
    load_pickle,
)
from mvpdata.stages.import_rlbench import import_rlbench  # noqa: E402
from mvpdata.store.demos import open_demos  # noqa: E402

CAMS = ("front", "left_shoulder", "right_shoulder", "wrist")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return F.write_dataset(tmp_path_factory.mktemp("rlbench") / "train")


@pytest.fixture(scope="module")
def imported(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("imp") / "demos.zarr"
    import_rlbench(dataset, out, workers=1, progress=False)
    return out


def test_both_layouts_are_found_in_order(dataset):
    refs = find_episodes(dataset)
    assert [r.uid for r in refs] == ["close_jar/variation0/episode0", "close_jar/variation0/episode1",
                                     "close_jar/variation1/episode0", "push_buttons/all_variations/episode0",
                                     "push_buttons/all_variations/episode1"]
    with pytest.raises(RLBenchError, match="no task folder stack_blocks"):
        find_episodes(dataset, ["stack_blocks"])


def test_store_has_every_episode_with_its_variation_and_instruction(imported):
    ds = open_demos(imported)
    eps = ds.episodes
    assert [(e["task"], e["variation"], e["index"]) for e in eps] == [
        ("close_jar", 0, 0), ("close_jar", 0, 1), ("close_jar", 1, 0), ("push_buttons", 0, 0), ("push_buttons", 1, 1)]
    for e in eps:
        assert e["instruction"] in F.DESCRIPTIONS[e["variation"]]
        assert e["success"] and e["origin"] == "rlbench" and e["n_frames"] == F.FRAMES
    root = zarr.open_group(str(imported), mode="r")
    assert list(root.attrs["cameras"]) == list(CAMS)
    assert root.attrs["image_size"] == F.SIZE
    man = read_manifest(imported)
    assert man["summary"]["ok"] == 5 and man["summary"]["failed"] == 0
    for i in man["items"]:  # the pickles and the 4 cameras' rgb + depth of every frame, hashed
        assert len(i["files"]["sha256"]) == 64
        assert i["files"]["count"] == 2 + F.FRAMES * 2 * len(CAMS) + ("all_variations" in i["source"])


def test_pixels_unproject_to_the_fixture_points_and_rgb_is_kept(imported, dataset):
    root = zarr.open_group(str(imported), mode="r")
    depth, intr, extr, rgb = root["depth"][:], root["intrinsics"][:], root["extrinsics"][:], root["rgb"][:]
    cam_frame, cam_ends = root["cam_frame"][:], root["cam_ends"][:]
    assert len(cam_frame) == 5 * F.FRAMES  # camera_every 1: every frame RLBench recorded
    for c in range(0, len(cam_frame), 7):
        e = int(np.searchsorted(cam_ends, c, side="right"))
        t = int(cam_frame[c]) - e * F.FRAMES
        for v, cam in enumerate(CAMS):
            k, ex = F.camera(cam, t)
            want = F.world_points(F.table_depth(k, ex), k, ex)
            got = unproject(depth[c, v], intr[c, v], extr[c, v])
            np.testing.assert_allclose(got, want, atol=2e-5)
            np.testing.assert_allclose(got[..., 2], F.TABLE_Z, atol=2e-5)
            np.testing.assert_array_equal(rgb[c, v], F.rgb_image(cam, t))


def test_keyframes_and_actions_follow_the_fixture(imported):
    root = zarr.open_group(str(imported), mode="r")
    kf, ends, act = root["keyframe"][:], root["keyframe_ends"][:], root["action"][:]
    pos, quat = root["gripper_pos"][:], root["gripper_quat"][:]
    ign = root["ignore_collisions"][:]
    start = 0
    for e, end in enumerate(ends):
        local = kf[start:end] - e * F.FRAMES
        assert local.tolist() == F.KEYFRAMES
        np.testing.assert_array_equal(act[start:end, :3], pos[kf[start:end]])
        np.testing.assert_array_equal(act[start:end, 3:7], quat[kf[start:end]])
        assert act[start:end, 7].tolist() == [1.0, 0.0, 0.0]  # open at the stop, closed from the grasp on
        want_ign = [float((k - 1) % 2) if e >= 3 else 0.0 for k in F.KEYFRAMES]  # PerAct's field, of the frame before
        assert act[start:end, 8].tolist() == want_ign
        start = end
    assert ign[:F.FRAMES].sum() == 0 and ign[3 * F.FRAMES:].sum() == F.FRAMES  # RLBench's own has no such field
    assert len(open_demos(imported)) > 0


def test_depth_packing_roundtrip():
    m = np.array([[0.01, 0.5], [1.234567, 3.5]])
    np.testing.assert_allclose(decode_depth(encode_depth(m, 0.01, 3.5), 0.01, 3.5), m, atol=3.5 / 2 ** 24)
    png = np.array([[[1, 2, 3]]], np.uint8)
    assert decode_depth(png, 0.0, 1.0)[0, 0] == pytest.approx((65536 + 2 * 256 + 3) / (2 ** 24 - 1))


def test_camera_conversion_keeps_a_right_handed_pose():
    k, e = F.camera("front", 0)
    k2, e2 = camera_to_mvpdata(k, e)
    assert k2[0, 0] > 0 and k2[1, 1] > 0
    assert np.linalg.det(e2[:3, :3]) == pytest.approx(1.0, abs=1e-5)


class _Boom:
    def __reduce__(self):
        return (os.system, ("touch pwned",))


def test_a_crafted_pickle_runs_nothing(tmp_path, dataset):
    bad = tmp_path / "x.pkl"
    bad.write_bytes(pickle.dumps(_Boom()))
    with pytest.raises(RLBenchError, match=r"refused to load (posix|os)\.system"):
        load_pickle(bad)
    root = tmp_path / "data"
    shutil.copytree(dataset / "close_jar", root / "close_jar")
    (root / "close_jar/variation0/episodes/episode1/low_dim_obs.pkl").write_bytes(pickle.dumps([_Boom()]))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        man = import_rlbench(root, tmp_path / "out.zarr", progress=False)
    finally:
        os.chdir(cwd)
    assert not (tmp_path / "pwned").exists()
    failed = [i for i in man["items"] if i["status"] == "failed"]
    assert [i["uid"] for i in failed] == ["close_jar/variation0/episode1"]
    assert "low_dim_obs.pkl" in failed[0]["reason"] and "refused" in failed[0]["reason"]


def test_bad_episodes_are_reasons_and_the_rest_is_imported(tmp_path, dataset):
    root = tmp_path / "data"
    shutil.copytree(dataset / "close_jar", root / "close_jar")
    ep = root / "close_jar/variation0/episodes"
    (ep / "episode0/front_rgb/12.png").unlink()  # a missing frame
    (ep / "episode1/wrist_depth/3.png").write_bytes(b"not a png")  # an unreadable PNG
    r = subprocess.run([sys.executable, "-m", "mvpdata", "import-rlbench", str(root), "--out", str(tmp_path / "d.zarr"),
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "front_rgb/12.png: missing" in r.stderr and "wrist_depth/3.png: unreadable PNG" in r.stderr
    assert "1 episodes imported, 2 left out" in r.stdout
    assert [(e["variation"], e["index"]) for e in open_demos(tmp_path / "d.zarr").episodes] == [(1, 0)]
    # none readable: exit 1 with the reasons
    shutil.rmtree(root / "close_jar/variation1")
    r = subprocess.run([sys.executable, "-m", "mvpdata", "import-rlbench", str(root), "--out", str(tmp_path / "e.zarr"),
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 1 and "none of the 2 episodes could be imported" in r.stderr


def test_same_bytes_for_any_worker_count_and_a_rerun_is_up_to_date(tmp_path, dataset, imported):
    out = tmp_path / "w2.zarr"
    man = import_rlbench(dataset, out, params=ImportParams(), workers=2, progress=False)
    ref = json.loads((imported / "manifest.json").read_text())
    assert {k: v["sha256"] for k, v in man["outputs"].items()} == {k: v["sha256"] for k, v in ref["outputs"].items()}
    again = import_rlbench(dataset, out, workers=2, progress=False)  # found up to date: the same manifest
    assert again == man


def test_camera_every_and_camera_choice(tmp_path, dataset):
    out = tmp_path / "c.zarr"
    import_rlbench(dataset, out, tasks=["push_buttons"], params=ImportParams(cameras=("overhead", "front"), camera_every=10),
                   progress=False)
    root = zarr.open_group(str(out), mode="r")
    assert list(root.attrs["cameras"]) == ["overhead", "front"]
    assert (root["cam_frame"][:F.FRAMES] % F.FRAMES).tolist()[:6] == [0, 8, 10, 16, 20, 29]
    with pytest.raises(ValueError, match="RLBench's cameras are"):
        ImportParams(cameras=("side",))


def test_train_policy_reads_imported_demos(tmp_path, imported):
    from mvpdata.configs.train import PolicyParams, rvt_train_config
    from mvpdata.train.policy import train_policy

    man = train_policy(imported, tmp_path / "pol", params=PolicyParams(arch="small", image_size=22),
                       train=rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=10, log_every=1),
                       workers=0, progress=False)
    assert man["summary"]["steps"] == 2 and man["summary"]["tasks"] == ["close_jar", "push_buttons"]


def test_eval_refuses_to_replay_imported_episodes(imported):
    from mvpdata.sim.plan import demo_episodes

    with pytest.raises(ValueError, match="imported from RLBench"):
        demo_episodes(imported, [], 10)
