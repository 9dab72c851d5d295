"""Do failed episodes miss the grasp, or reach it and not close? Eval against the expert's eval.

    python scripts/grip_failures.py EXPERT_EVAL EVAL_DIR [EVAL_DIR ...] [--near-cm 3]

EXPERT_EVAL: `mvpdata eval --expert` over the same tasks, episodes and seed as the evaluations
(so the same test-split episodes); its first closing action in an episode is that episode's
grasp. For each failed episode of each EVAL_DIR found there: whether the policy's gripper ever
closed, the nearest its predicted positions came to the expert's grasp (cm), and the steps at
which they lay within --near-cm of it. Printed per task, split by whether the gripper closed: a
policy whose gripper never closes although it reaches the grasp at the expert's step is failing
in the gripper decision, not in where it goes (docs/results.md, eleventh measurement).
With --episodes, every episode of each EVAL_DIR (successes too) is listed instead: where the
policy's gripper first closed against the expert's grasp (x, y, z and distance, cm) and how far
the next action moved (cm) and turned (degrees) the gripper, to tell a missed grasp from one that was made and
did not do the task (docs/results.md, twelfth measurement).

    python scripts/grip_failures.py --first-close EVAL_DIR [EVAL_DIR ...]

needs no expert: for each task of each EVAL_DIR, how many episodes first closed the gripper at
each keyframe index (and how many never closed), successes and failures apart: a policy whose
every first close falls at one index is time-locked (docs/results.md, eighteenth measurement).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def read_results(folder: str | Path) -> dict[tuple[str, int], dict]:
    """(task, seed) -> the episode's record of an eval folder's results.jsonl."""
    path = Path(folder) / "results.jsonl"
    if not path.is_file():
        raise SystemExit(f"{folder}: no results.jsonl (is it an eval folder?)")
    out = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                r = json.loads(line)
                out[(r["task"], int(r["seed"]))] = r
            except (ValueError, KeyError) as exc:
                raise SystemExit(f"{path}: line {n} is not an episode record ({exc})") from None
    return out


def grasp_index(actions: np.ndarray) -> int | None:
    """Index of the first action (N, 9) that closes the gripper (column 7 < 0.5), None if none."""
    closing = np.flatnonzero(np.asarray(actions)[:, 7] < 0.5)
    return int(closing[0]) if len(closing) else None


def failure(policy_actions, expert_actions, near_cm: float = 3.0) -> dict | None:
    """One failed episode against the expert's: closed (bool), close_step (the policy's first
    closing action, None), nearest_cm, expert_step (the grasp's index), near_steps (indices of the policy's actions within near_cm of the grasp).
    None when the expert never closes the gripper (a task without a grasp)."""
    ex = np.asarray(expert_actions, dtype=float)
    g = grasp_index(ex)
    if g is None:
        return None
    a = np.asarray(policy_actions, dtype=float).reshape(-1, 9)
    if len(a) == 0:
        return {"closed": False, "close_step": None, "nearest_cm": float("inf"), "expert_step": g, "near_steps": []}
    d = np.linalg.norm(a[:, :3] - ex[g, :3], axis=1) * 100.0
    return {"closed": grasp_index(a) is not None, "close_step": grasp_index(a), "nearest_cm": float(d.min()),
            "expert_step": g, "near_steps": np.flatnonzero(d < near_cm).tolist()}


def turn_deg(q0, q1) -> float:
    """Angle (degrees) of the rotation between two unit quaternions (x, y, z, w)."""
    c = abs(float(np.dot(np.asarray(q0, float), np.asarray(q1, float))))
    return float(np.degrees(2 * np.arccos(min(1.0, c))))


def at_close(policy_actions, expert_actions) -> dict | None:
    """Where an episode's policy first closed the gripper against the expert's grasp: close_step,
    offset_cm (3,) and dist_cm at that action, next_move_cm and turn_deg of the next action (None
    if none). None
    when the policy never closed or the expert never grasps."""
    ex = np.asarray(expert_actions, dtype=float)
    a = np.asarray(policy_actions, dtype=float).reshape(-1, 9)
    g, c = grasp_index(ex), grasp_index(a) if len(a) else None
    if g is None or c is None:
        return None
    off = (a[c, :3] - ex[g, :3]) * 100.0
    nxt = c + 1 < len(a)
    turn = turn_deg(a[c, 3:7], a[c + 1, 3:7]) if nxt else None
    move = float(np.linalg.norm(a[c + 1, :3] - a[c, :3]) * 100.0) if nxt else None
    return {"close_step": c, "offset_cm": off.tolist(), "dist_cm": float(np.linalg.norm(off)), "next_move_cm": move,
            "turn_deg": turn}


def summarise(expert: dict, evaluation: dict, near_cm: float = 3.0) -> dict[str, dict[bool, dict]]:
    """task -> closed -> {n, median_cm, near (episodes within near_cm), near_at_expert_step,
    closed_at_expert_step (episodes whose first close is at the expert's grasp step)}."""
    rows: dict[str, dict[bool, list[dict]]] = {}
    for key, r in evaluation.items():
        if r.get("success") or key not in expert:
            continue
        f = failure(r.get("actions", []), expert[key]["actions"], near_cm)
        if f is not None:
            rows.setdefault(key[0], {}).setdefault(f["closed"], []).append(f)
    out = {}
    for task, by in sorted(rows.items()):
        out[task] = {c: {"n": len(fs), "median_cm": float(np.median([f["nearest_cm"] for f in fs])),
                         "near": sum(bool(f["near_steps"]) for f in fs),
                         "near_at_expert_step": sum(f["expert_step"] in f["near_steps"] for f in fs),
                         "closed_at_expert_step": sum(f["close_step"] == f["expert_step"] for f in fs)}
                     for c, fs in sorted(by.items())}
    return out


def totals(summary: dict[str, dict[bool, dict]]) -> dict[str, int]:
    """Over every task of a summarise() result: failed, never_closed, closed, closed_at_expert_step."""
    closed = [s for by in summary.values() for c, s in by.items() if c]
    never = [s for by in summary.values() for c, s in by.items() if not c]
    out = {"never_closed": sum(s["n"] for s in never), "closed": sum(s["n"] for s in closed),
           "closed_at_expert_step": sum(s["closed_at_expert_step"] for s in closed)}
    out["failed"] = out["never_closed"] + out["closed"]
    return out


def first_closes(evaluation: dict) -> dict[str, dict[bool, dict[int | None, int]]]:
    """task -> success -> first closing action's index (None: never closed) -> episodes."""
    out: dict[str, dict[bool, dict[int | None, int]]] = {}
    for (task, _), r in sorted(evaluation.items()):
        a = np.asarray(r.get("actions", []), dtype=float).reshape(-1, 9)
        c = grasp_index(a) if len(a) else None
        by = out.setdefault(task, {}).setdefault(bool(r.get("success")), {})
        by[c] = by.get(c, 0) + 1
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", metavar="EXPERT_EVAL EVAL_DIR",
                    help="the expert's eval, then the evals (with --first-close: the evals only)")
    ap.add_argument("--near-cm", type=float, default=3.0)
    ap.add_argument("--episodes", action="store_true", help="list every episode's first close against the grasp")
    ap.add_argument("--first-close", action="store_true",
                    help="count each eval's episodes by the keyframe index of their first close (no expert)")
    args = ap.parse_args(argv)
    if args.first_close:
        print("episodes by the index of the first closing action (never: the gripper never closed)")
        for folder in args.folders:
            for task, by in first_closes(read_results(folder)).items():
                for success, counts in sorted(by.items()):
                    text = ", ".join(f"{'never' if c is None else c}: {n}"
                                     for c, n in sorted(counts.items(), key=lambda kv: (kv[0] is None, kv[0] or 0)))
                    print(f"{Path(folder).name[:48]:48s} {task:16s} {'success' if success else 'failure':8s} {text}")
        return
    if len(args.folders) < 2:
        ap.error("give the expert's eval folder and at least one eval folder")
    args.expert_eval, args.evals = args.folders[0], args.folders[1:]
    expert = read_results(args.expert_eval)
    if args.episodes:
        print(f"each episode's first close against the expert's grasp ({args.expert_eval})")
        print(f"{'eval':36s} {'task':16s} {'seed':>20s} {'success':>7s} {'close step':>10s} "
              f"{'x, y, z cm':>18s} {'dist cm':>7s} {'next move cm':>12s} {'next turn deg':>13s}")
        for folder in args.evals:
            for (task, seed), r in sorted(read_results(folder).items()):
                if (task, seed) not in expert:
                    continue
                c = at_close(r.get("actions", []), expert[(task, seed)]["actions"])
                head = f"{Path(folder).name[:36]:36s} {task:16s} {seed:20d} {str(bool(r.get('success'))):>7s}"
                if c is None:
                    print(head + f" {'never':>10s}")
                    continue
                off = ", ".join(f"{v:+.1f}" for v in c["offset_cm"])
                turn = "-" if c["turn_deg"] is None else f"{c['turn_deg']:.0f}"
                move = "-" if c["next_move_cm"] is None else f"{c['next_move_cm']:.1f}"
                print(head + f" {c['close_step']:10d} {off:>18s} {c['dist_cm']:7.1f} {move:>12s} {turn:>13s}")
        return
    print(f"failed episodes against the expert's grasp ({args.expert_eval}); near: within {args.near_cm:g} cm")
    print(f"{'eval':44s} {'task':16s} {'gripper':>13s} {'n':>3s} {'nearest cm':>10s} {'near':>5s} "
          f"{'near at expert step':>19s} {'closed at expert step':>21s}")
    for folder in args.evals:
        summary = summarise(expert, read_results(folder), args.near_cm)
        for task, by in summary.items():
            for closed, s in by.items():
                print(f"{Path(folder).name[:44]:44s} {task:16s} {'closed' if closed else 'never closed':>13s} "
                      f"{s['n']:3d} {s['median_cm']:10.1f} {s['near']:5d} {s['near_at_expert_step']:19d} {s['closed_at_expert_step']:21d}")
        t = totals(summary)
        print(f"{Path(folder).name[:44]:44s} {'all tasks':16s} failures {t['failed']}: {t['never_closed']} never closed, "
              f"{t['closed']} closed, {t['closed_at_expert_step']} of them at the expert's grasp step")


if __name__ == "__main__":
    sys.exit(main())
