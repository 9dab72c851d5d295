"""The simulated scene and its cameras: real pybullet, rendered headless."""

import numpy as np
import pybullet as p
import pytest

from mvpdata import contract
from mvpdata.sim import cameras
from mvpdata.sim.scene import TABLE_TOP_Z, gripper_pose, joint_state, make_scene


@pytest.fixture()
def scene():
    s = make_scene()
    yield s
    s.close()


def test_table_and_gripper_sit_inside_the_rlbench_workspace(scene):
    pos, quat = gripper_pose(scene)
    assert contract.in_bounds(pos[None]).all()
    assert contract.BOUNDS_MIN[2] < TABLE_TOP_Z < contract.BOUNDS_MAX[2]
    q, dq = joint_state(scene)
    assert q.shape == (9,) and np.allclose(dq, 0)


def test_cameras_see_the_table_top_where_it_is(scene):
    frames = cameras.render_all(scene)
    assert set(frames) == set(cameras.CAMERAS)
    f = frames["front"]
    assert f.rgb.shape == (128, 128, 3) and f.rgb.dtype == np.uint8 and f.depth.shape == (128, 128)
    assert f.intrinsics.shape == (3, 3) and f.extrinsics.shape == (4, 4)
    # the table's colour marks its pixels; their world points lie on the table top
    table = (np.abs(f.rgb.astype(int) - [158, 128, 97]).sum(-1) < 60)
    assert table.mean() > 0.2
    z = f.points[table][:, 2]
    assert np.median(np.abs(z - TABLE_TOP_Z)) < 0.01


def test_a_known_object_lands_at_its_world_position(scene):
    cid = scene.client
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=(0.03, 0.03, 0.03), rgbaColor=(0, 0, 1, 1), physicsClientId=cid)
    p.createMultiBody(0, -1, vis, basePosition=(0.3, 0.15, TABLE_TOP_Z + 0.03), physicsClientId=cid)
    for name in ("front", "left_shoulder", "right_shoulder"):
        f = cameras.render_all(scene, names=(name,))[name]
        blue = (f.rgb[:, :, 2] > 150) & (f.rgb[:, :, 0] < 80) & (f.rgb[:, :, 1] < 80)
        assert blue.sum() > 5, name
        centre = f.points[blue].mean(0)
        assert np.linalg.norm(centre[:2] - [0.3, 0.15]) < 0.04, (name, centre)
        assert abs(centre[2] - (TABLE_TOP_Z + 0.03)) < 0.04


@pytest.mark.parametrize("task_name", ["put_groceries_in_cupboard", "sweep_to_dustpan_of_size", "stack_cups"])
def test_hiding_the_floor_leaves_every_cloud_a_policy_reads_as_it_was(task_name):
    """The floor lies below the scene bounds: without it the frames change (the background) but
    the fused cloud inside the bounds, all a policy reads, is the same to the byte, at the start
    and after the arm has moved (the wrist camera then looks at the table)."""
    from mvpdata.ops.actions import observation_cloud
    from mvpdata.sim.controller import execute
    from mvpdata.sim.episode import setup_episode
    from mvpdata.sim.scene import hide_floor
    from mvpdata.sim.tasks import get_task

    task = get_task(task_name)
    for moved in (False, True):
        clouds, raw = [], []
        for hidden in (False, True):
            s = make_scene()
            try:
                ep, _ = setup_episode(s, task, 7, 0)
                if moved:
                    pos, quat, _, _ = task.expert(s, ep)[0]
                    execute(s, (pos, quat, True, False))
                if hidden:
                    hide_floor(s)
                frames = cameras.render_all(s)
            finally:
                s.close()
            rgb = np.stack([f.rgb for f in frames.values()])
            pts = np.stack([f.points for f in frames.values()])
            depth = np.stack([f.depth for f in frames.values()])
            raw.append(rgb)
            clouds.append(observation_cloud(rgb, pts, depth, contract.CAMERA_FAR))
        assert (raw[0] != raw[1]).any()  # the floor was in view, and is gone
        (x0, c0), (x1, c1) = clouds
        assert len(x0) > 1000 and x0.tobytes() == x1.tobytes() and c0.tobytes() == c1.tobytes()
