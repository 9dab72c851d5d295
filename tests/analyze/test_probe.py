"""mvpdata analyze probe (mvpdata/analyze/probe.py): the offline figures docs/results.md reports, the gripper's switches above all."""

import importlib

import numpy as np
import pytest

from mvpdata.configs.stages import DemoParams
from mvpdata.configs.train import PolicyParams, rvt_train_config
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.store.demos import open_demos
from mvpdata.train.policy import train_policy


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("probe")
    demos = root / "demos.zarr"
    collect_demos(["close_jar"], demos, params=DemoParams(episodes=1, image_size=64, camera_every=20), progress=False)
    cfg = rvt_train_config(steps=4, batch_size=4, lr=5e-4, min_lr=5e-6, warmup=2, ckpt_every=4, log_every=2, seed=0)
    train_policy(demos, root / "pol", params=PolicyParams(arch="small", image_size=44, augment=False, img_aug=0.0),
                 train=cfg, workers=0, progress=False)
    return demos, root / "pol"


def test_a_switch_is_a_target_gripper_state_unlike_the_current_one(script):
    pp = importlib.import_module("mvpdata.analyze.probe")
    assert pp.is_switch({"action": np.r_[np.zeros(7), 0.0, 0.0], "proprio": np.array([1.0, 0.04, 0.04, 0.6])})
    assert not pp.is_switch({"action": np.r_[np.zeros(7), 1.0, 0.0], "proprio": np.array([1.0, 0.04, 0.04, 0.6])})
    assert pp.is_switch({"action": np.r_[np.zeros(7), 1.0, 0.0], "proprio": np.array([0.0, 0.01, 0.01, 0.2])})


def test_switches_only_probes_the_grasp_and_release_samples(script, run):
    pp = importlib.import_module("mvpdata.analyze.probe")
    demos, pol = run
    ds = open_demos(demos)
    n_switch = sum(pp.is_switch(ds[i]) for i in range(len(ds)))
    assert 0 < n_switch < len(ds)  # close_jar grasps the lid and lets it go
    full = pp.probe(str(pol), str(demos))["close_jar"]
    only = pp.probe(str(pol), str(demos), switches=True)["close_jar"]
    assert full["samples"] == len(ds) and only["samples"] == n_switch
    assert 0.0 <= only["switch_ok"] <= 1.0 and 0.0 <= only["grasp_ok"] <= 1.0
    # over the switches alone, the gripper accuracy is the switch accuracy of the full probe
    assert only["grip_ok"] == pytest.approx(only["switch_ok"]) == pytest.approx(full["switch_ok"])


def test_sample_info_gives_each_samples_labels_without_its_images(run):
    demos, _ = run
    ds = open_demos(demos)
    for i in range(len(ds)):
        item, info = ds[i], ds.sample_info(i)
        assert info["task"] == item["task"] and info["episode"] == item["episode"]
        assert info["open"] == (float(item["proprio"][0]) > 0.5) and info["target_open"] == (float(item["action"][7]) > 0.5)
        assert float(item["proprio"][3]) == pytest.approx((1 - info["step"] / 25) * 2 - 1)


def test_time_probe_moves_only_the_time_input(script, run):
    pp = importlib.import_module("mvpdata.analyze.probe")
    demos, pol = run
    ds = open_demos(demos)
    n_grasps = sum(ds.sample_info(i)["open"] and not ds.sample_info(i)["target_open"] for i in range(len(ds)))
    table = pp.time_probe(str(pol), str(demos))
    row = table["close_jar"]
    assert row["grasps"] == n_grasps > 0 and row["before"] > 0
    assert table["all tasks"] == row  # one task: the pooled row is its row
    for k in ("grasp_own", "grasp_at_0", "grasp_step_before", "before_own", "before_at_grasp"):
        assert 0.0 <= row[k] <= 1.0
    # with its own time input, the share of grasps it closes on is probe's grasp accuracy
    assert row["grasp_own"] == pytest.approx(pp.probe(str(pol), str(demos), switches=True)["close_jar"]["grasp_ok"])
