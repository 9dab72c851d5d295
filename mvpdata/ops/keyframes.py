"""Keyframes of a demonstration by the PerAct rule, from the recorded state alone.

A frame is a keyframe where the gripper's open state changes, at the last frame, or where the
arm has stopped: every joint velocity within `delta` of zero, the gripper state unchanged over
the neighbouring frames, and at least `min_gap` frames since the previous stop. If the last two
keyframes are adjacent, the earlier is dropped.
"""

from __future__ import annotations

import numpy as np


def keyframes(gripper_open, joint_velocities, *, delta: float = 0.1, min_gap: int = 4) -> list[int]:
    """Indices of the keyframes of one episode.

    gripper_open: (T,) bools or 0/1; joint_velocities: (T, J) rad/s (arm joints)."""
    g = np.asarray(gripper_open).astype(bool)
    vel = np.asarray(joint_velocities, dtype=np.float64)
    t_len = len(g)
    if vel.shape[0] != t_len:
        raise ValueError(f"gripper_open has {t_len} frames but joint_velocities {vel.shape[0]}")
    out: list[int] = []
    cooldown = 0  # frames to wait after a stop before another counts
    for i in range(t_len):
        last = i == t_len - 1
        steady = (1 <= i < t_len - 2 and g[i] == g[i + 1] and g[i] == g[i - 1] and (i < 2 or g[i - 2] == g[i - 1]))
        still = bool(np.all(np.abs(vel[i]) <= delta))
        stopped = cooldown <= 0 and still and i != t_len - 2 and steady
        cooldown = min_gap if stopped else cooldown - 1
        if i > 0 and (g[i] != g[i - 1] or last or stopped):
            out.append(i)
    if len(out) > 1 and out[-1] - 1 == out[-2]:
        out.pop(-2)
    return out
