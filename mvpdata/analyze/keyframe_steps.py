"""How far apart a task's keyframes lie, in pixels of the virtual views (docs/results.md).

    mvpdata analyze keyframe-steps DEMOS.zarr [--image-size 66] [--eval EVAL_DIR ...]

For each task of a demos store: the distance between consecutive keyframe positions (the
translations a policy must predict), over the steps that move at all (more than 5 mm), as the
median in cm and in pixels of an --image-size view of the scene bounds, and the share under
2 pixels: a heatmap policy that is one pixel off predicts where the gripper already is. With
--eval, for each failed episode of those evaluations: the largest move of the predicted position
over its last 10 steps, in pixels (a policy that has stalled moves under one). With --by-step,
each task's steps keyframe by keyframe too: the mean and largest distance (cm) from keyframe k to
k + 1 over the episodes that have it, moves or not (a step the expert means to hold in place,
such as a wrist turn, shows how far the recorded gripper pose drifts there).
"""

from __future__ import annotations

import json

import numpy as np

from mvpdata import contract

MOVES = 0.005  # m: shorter keyframe steps (a gripper closing in place) are not moves


def pixel_size(image_size: int) -> float:
    """Metres per pixel of a virtual view: the scene bounds' extent over the image size."""
    extent = float(np.max(contract.BOUNDS_MAX - contract.BOUNDS_MIN))
    return extent / image_size


def keyframe_steps(positions: np.ndarray, ends: np.ndarray) -> list[np.ndarray]:
    """Per episode, the distances (m) between consecutive keyframe positions.

    positions: (K, 3) keyframe positions of all episodes in order; ends: (E,) the exclusive end
    of each episode's keyframes in positions (a store's keyframe_ends)."""
    out, start = [], 0
    for end in ends:
        out.append(np.linalg.norm(np.diff(positions[start:end], axis=0), axis=1))
        start = int(end)
    return out


def summary(steps: np.ndarray, image_size: int) -> dict:
    """Median step (cm, px) and the share under 2 px of the steps that move; steps in m."""
    moving = steps[steps > MOVES]
    if moving.size == 0:
        return {"moves": 0}
    px = moving / pixel_size(image_size)
    return {"moves": int(moving.size), "median_cm": 100 * float(np.median(moving)),
            "median_px": float(np.median(px)), "under_2px": float(np.mean(px < 2))}


def steps_by_index(per_episode: list[np.ndarray]) -> dict[int, np.ndarray]:
    """k -> the distances (m) from keyframe k to k + 1 of every episode that has that step."""
    out: dict[int, list[float]] = {}
    for d in per_episode:
        for k, v in enumerate(d):
            out.setdefault(k, []).append(float(v))
    return {k: np.array(v) for k, v in sorted(out.items())}


def stalled_moves(actions: np.ndarray, image_size: int, last: int = 10) -> float:
    """The largest move (px) of the predicted position over an episode's last steps.

    actions: (T, >=3) the episode's actions, position first, metres."""
    a = np.asarray(actions, dtype=np.float64)[-last:, :3]
    if len(a) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(a, axis=0), axis=1).max() / pixel_size(image_size))


def stall_report(episodes: list[dict], image_size: int) -> dict[str, list[float]]:
    """Per task, the stalled_moves (px) of each failed episode of an evaluation's results.json
    episodes, in ascending order; tasks without a failure are left out."""
    report: dict[str, list[float]] = {}
    for e in episodes:
        if not e["success"] and e.get("actions"):
            report.setdefault(e["task"], []).append(stalled_moves(e["actions"], image_size))
    return {task: sorted(m) for task, m in sorted(report.items())}


def run(args) -> None:
    """The `mvpdata analyze keyframe-steps` command: args holds its options (cli/analyze.py)."""

    import zarr

    from mvpdata.store.common import read_strings

    if not args.demos.exists():
        raise ValueError(f"{args.demos}: no such demos store")
    root = zarr.open_group(str(args.demos), mode="r")
    episodes = [json.loads(s) for s in read_strings(root["episodes"])]
    per_episode = keyframe_steps(root["action"][:, :3], root["keyframe_ends"][:])
    print(f"{args.demos}: keyframe steps at {args.image_size} px ({100 * pixel_size(args.image_size):.2f} cm a pixel)")
    for task in sorted({e["task"] for e in episodes}):
        steps = np.concatenate([d for d, e in zip(per_episode, episodes) if e["task"] == task and e.get("success")])
        s = summary(steps, args.image_size)
        if s["moves"]:
            print(f"  {task:<28} {s['moves']:5d} moves, median {s['median_cm']:.1f} cm = {s['median_px']:.2f} px,"
                  f" {100 * s['under_2px']:.0f}% under 2 px")
        if args.by_step:
            mine = [d for d, e in zip(per_episode, episodes) if e["task"] == task and e.get("success")]
            for k, d in steps_by_index(mine).items():
                print(f"    keyframe {k} -> {k + 1}: {len(d):4d} episodes, mean {100 * d.mean():.1f} cm, largest {100 * d.max():.1f} cm")
    for ev in args.eval:
        path = ev / "results.json"
        if not path.is_file():
            raise ValueError(f"{ev}: no results.json")
        eps = json.loads(path.read_text())["episodes"]
        print(f"{ev}: failed episodes, largest move over their last 10 steps (px)")
        for task, moves in stall_report(eps, args.image_size).items():
            under = sum(m <= 1.05 for m in moves)  # results.json rounds positions to 0.1 mm
            print(f"  {task:<28} {len(moves)} failed, {under} moved at most 1 px: " + " ".join(f"{m:.1f}" for m in moves))
