"""Do failed episodes miss the grasp, or reach it and not close? Eval against the expert's eval.

    mvpdata analyze grips EXPERT_EVAL EVAL_DIR [EVAL_DIR ...] [--near-cm 3]

EXPERT_EVAL: `mvpdata eval --expert` over the same tasks, episodes and seed as the evaluations
(so the same test-split episodes); its first closing action in an episode is that episode's
grasp. For each failed episode of each EVAL_DIR found there: whether the policy's gripper ever
closed, the nearest its predicted positions came to the expert's grasp (cm), and the steps at
which they lay within --near-cm of it. Printed per task, split by whether the gripper closed: a
policy whose gripper never closes although it reaches the grasp at the expert's step is failing
in the gripper decision, not in where it goes (docs/log/2026-12-19-11-gripper-collapse.md).
With --episodes, every episode of each EVAL_DIR (successes too) is listed instead: where the
policy's gripper first closed against the expert's grasp (x, y, z and distance, cm) and how far
the next action moved (cm) and turned (degrees) the gripper, to tell a missed grasp from one that was made and
did not do the task (docs/log/2026-12-20-12-four-seeds-at-5-demos.md).

    mvpdata analyze grips --first-close EVAL_DIR [EVAL_DIR ...]

needs no expert: for each task of each EVAL_DIR, how many episodes first closed the gripper at
each keyframe index (and how many never closed), successes and failures apart: a policy whose
every first close falls at one index is time-locked (docs/log/2026-12-20-18-five-demos-fresh-columns.md).

    mvpdata analyze grips --tracking --demos STORE EXPERT_EVAL EVAL_DIR [EVAL_DIR ...]

does the policy's grasp follow the object? For each task, over the episodes whose gripper closed:
the slope of the policy's first-close position on the expert's grasp position, per world axis
(least squares over the episodes: 1 follows the object, 0 goes to one place whatever the
scene; shown where the expert's grasps spread 1 cm or more), the expert's spread on that axis,
the root mean square of the miss on it, the median distance to the expert's grasp in
successes and failures, and the median distance of the policy's grasps and of the expert's to the
nearest grasp of the training demonstrations in STORE (a policy that goes where its training
demonstrations grasped sits nearer them than the test grasps do; docs/log/2026-12-21-19-where-5-demo-policies-go-and-translation-augmentation.md).

    mvpdata analyze grips --targets EVAL_DIR [EVAL_DIR ...] [--near-cm 4]

needs no expert eval but the simulator: each episode's scene is set up again under every
variation of its task (the scene is drawn from the seed alone, the variation picks the target)
and the expert's grasp of each taken; each episode's first close is counted by the target it
lies nearest (the instructed one or another) and whether within --near-cm of it, successes and
failures apart: a policy that closes on another variation's target is not reading the
instruction; one that closes far from every target is not finding it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mvpdata.core.files import write_figure


def read_results(folder: str | Path) -> dict[tuple[str, int], dict]:
    """(task, seed) -> the episode's record of an eval folder's results.jsonl."""
    path = Path(folder) / "results.jsonl"
    if not path.is_file():
        raise ValueError(f"{folder}: no results.jsonl (is it an eval folder?)")
    out = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                r = json.loads(line)
                out[(r["task"], int(r["seed"]))] = r
            except (ValueError, KeyError) as exc:
                raise ValueError(f"{path}: line {n} is not an episode record ({exc})") from None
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


def train_grasps(store: str | Path) -> dict[str, np.ndarray]:
    """task -> (N, 3) world positions (m) of the first closing action of each successful episode
    of a demos store (the grasps its demonstrations teach)."""
    from mvpdata import contract
    from mvpdata.store.common import check_schema, open_group_read, read_strings

    root = open_group_read(store, "demos store")
    check_schema(root, store, contract.DEMOS_SCHEMA, contract.DEMOS_SCHEMA_VERSION)
    action, ends = root["action"][:], root["keyframe_ends"][:]
    out: dict[str, list] = {}
    for e, meta in enumerate(json.loads(m) for m in read_strings(root["episodes"])):
        a = action[(ends[e - 1] if e else 0):ends[e]]
        g = grasp_index(a) if meta.get("success") else None
        if g is not None:
            out.setdefault(meta["task"], []).append(a[g, :3])
    return {t: np.asarray(v, dtype=float) for t, v in out.items()}


def tracking(expert: dict, evaluation: dict, grasps: dict[str, np.ndarray]) -> dict[str, dict]:
    """task -> {n (episodes whose policy and expert both closed), slope (3,) of the policy's
    first-close position on the expert's grasp per axis (nan where the expert's grasps spread less
    than 1 cm), expert_std_cm (3,), rms_cm (3,) (root mean square of the policy's miss per axis), success_cm / failure_cm (median distance to the expert's grasp; nan if
    none), to_train_cm (median distance of the policy's grasps to the nearest training grasp),
    expert_to_train_cm (the same for the expert's grasps)}."""
    rows: dict[str, list] = {}
    for key, r in sorted(evaluation.items()):
        if key not in expert:
            continue
        a = np.asarray(r.get("actions", []), dtype=float).reshape(-1, 9)
        ex = np.asarray(expert[key]["actions"], dtype=float)
        c, g = (grasp_index(a) if len(a) else None), grasp_index(ex)
        if c is not None and g is not None:
            rows.setdefault(key[0], []).append((a[c, :3], ex[g, :3], bool(r.get("success"))))
    out = {}
    for task, rr in rows.items():
        p = np.array([x[0] for x in rr])
        e = np.array([x[1] for x in rr])
        ok = np.array([x[2] for x in rr])
        pc, ec = p - p.mean(0), e - e.mean(0)
        var = (ec ** 2).sum(0)
        # an axis along which the grasps spread less than 1 cm gives a slope of noise, not a figure
        slope = np.where(e.std(0) >= 0.01, (pc * ec).sum(0) / np.maximum(var, 1e-12), np.nan)
        d = np.linalg.norm(p - e, axis=1) * 100.0
        med = lambda v: float(np.median(v)) if len(v) else float("nan")  # noqa: E731
        train = grasps.get(task)
        near = (lambda q: np.linalg.norm(q[:, None] - train[None], axis=2).min(1) * 100.0) if train is not None \
            else (lambda q: np.full(len(q), np.nan))
        out[task] = {"n": len(rr), "slope": slope.tolist(), "expert_std_cm": (e.std(0) * 100.0).tolist(),
                     "rms_cm": (np.sqrt(((p - e) ** 2).mean(0)) * 100.0).tolist(),
                     "success_cm": med(d[ok]), "failure_cm": med(d[~ok]), "to_train_cm": med(near(p)),
                     "expert_to_train_cm": med(near(e))}
    return out


def variation_grasps(task_name: str, seed: int) -> np.ndarray:
    """(V, 3) world positions (m) of the expert's first closing waypoint in episode seed's scene,
    one per variation of the task (the same scene, each variation's target)."""
    from mvpdata.sim.episode import setup_episode
    from mvpdata.sim.scene import make_scene
    from mvpdata.sim.tasks import get_task

    task, out = get_task(task_name), []
    for v in range(task.n_variations):
        scene = make_scene(robot_visuals="lowpoly")
        try:
            ep, _ = setup_episode(scene, task, seed, v)
            closing = [w[0] for w in task.expert(scene, ep) if not w[2]]
            out.append(np.asarray(closing[0], dtype=float) if closing else np.full(3, np.nan))
        finally:
            scene.close()
    return np.asarray(out)


def target_choices(evaluation: dict, grasps: dict, near_cm: float = 4.0) -> dict[str, dict[bool, dict[str, int]]]:
    """task -> success -> {"instructed", "instructed, far", "other", "other, far", "never"} ->
    episodes: each episode's first close by the variation's target it lies nearest (grasps:
    (task, seed) -> (V, 3), variation_grasps) and whether within near_cm of it."""
    out: dict[str, dict[bool, dict[str, int]]] = {}
    for key, r in sorted(evaluation.items()):
        a = np.asarray(r.get("actions", []), dtype=float).reshape(-1, 9)
        c = grasp_index(a) if len(a) else None
        if c is None:
            kind = "never"
        else:
            d = np.linalg.norm(grasps[key] - a[c, :3], axis=1) * 100.0
            j = int(np.nanargmin(d))
            kind = ("instructed" if j == int(r["variation"]) else "other") + ("" if d[j] <= near_cm else ", far")
        by = out.setdefault(key[0], {}).setdefault(bool(r.get("success")), {})
        by[kind] = by.get(kind, 0) + 1
    return out


def tracking_png(expert: dict, evals: list[tuple[str, dict]], grasps: dict[str, np.ndarray], path: str,
                 axis: int = 1) -> None:
    """One panel a task: the policy's first-close position against the expert's grasp along one
    world axis (cm), a series per eval, the diagonal (a grasp that follows the object) and the
    training demonstrations' grasps as ticks along the bottom."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({k[0] for _, ev in evals for k in ev})
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.6 * len(tasks), 4.2), dpi=100, squeeze=False)
    for ax, task in zip(axes[0], tasks):
        lo, hi = np.inf, -np.inf
        for name, ev in evals:
            pts = []
            for key, r in sorted(ev.items()):
                if key[0] != task or key not in expert:
                    continue
                a = np.asarray(r.get("actions", []), dtype=float).reshape(-1, 9)
                ex = np.asarray(expert[key]["actions"], dtype=float)
                c, g = (grasp_index(a) if len(a) else None), grasp_index(ex)
                if c is not None and g is not None:
                    pts.append((ex[g, axis] * 100.0, a[c, axis] * 100.0, bool(r.get("success"))))
            if not pts:
                continue
            e, q, ok = (np.array(v) for v in zip(*pts))
            sc = ax.scatter(e[ok], q[ok], s=16, label=f"{name} (success)")
            ax.scatter(e[~ok], q[~ok], s=16, facecolors="none", edgecolors=sc.get_facecolor()[0], label=f"{name} (failure)")
            lo, hi = min(lo, e.min(), q.min()), max(hi, e.max(), q.max())
        if task in grasps:
            t = grasps[task][:, axis] * 100.0
            ax.plot(t, np.full(len(t), lo - 1.0), "k|", ms=12, label="training grasps")
        ax.plot([lo, hi], [lo, hi], color="0.6", lw=1)
        ax.set_title(task, fontsize=9)
        ax.set_xlabel(f"expert's grasp, {'xyz'[axis]} (cm)")
        ax.set_ylabel(f"policy's first close, {'xyz'[axis]} (cm)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=min(3, len(labels)))
    fig.tight_layout(rect=(0, 0.05 * ((len(labels) + 2) // 3) + 0.02, 1, 1))
    write_figure(fig, path)
    print(f"wrote {path}")


def run(args) -> None:
    """The `mvpdata analyze grips` command: args holds its options (cli/analyze.py)."""
    if args.near_cm is None:
        args.near_cm = 4.0 if args.targets else 3.0
    if args.targets:
        near = args.near_cm
        print(f"first closes by the target they lie nearest: the instructed variation's or another's; far: over {near:g} cm")
        scenes: dict = {}
        for folder in args.folders:
            ev = read_results(folder)
            for key in ev:
                if key not in scenes:
                    scenes[key] = variation_grasps(*key)
            for task, by in target_choices(ev, scenes, near).items():
                for success, counts in sorted(by.items()):
                    text = ", ".join(f"{k}: {n}" for k, n in sorted(counts.items()))
                    print(f"{Path(folder).name[:48]:48s} {task:16s} {'success' if success else 'failure':8s} {text}")
        return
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
        raise ValueError("give the expert's eval folder and at least one eval folder")
    args.expert_eval, args.evals = args.folders[0], args.folders[1:]
    expert = read_results(args.expert_eval)
    if args.tracking:
        if not args.demos:
            raise ValueError("--tracking needs --demos STORE, the policy's training demonstrations")
        grasps = train_grasps(args.demos)
        print(f"the policy's first close against the expert's grasp ({args.expert_eval}); training grasps of {args.demos}")
        print(f"{'eval':64s} {'task':16s} {'n':>3s} {'slope x, y, z':>18s} {'expert std cm':>15s} "
              f"{'miss rms x, y, z cm':>19s} {'success cm':>10s} {'failure cm':>10s} {'to train cm':>11s} {'expert to train cm':>18s}")
        for folder in args.evals:
            for task, t in sorted(tracking(expert, read_results(folder), grasps).items()):
                sl = ", ".join("-" if v != v else f"{v:.2f}" for v in t["slope"])
                sd = ", ".join(f"{v:.1f}" for v in t["expert_std_cm"])
                rm = ", ".join(f"{v:.1f}" for v in t["rms_cm"])
                print(f"{Path(folder).name[:64]:64s} {task:16s} {t['n']:3d} {sl:>18s} {sd:>15s} {rm:>19s} {t['success_cm']:10.1f} "
                      f"{t['failure_cm']:10.1f} {t['to_train_cm']:11.1f} {t['expert_to_train_cm']:18.1f}")
        if args.png:
            tracking_png(expert, [(Path(f).name.removeprefix("eval-"), read_results(f)) for f in args.evals], grasps, args.png)
        return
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

