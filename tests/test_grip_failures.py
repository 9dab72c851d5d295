"""scripts/grip_failures.py: the gripper-failure figures docs/results.md reports."""

import json

import numpy as np
import pytest


@pytest.fixture()
def gf(script):
    return script("grip_failures")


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
    with pytest.raises(SystemExit, match="no results.jsonl"):
        gf.read_results(tmp_path)
    (tmp_path / "results.jsonl").write_text("not json\n")
    with pytest.raises(SystemExit, match="line 1"):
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


def test_the_first_close_mode_needs_no_expert_and_the_others_do(gf, tmp_path, capsys):
    ev = _write(tmp_path / "eval", [("meat", 1, True, [_act(0), _act(0.3, 0.0)])])
    gf.main(["--first-close", str(ev)])
    assert "success  1: 1" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        gf.main([str(ev)])  # without --first-close the expert's eval and an eval are both needed
