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
    from mvpdata.stages.eval import evaluate

    man = evaluate(None, tmp_path / "e", tasks=["turn_tap"], episodes=1, max_steps=1, expert=True, progress=False)
    assert man["identity"]["suite"] == SUITE_VERSION and man["params"]["suite"] == SUITE_VERSION
