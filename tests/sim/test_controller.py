"""The keyframe controller on the real simulator: reach, record, refuse the unreachable."""

import numpy as np
import pytest

from mvpdata.ops.keyframes import keyframes
from mvpdata.sim.controller import ActionError, Recorder, execute
from mvpdata.sim.scene import TABLE_TOP_Z, gripper_pose, make_scene

DOWN = (1.0, 0.0, 0.0, 0.0)  # gripper pointing down (180 degrees about x)


@pytest.fixture()
def scene():
    s = make_scene()
    yield s
    s.close()


def test_reaches_keyframe_poses_and_the_recording_finds_them_again(scene):
    rec = Recorder()
    targets = [((0.3, 0.1, TABLE_TOP_Z + 0.25), True), ((0.3, 0.1, TABLE_TOP_Z + 0.1), False),
               ((0.1, -0.2, TABLE_TOP_Z + 0.3), False)]
    for pos, is_open in targets:
        execute(scene, (pos, DOWN, is_open, False), rec)
        got, _ = gripper_pose(scene)
        assert np.linalg.norm(got - pos) < 0.01
    kf = keyframes(rec.gripper_open, np.asarray(rec.velocities)[:, :7])
    # the gripper closes after the second move; the episode ends after the third
    assert kf[-1] == len(rec) - 1
    closes = [i for i in range(1, len(rec)) if rec.gripper_open[i] != rec.gripper_open[i - 1]]
    assert closes and closes[0] in kf
    assert np.linalg.norm(np.asarray(rec.gripper_pos[kf[-1]]) - targets[-1][0]) < 0.01


def test_an_unreachable_pose_is_an_error_not_a_crash(scene):
    before, _ = gripper_pose(scene)
    with pytest.raises(ActionError, match="unreachable"):
        execute(scene, ((2.0, 0.0, 1.0), DOWN, True, False), Recorder())
    after, _ = gripper_pose(scene)
    assert np.allclose(before, after, atol=1e-6)
