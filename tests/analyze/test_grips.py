"""mvpdata analyze grips (mvpdata/analyze/grips.py): the gripper-failure figures docs/results.md reports."""

import importlib
import json

import numpy as np
import pytest


@pytest.fixture()
def gf(script):
    return importlib.import_module("mvpdata.analyze.grips")


def _act(x, grip=1.0):
    return [x, 0.0, 0.8, 0.0, 0.0, 0.0, 1.0, grip, 0.0]


def _write(folder, episodes):
    folder.mkdir()
    with open(folder / "results.jsonl", "w") as f:
        for task, seed, success, actions in episodes:
            f.write(json.dumps({"task": task, "seed": seed, "success": success, "actions": actions}) + "\n")
    return folder


def test_the_grasp_is_the_first_closing_action(gf):
    assert gf.grasp_index(np.array([_act(0), _act(0.1), _act(0.2, 0.0), _act(0.3, 0.0)])) == 2
    assert gf.grasp_index(np.array([_act(0), _act(0.1)])) is None


def test_a_failure_that_reaches_the_grasp_and_stays_open(gf):
    expert = [_act(0.0), _act(0.1), _act(0.3, 0.0)]
    f = gf.failure([_act(0.0), _act(0.1), _act(0.31), _act(0.5)], expert, near_cm=3.0)
    assert f["closed"] is False and f["close_step"] is None and f["expert_step"] == 2
    assert f["nearest_cm"] == pytest.approx(1.0) and f["near_steps"] == [2]
    g = gf.failure([_act(0.0), _act(0.2, 0.0)], expert)
    assert g["closed"] and g["close_step"] == 1 and g["nearest_cm"] == pytest.approx(10.0) and g["near_steps"] == []
    assert gf.failure([_act(0.0)], [_act(0.0), _act(0.1)]) is None  # the expert never grasps


def test_summary_counts_failed_episodes_per_task_and_gripper(gf, tmp_path):
    expert = _write(tmp_path / "expert", [("meat", 1, True, [_act(0), _act(0.1), _act(0.3, 0.0)]),
                                          ("meat", 2, True, [_act(0), _act(0.1), _act(0.3, 0.0)]),
                                          ("meat", 3, True, [_act(0), _act(0.1), _act(0.3, 0.0)])])
    ev = _write(tmp_path / "eval", [("meat", 1, False, [_act(0), _act(0.1), _act(0.3)]),      # near, open
                                    ("meat", 2, False, [_act(0), _act(0.1), _act(0.9, 0.0)]),  # closes far, on time
                                    ("meat", 3, True, [_act(0), _act(0.1), _act(0.3, 0.0)]),   # success: left out
                                    ("meat", 4, False, [_act(0)])])                            # no expert episode
    s = gf.summarise(gf.read_results(expert), gf.read_results(ev))
    assert s["meat"][False] == {"n": 1, "median_cm": 0.0, "near": 1, "near_at_expert_step": 1, "closed_at_expert_step": 0}
    assert s["meat"][True]["n"] == 1 and s["meat"][True]["closed_at_expert_step"] == 1
    assert s["meat"][True]["median_cm"] == pytest.approx(20.0)  # its second action, 0.1 m from the grasp at 0.3
    assert gf.totals(s) == {"failed": 2, "never_closed": 1, "closed": 1, "closed_at_expert_step": 1}


def test_a_folder_without_results_is_named(gf, tmp_path):
    with pytest.raises(ValueError, match="no results.jsonl"):
        gf.read_results(tmp_path)
    (tmp_path / "results.jsonl").write_text("not json\n")
    with pytest.raises(ValueError, match="line 1"):
        gf.read_results(tmp_path)


def test_where_the_gripper_first_closed_and_how_far_it_turned_next(gf):
    expert = [_act(0.0), _act(0.1), _act(0.3, 0.0)]
    turned = _act(0.32, 0.0)
    turned[3:7] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]  # 90 degrees about z
    c = gf.at_close([_act(0.0), _act(0.32, 0.0), turned], expert)
    assert c["close_step"] == 1 and c["offset_cm"] == pytest.approx([2.0, 0.0, 0.0]) and c["dist_cm"] == pytest.approx(2.0)
    assert c["turn_deg"] == pytest.approx(90.0) and c["next_move_cm"] == pytest.approx(0.0)
    assert gf.at_close([_act(0.0), _act(0.3, 0.0), _act(0.35, 0.0)], expert)["next_move_cm"] == pytest.approx(5.0)
    assert gf.at_close([_act(0.0), _act(0.3, 0.0)], expert)["turn_deg"] is None  # no action after the close
    assert gf.at_close([_act(0.0), _act(0.3)], expert) is None  # never closed
    assert gf.turn_deg([0, 0, 0, 1], [0, 0, 0, -1]) == pytest.approx(0.0)  # q and -q: one rotation


def test_first_closes_count_episodes_by_the_index_of_their_first_close(gf, tmp_path):
    ev = _write(tmp_path / "eval", [("meat", 1, True, [_act(0), _act(0.1), _act(0.3, 0.0), _act(0.4, 0.0)]),
                                    ("meat", 2, False, [_act(0), _act(0.1), _act(0.9, 0.0)]),
                                    ("meat", 3, False, [_act(0), _act(0.1), _act(0.2), _act(0.3, 0.0)]),
                                    ("meat", 4, False, [_act(0), _act(0.1)]),
                                    ("tap", 5, True, [])])
    counts = gf.first_closes(gf.read_results(ev))
    assert counts == {"meat": {True: {2: 1}, False: {2: 1, 3: 1, None: 1}}, "tap": {True: {None: 1}}}


def test_the_first_close_mode_needs_no_expert_and_the_others_do(gf, tmp_path, capsys, analyze):
    ev = _write(tmp_path / "eval", [("meat", 1, True, [_act(0), _act(0.3, 0.0)])])
    analyze("grips", ["--first-close", str(ev)])
    assert "success  1: 1" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        analyze("grips", [str(ev)])  # without --first-close the expert's eval and an eval are both needed


def _at(x, y, grip=1.0):
    a = _act(x, grip)
    a[1] = y
    return a


def test_tracking_slopes_tell_a_grasp_that_follows_the_object_from_one_that_stays(gf, tmp_path):
    ys = [-0.1, 0.0, 0.1, 0.2]
    expert = _write(tmp_path / "expert", [("meat", i, True, [_at(0.0, 0.0), _at(0.3, y, 0.0)]) for i, y in enumerate(ys)])
    follows = _write(tmp_path / "follows", [("meat", i, True, [_at(0.0, 0.0), _at(0.3, y + 0.01, 0.0)])
                                            for i, y in enumerate(ys)])
    stays = _write(tmp_path / "stays", [("meat", i, i == 1, [_at(0.0, 0.0), _at(0.3, 0.0, 0.0)]) for i in range(4)]
                   + [("meat", 9, False, [_at(0.0, 0.0)])])  # never closes: left out
    train = {"meat": np.array([[0.3, 0.0, 0.8], [0.3, 0.1, 0.8]])}
    ex = gf.read_results(expert)
    f = gf.tracking(ex, gf.read_results(follows), train)["meat"]
    assert f["n"] == 4 and f["slope"][1] == pytest.approx(1.0)
    assert np.isnan(f["slope"][0]) and np.isnan(f["slope"][2])  # the grasps do not spread along x or z
    assert f["success_cm"] == pytest.approx(1.0) and np.isnan(f["failure_cm"]) and f["rms_cm"][1] == pytest.approx(1.0)
    s = gf.tracking(ex, gf.read_results(stays), train)["meat"]
    assert s["n"] == 4 and s["slope"][1] == pytest.approx(0.0) and s["to_train_cm"] == pytest.approx(0.0)
    assert s["success_cm"] == pytest.approx(0.0) and s["failure_cm"] == pytest.approx(10.0)  # 10, 10, 20 cm off
    assert s["expert_to_train_cm"] == pytest.approx(0.0 + 5.0)  # 10, 0, 0, 10 cm from the nearest training grasp
    png = tmp_path / "tracking.png"
    gf.tracking_png(ex, [("follows", gf.read_results(follows)), ("stays", gf.read_results(stays))], train, str(png))
    assert png.stat().st_size > 5000


def test_train_grasps_are_the_first_closing_actions_of_a_real_store(gf, tmp_path, analyze):
    from mvpdata.configs.stages import DemoParams
    from mvpdata.stages.collect_demos import collect_demos
    from mvpdata.store.demos import open_demos

    store = tmp_path / "demos.zarr"
    collect_demos(["close_jar"], store, params=DemoParams(episodes=1, image_size=64, camera_every=40), progress=False)
    grasps = gf.train_grasps(store)
    assert list(grasps) == ["close_jar"] and grasps["close_jar"].shape == (1, 3)
    ds = open_demos(store)
    closing = [item for item in (ds[i] for i in range(len(ds))) if item["action"][7] < 0.5]
    assert np.allclose(grasps["close_jar"][0], closing[0]["action"][:3], atol=1e-6)  # the first sample that closes
    with pytest.raises(SystemExit):
        analyze("grips", ["--tracking", str(tmp_path), str(tmp_path)])  # --tracking needs --demos


def test_variation_grasps_are_the_experts_grasps_of_each_target_in_one_scene(gf):
    from mvpdata.sim.plan import episode_plan
    from mvpdata.sim.rollout import ExpertActor, closed_loop

    task, variation, seed = episode_plan(["turn_tap"], 2, seed=0)[1]
    grasps = gf.variation_grasps(task, seed)
    assert grasps.shape == (2, 3) and np.linalg.norm(grasps[0] - grasps[1]) > 0.05  # the two taps' handles
    actor = ExpertActor()
    out = closed_loop(task, seed, variation, actor, on_setup=actor.on_setup, max_steps=4)
    a = np.asarray(out.actions)
    assert np.allclose(a[gf.grasp_index(a), :3], grasps[variation], atol=1e-3)  # what eval --expert closes on


def test_target_choices_name_the_instructed_target_another_or_none(gf, tmp_path):
    ev = _write(tmp_path / "eval", [("tap", 1, True, [_at(0.0, 0.0), _at(0.3, 0.1, 0.0)]),
                                    ("tap", 2, False, [_at(0.0, 0.0), _at(0.3, -0.1, 0.0)]),
                                    ("tap", 3, False, [_at(0.0, 0.0), _at(0.3, 0.3, 0.0)]),
                                    ("tap", 4, False, [_at(0.0, 0.0)])])
    results = gf.read_results(ev)
    for key, r in results.items():
        r["variation"] = 1
    grasps = {("tap", s): np.array([[0.3, -0.1, 0.8], [0.3, 0.1, 0.8]]) for s in (1, 2, 3, 4)}
    c = gf.target_choices(results, grasps, near_cm=4.0)
    assert c == {"tap": {True: {"instructed": 1}, False: {"other": 1, "instructed, far": 1, "never": 1}}}
