"""RLBench's success conditions, task by task, in the simulator's own terms: for each task a
state that RLBench's rule rejects and the suite's earlier rule accepted is rejected now, and the
state RLBench's rule accepts is accepted (docs/demos.md's table names RLBench's file for each)."""

import pybullet as p
import pytest

from mvpdata.sim.episode import setup_episode
from mvpdata.sim.scene import TABLE_TOP_Z, make_scene
from mvpdata.sim.tasks import SUITE_VERSION, get_task


@pytest.fixture()
def episode():
    scenes = []

    def make(name, variation=0, seed=3):
        scene = make_scene()
        scenes.append(scene)
        task = get_task(name)
        ep, _ = setup_episode(scene, task, seed, variation)
        return scene, task, ep

    yield make
    for s in scenes:
        s.close()


def test_open_drawer_needs_more_than_15_cm_as_rlbench_joint_condition(episode):
    scene, task, ep = episode("open_drawer", variation=1)
    cab, level = ep.bodies["cabinet"], ep.info["level"]
    p.resetJointState(cab, level, -0.12, physicsClientId=scene.client)  # the old rule took 10 cm
    assert not task.success(scene, ep)
    p.resetJointState(cab, level, -0.15, physicsClientId=scene.client)  # RLBench: strictly more than 0.15
    assert not task.success(scene, ep)
    p.resetJointState(cab, level, -0.155, physicsClientId=scene.client)
    assert task.success(scene, ep)
    other = (level + 1) % 3  # another drawer than the instructed one does not count
    p.resetJointState(cab, level, 0.0, physicsClientId=scene.client)
    p.resetJointState(cab, other, -0.16, physicsClientId=scene.client)
    assert not task.success(scene, ep)


def test_turn_tap_needs_more_than_1_57_rad_either_way(episode):
    scene, task, ep = episode("turn_tap", variation=0)
    tap, joint = ep.bodies["tap"], ep.info["joint"]
    for angle, ok in ((1.22, False), (-1.22, False), (1.57, False), (1.6, True), (-1.6, True)):  # 70 degrees: the old rule's
        p.resetJointState(tap, joint, angle, physicsClientId=scene.client)
        assert task.success(scene, ep) is ok, angle
    p.resetJointState(tap, joint, 0.0, physicsClientId=scene.client)
    p.resetJointState(tap, 1 - joint, 1.6, physicsClientId=scene.client)  # the other tap
    assert not task.success(scene, ep)


def test_meat_off_grill_needs_the_piece_beside_the_grill_and_nothing_grasped(episode, monkeypatch):
    scene, task, ep = episode("meat_off_grill", variation=0)
    cid = scene.client
    target = ep.bodies["meat"][ep.info["index"]]
    z = TABLE_TOP_Z + ep.info["half"][2]
    drop = ep.info["drop"]
    p.resetBasePositionAndOrientation(target, (drop[0], drop[1], z), (0, 0, 0, 1), physicsClientId=cid)
    assert task.success(scene, ep)
    from mvpdata.sim.tasks import base

    monkeypatch.setattr(base, "grasped_bodies", lambda scene: {target})  # still in the hand: RLBench's NothingGrasped fails
    assert not task.success(scene, ep)
    monkeypatch.undo()
    grill, _ = p.getBasePositionAndOrientation(ep.bodies["grill"], physicsClientId=cid)
    # low but under the grill's footprint (the old rule only asked for the height)
    p.resetBasePositionAndOrientation(target, (grill[0], grill[1], z), (0, 0, 0, 1), physicsClientId=cid)
    assert not task.success(scene, ep)


def test_the_gripper_holds_what_both_fingers_touch(episode):
    from mvpdata.sim.tasks.base import grasped_bodies

    scene, task, ep = episode("meat_off_grill")
    assert grasped_bodies(scene) == set()  # the rest pose touches nothing


def test_an_evaluation_records_the_suite_version_it_was_judged_under(tmp_path):
    from mvpdata.configs.stages import EvalParams
    from mvpdata.stages.eval import evaluate

    man = evaluate(None, tmp_path / "e", tasks=["turn_tap"], params=EvalParams(episodes=1, max_steps=1), expert=True,
                   progress=False)
    assert man["identity"]["suite"] == SUITE_VERSION and man["params"]["suite"] == SUITE_VERSION


def _press(scene, button, depth):
    p.resetJointState(button, 0, -depth, physicsClientId=scene.client)


def test_push_buttons_counts_targets_in_order_past_1_mm_and_ignores_other_presses(episode):
    scene, task, ep = episode("push_buttons", variation=2)  # three targets
    assert ep.info["targets"] == ["maroon", "green", "blue"]  # RLBench's first ordered triple of its colours
    assert ep.instruction == "push the maroon button, then push the green button, then push the blue button"
    buttons = [ep.bodies["buttons"][ep.info["colours"].index(c)] for c in ep.info["targets"]]

    def frame(pressed=None, depth=0.002):
        for b in buttons:
            _press(scene, b, 0.0)
        if pressed is not None:
            _press(scene, pressed, depth)
        task.on_frame(scene, ep)

    frame(buttons[1])  # the second first: not counted, the first has not been pressed
    frame(buttons[0], depth=0.0008)  # under PerAct's 1 mm: not pressed
    assert ep.info["done"] == 0
    frame(buttons[0])
    frame(buttons[2])  # out of order again: the second is next
    assert ep.info["done"] == 1 and not task.success(scene, ep)
    frame(buttons[1])
    frame(buttons[2])
    assert task.success(scene, ep)


def test_the_wine_bottle_must_be_let_go(episode, monkeypatch):
    scene, task, ep = episode("place_wine_at_rack_location", variation=1)
    slot = task._slot(scene, ep)
    from mvpdata.sim.tasks import base
    from mvpdata.sim.tasks import place_wine_at_rack_location as wine

    z = TABLE_TOP_Z + 2 * wine.BASE_HALF[2] + 0.001
    p.resetBasePositionAndOrientation(ep.bodies["bottle"], (slot[0], slot[1], z), (0, 0, 0, 1),
                                      physicsClientId=scene.client)
    assert task.success(scene, ep)
    monkeypatch.setattr(base, "grasped_bodies", lambda scene: {ep.bodies["bottle"]})
    assert not task.success(scene, ep)


def test_the_ring_must_be_down_the_spoke(episode):
    scene, task, ep = episode("insert_onto_square_peg", variation=4)
    from mvpdata.sim.tasks import insert_onto_square_peg as peg

    xy = task._peg(scene, ep)
    top = TABLE_TOP_Z + 2 * peg.BASE_HALF[2]
    for z, ok in ((top + 0.07, False), (top + peg.RING_H, True)):  # round the spoke high up: the old rule took it
        p.resetBasePositionAndOrientation(ep.bodies["ring"], (xy[0], xy[1], z), (0, 0, 0, 1), physicsClientId=scene.client)
        assert task.success(scene, ep) is ok, z


def _put(scene, body, xyz, yaw=0.0):
    p.resetBasePositionAndOrientation(body, xyz, p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=scene.client)


def test_the_new_tasks_judge_the_named_target_only(episode, monkeypatch):
    """For each of RVT's six tasks added in suite 3, the state RLBench's rule accepts is accepted,
    and a near miss (another target, one piece short, the wrong shelf, still held) is not."""
    import numpy as np

    from mvpdata.sim.tasks import base
    from mvpdata.sim.tasks.base import body_pose, rot2

    # reach_and_drag: the cube on the named square, not on a distractor
    scene, task, ep = episode("reach_and_drag", variation=3)
    h = ep.info["half"]
    tx, ty = ep.info["target"]
    _put(scene, ep.bodies["cube"], (tx, ty, TABLE_TOP_Z + h))
    assert task.success(scene, ep)
    named = [b for b in ep.bodies["targets"] if np.allclose(body_pose(scene, b)[0][:2], (tx, ty), atol=1e-4)]
    other = next(b for b in ep.bodies["targets"] if b not in named)
    ox, oy = body_pose(scene, other)[0][:2]
    _put(scene, ep.bodies["cube"], (ox, oy, TABLE_TOP_Z + h))
    assert not task.success(scene, ep)

    # sweep_to_dustpan_of_size: all five pieces in the named pan; four, or the other pan, is not enough
    from mvpdata.sim.tasks import sweep_to_dustpan_of_size as sweep

    scene, task, ep = episode("sweep_to_dustpan_of_size", variation=1)

    def into(pan, n):
        pos, yaw = body_pose(scene, pan)
        for k, d in enumerate(ep.bodies["dirt"]):
            local = np.array([0.05, 0.02 * (k - 2)]) if k < n else np.array([-0.05, 0.0])
            xy = pos[:2] + rot2(yaw) @ local
            _put(scene, d, (xy[0], xy[1], TABLE_TOP_Z + sweep.DIRT))

    into(ep.bodies["pans"][0], 5)
    assert task.success(scene, ep)
    into(ep.bodies["pans"][0], 4)
    assert not task.success(scene, ep)
    into(ep.bodies["pans"][1], 5)
    assert not task.success(scene, ep)

    # put_money_in_safe: on the named shelf and let go
    from mvpdata.sim.tasks import put_money_in_safe as safe

    scene, task, ep = episode("put_money_in_safe", variation=1)
    spos, syaw = body_pose(scene, ep.bodies["safe"])
    for shelf, ok in ((1, True), (2, False), (0, False)):
        _put(scene, ep.bodies["money"], (spos[0], spos[1], TABLE_TOP_Z + safe.SHELF_Z[shelf] + safe.MONEY_HALF[2]), syaw)
        assert task.success(scene, ep) is ok, shelf
    _put(scene, ep.bodies["money"], (spos[0], spos[1], TABLE_TOP_Z + safe.SHELF_Z[1] + safe.MONEY_HALF[2]), syaw)
    monkeypatch.setattr(base, "grasped_bodies", lambda scene: {ep.bodies["money"]})
    assert not task.success(scene, ep)
    monkeypatch.undo()

    # stack_cups: both other cups in the named one; one is not a stack
    from mvpdata.sim.tasks import stack_cups as cups

    scene, task, ep = episode("stack_cups", variation=7)
    t, tyaw = body_pose(scene, ep.bodies["target"])
    a, b = ep.bodies["cups"]
    _put(scene, a, (t[0], t[1], t[2] + cups.NEST), tyaw)
    assert not task.success(scene, ep)
    _put(scene, b, (t[0], t[1], t[2] + 2 * cups.NEST), tyaw)
    assert task.success(scene, ep)

    # place_cups: two mugs hung for "place 2 cups"; one is not enough
    from mvpdata.sim.tasks import place_cups as mugs

    scene, task, ep = episode("place_cups", variation=1)
    hpos, _ = body_pose(scene, ep.bodies["holder"])
    spokes = task.spokes(scene, ep)
    for k, mug in enumerate(ep.bodies["mugs"][:2]):
        out = (spokes[k] - hpos[:2]) / mugs.SPOKE_R
        c = spokes[k] + mugs.HANDLE * out
        _put(scene, mug, (c[0], c[1], TABLE_TOP_Z), float(np.arctan2(-out[1], -out[0])))
        assert task.success(scene, ep) is (k == 1), k

    # place_shape_in_shape_sorter: the named shape in the sorter, not another
    from mvpdata.sim.tasks import place_shape_in_shape_sorter as sorter

    scene, task, ep = episode("place_shape_in_shape_sorter", variation=3)
    spos, _ = body_pose(scene, ep.bodies["sorter"])
    inside = (spos[0], spos[1], TABLE_TOP_Z + sorter.SHAPE_H + 0.001)
    _put(scene, ep.bodies["shapes"][(ep.info["index"] + 1) % 5], inside)
    assert not task.success(scene, ep)
    _put(scene, ep.bodies["shapes"][ep.info["index"]], inside)
    assert task.success(scene, ep)


def test_every_task_gives_rlbench_phrasings_the_first_being_the_instruction(episode):
    """PerAct's fork's templates: a variation's descriptions, its instruction the first (as RVT
    trains and evaluates on descs[0]); the counts are the fork's."""
    from mvpdata.sim.tasks import TASKS

    counts = {"close_jar": 4, "open_drawer": 3, "put_item_in_drawer": 4, "insert_onto_square_peg": 3,
              "light_bulb_in": 4, "meat_off_grill": 3, "place_wine_at_rack_location": 5, "push_buttons": 3,
              "put_groceries_in_cupboard": 4, "slide_block_to_color_target": 5, "stack_blocks": 6, "turn_tap": 3,
              "reach_and_drag": 4, "place_cups": 4, "place_shape_in_shape_sorter": 4, "put_money_in_safe": 3,
              "stack_cups": 6, "sweep_to_dustpan_of_size": 4}
    assert set(TASKS) == set(counts)  # RVT's 18
    for name, n in counts.items():
        scene, task, ep = episode(name, variation=1)  # every task has two variations at least
        assert len(ep.descriptions) == n and ep.descriptions[0] == ep.instruction, name
        assert all(isinstance(d, str) and "{" not in d for d in ep.descriptions), name
