"""mvpdata analyze keyframe-steps (mvpdata/analyze/keyframe_steps.py): the keyframe spacing and stall figures docs/results.md reports."""

import importlib

import numpy as np
import pytest


@pytest.fixture()
def ks(script):
    return importlib.import_module("mvpdata.analyze.keyframe_steps")


def test_a_pixel_is_the_scene_bounds_over_the_image_size(ks):
    assert ks.pixel_size(66) == pytest.approx(1.0 / 66)  # RVT's bounds span 1 m
    assert ks.pixel_size(220) == pytest.approx(1.0 / 220)


def test_steps_stay_inside_their_episode_and_short_ones_are_not_moves(ks):
    pos = np.array([[0, 0, 0], [0.03, 0, 0], [0.03, 0.05, 0],  # episode 0: 3 cm, 5 cm
                    [1, 1, 1], [1, 1, 1.002]], dtype=float)     # episode 1: a 2 mm step
    steps = ks.keyframe_steps(pos, np.array([3, 5]))
    assert [len(s) for s in steps] == [2, 1]
    np.testing.assert_allclose(steps[0], [0.03, 0.05])
    s = ks.summary(np.concatenate(steps), image_size=66)
    assert s["moves"] == 2 and s["median_cm"] == pytest.approx(4.0)
    assert s["median_px"] == pytest.approx(0.04 * 66) and s["under_2px"] == 0.5  # 3 cm is 1.98 px
    assert ks.summary(steps[1], image_size=66) == {"moves": 0}


def test_a_stalled_episode_moves_under_a_pixel_at_the_end(ks):
    px = ks.pixel_size(66)
    moving = [[0.1 * i, 0, 0.8] for i in range(12)]
    stalled = [[0.1 * i, 0, 0.8] for i in range(3)] + [[0.3 + px * (i % 2), 0, 0.8] for i in range(12)]
    assert ks.stalled_moves(moving, 66) == pytest.approx(0.1 / px)
    assert ks.stalled_moves(stalled, 66) == pytest.approx(1.0)
    assert ks.stalled_moves([[0, 0, 0]], 66) == 0.0


def test_failed_episodes_are_reported_per_task_and_a_missing_store_is_named(ks, tmp_path, analyze):
    px = ks.pixel_size(66)
    still = [[0.3, 0.2, 0.8, 0, 0, 0, 1, 0, 0]] * 25
    dither = [[0.3 + px * (i % 2), 0.2, 0.8, 0, 0, 0, 1, 0, 0] for i in range(25)]
    episodes = [{"task": "turn_tap", "success": False, "actions": dither},
                {"task": "turn_tap", "success": False, "actions": still},
                {"task": "turn_tap", "success": True, "actions": still[:4]},
                {"task": "open_drawer", "success": True, "actions": still[:5]}]
    report = ks.stall_report(episodes, image_size=66)
    assert list(report) == ["turn_tap"] and report["turn_tap"] == pytest.approx([0.0, 1.0])
    with pytest.raises(SystemExit, match="missing.zarr: no such demos store"):
        analyze("keyframe-steps", [str(tmp_path / "missing.zarr")])


def test_steps_keyframe_by_keyframe_gather_every_episode_that_has_the_step(ks):
    by = ks.steps_by_index([np.array([0.1, 0.0, 0.05]), np.array([0.3, 0.02])])
    assert sorted(by) == [0, 1, 2]
    assert by[0] == pytest.approx([0.1, 0.3]) and by[1] == pytest.approx([0.0, 0.02]) and by[2] == pytest.approx([0.05])
