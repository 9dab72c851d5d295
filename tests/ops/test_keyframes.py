import numpy as np

from mvpdata.ops.keyframes import keyframes


def test_gripper_changes_stops_and_the_last_frame_are_keyframes():
    t = 40
    g = np.ones(t, bool)
    g[20:] = False  # the gripper closes at frame 20
    vel = np.ones((t, 7))
    vel[10:13] = 0.0  # the arm pauses at frames 10-12
    kf = keyframes(g, vel)
    assert kf == [10, 20, 39]  # the pause counts once (4-frame gap), then the close, then the end


def test_adjacent_final_keyframes_collapse_and_no_stop_at_frame_zero():
    g = np.ones(10, bool)
    g[8] = False  # closes one frame before the end
    vel = np.zeros((10, 7))
    kf = keyframes(g, vel)
    assert 0 not in kf and kf[-1] == 9 and 8 not in kf
    assert all(b - a >= 1 for a, b in zip(kf, kf[1:]))
