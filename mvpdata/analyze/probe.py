"""How far off is a policy, keyframe by keyframe, on demonstrations it did not train on?

    mvpdata analyze probe POLICY DEMOS [--batch 16] [--every K] [--switches]
    mvpdata analyze probe POLICY DEMOS --time

POLICY: a policy.pt (or policy-<step>.pt, or the run folder); DEMOS: a demos store, best one of
the test split (`collect-demos --split test`), whose seeds are eval's episodes. For every sample
(camera frame -> next keyframe) the policy predicts the action as eval decodes it, without
augmentation; printed per task: the translation error in cm (mean, median, share under 1 and 3
cm), the held-out translation cross-entropy (RVT's loss term), the rotation's angle to the
target's (degrees; share under 10), gripper and collision accuracy; the share over 8 cm (a wrong
object: the next jar, button or target is farther than that); and lang_tv, how much the
instruction matters: the total variation between the heatmaps under the sample's instruction and
under another instruction of its task (0: the policy ignores the words; 1: disjoint heatmaps);
and grip_prop, how much the gripper reads the proprioception: the share of gripper predictions
that change when the sample's proprioception is replaced by an episode's first (open, fingers
apart, step 0); switch_ok, the gripper's accuracy on the samples whose target gripper state differs
from the current one (the grasp and the release: 6% of the samples of the 5-demonstration
store; a policy that copies the current state is right on every other sample), and grasp_ok,
the same over the switches whose target is closed (the grasps alone); nan where a task has none. --switches probes those samples only. Offline, seconds per hundred samples:
a learning signal for comparing runs before the minutes a closed-loop eval takes.

--time asks what the gripper's grasp decision reads: the time step (the proprioception's last
input) or the images. Over the grasps (samples whose gripper is open and whose target is closed)
and the samples before a grasp (open, target open, at an earlier step), it prints per task the
share of "close" predictions with the sample's own time input and with only the time input moved:
a grasp moved to step 0 and to the step before its own, a pre-grasp sample moved to its task's
grasp step; and the same pooled over the tasks ("all tasks"). A decision locked to the time step
closes on the moved pre-grasp samples and not on the moved grasps; one read from the images keeps
its own answers when the time moves.
"""

from __future__ import annotations

import numpy as np
import torch

from mvpdata.models.rvt import split_feat
from mvpdata.policies.rvt.files import load_policy, policy_params
from mvpdata.policies.rvt.heads import decode_action, targets
from mvpdata.policies.rvt.inputs import collate, instruction_embedder, model_proprio, prepare_batch
from mvpdata.store.demos import proprio, time_input


def nanmean(a: np.ndarray) -> float:
    return float(np.nanmean(a)) if not np.isnan(a).all() else float("nan")


def is_switch(item: dict) -> bool:
    """Whether a sample's target gripper state (action[7]) differs from its current one (proprio[0])."""
    return (float(item["action"][7]) > 0.5) != (float(item["proprio"][0]) > 0.5)


def probe(policy: str, demos: str, batch: int = 16, every: int = 1, switches: bool = False) -> dict[str, dict]:
    from mvpdata.store.demos import open_demos

    model, info = load_policy(policy)
    params = policy_params(info)
    ds = open_demos(demos)
    by_task: dict[str, list[str]] = {}
    for e in ds.episodes:
        if e.get("success") and e["instruction"] not in by_task.setdefault(e["task"], []):
            by_task[e["task"]].append(e["instruction"])
    for v in by_task.values():
        v.sort()
    embed = instruction_embedder(params)

    def other(task: str, text: str) -> str:
        texts = by_task[task]
        return texts[(texts.index(text) + 1) % len(texts)]

    rows: dict[str, list] = {}
    with torch.no_grad():
        chosen = list(range(0, len(ds), every))
        if switches:
            chosen = [i for i in chosen if is_switch(ds[i])]
        for start in range(0, len(chosen), batch):
            idx = chosen[start:start + batch]
            items = [ds[i] for i in idx]
            b = collate(items)
            img, prop, lang, act = prepare_batch(b, 0, 0, params, "cpu", training=False)
            out = model(img, prop, lang)
            alt = model(img, prop, embed([other(it["task"], it["instruction"]) for it in items]).to(lang))
            start = model_proprio(torch.from_numpy(proprio(1.0, np.full(2, 0.04), 0)).to(prop).expand_as(prop),
                                  params.time_input)
            grip_start = split_feat(model(img, start, lang)["feat"])["grip"].argmax(-1)
            heat = torch.softmax(out["trans"].flatten(2).float(), -1)
            tv = 0.5 * (torch.softmax(alt["trans"].flatten(2).float(), -1) - heat).abs().sum(-1).mean(1)
            pred = decode_action(out)
            grip = split_feat(out["feat"])["grip"].argmax(-1)
            tgt = targets(act, params.image_size)
            logp = torch.log_softmax(out["trans"].flatten(2).float(), -1)
            ce = -(tgt["trans"].flatten(2) * logp).sum(-1).mean(1)
            qp = pred[:, 3:7] / np.linalg.norm(pred[:, 3:7], axis=1, keepdims=True)
            qt = act[:, 3:7].numpy() / np.linalg.norm(act[:, 3:7].numpy(), axis=1, keepdims=True)
            rot_deg = np.degrees(2 * np.arccos(np.clip(np.abs((qp * qt).sum(1)), 0, 1)))
            for k, i in enumerate(idx):
                task = items[k]["task"]
                rows.setdefault(task, []).append([np.linalg.norm(pred[k, :3] - act[k, :3].numpy()) * 100, ce[k].item(),
                                                  float(rot_deg[k]), float(pred[k, 7] == tgt["grip"][k].item()),
                                                  float(pred[k, 8] == tgt["collide"][k].item()), tv[k].item(),
                                                  float(grip_start[k].item() != grip[k].item()),
                                                  float(pred[k, 7] == tgt["grip"][k].item()) if is_switch(items[k]) else np.nan,
                                                  float(pred[k, 7] == tgt["grip"][k].item())
                                                  if is_switch(items[k]) and float(items[k]["action"][7]) < 0.5 else np.nan])
    table = {}
    for task, r in sorted(rows.items()):
        a = np.array(r)
        table[task] = {"samples": len(a), "trans_cm_mean": a[:, 0].mean(), "trans_cm_median": float(np.median(a[:, 0])),
                       "under_1cm": (a[:, 0] < 1).mean(), "under_3cm": (a[:, 0] < 3).mean(), "over_8cm": (a[:, 0] > 8).mean(), "trans_ce": a[:, 1].mean(),
                       "rot_deg_mean": a[:, 2].mean(), "rot_under_10deg": (a[:, 2] < 10).mean(), "grip_ok": a[:, 3].mean(), "collide_ok": a[:, 4].mean(),
                       "lang_tv": a[:, 5].mean(), "grip_prop": a[:, 6].mean(),
                       "switch_ok": nanmean(a[:, 7]), "grasp_ok": nanmean(a[:, 8])}
    return table


def time_probe(policy: str, demos: str, batch: int = 16) -> dict[str, dict]:
    """Per task: the grasp decision with the sample's own time input and with the time moved (--time)."""
    from mvpdata.store.demos import open_demos

    model, info = load_policy(policy)
    params = policy_params(info)
    ds = open_demos(demos)
    meta = [(i, info["task"], info["step"], info["open"], info["target_open"])
            for i, info in ((i, ds.sample_info(i)) for i in range(len(ds)))]
    grasp_step = {}
    for _, task, step, was_open, want_open in meta:
        if was_open and not want_open:
            grasp_step.setdefault(task, []).append(step)
    grasp_step = {t: int(np.median(v)) for t, v in grasp_step.items()}
    grasps = [m for m in meta if m[3] and not m[4]]
    before = [m for m in meta if m[3] and m[4] and m[1] in grasp_step and m[2] < grasp_step[m[1]]]

    def closes(chosen: list, moves: list) -> dict[str, dict[str, list[float]]]:
        """For each move (name, function of the sample's step -> the step put in): 1 where it closes."""
        got: dict[str, dict[str, list[float]]] = {}
        with torch.no_grad():
            for start in range(0, len(chosen), batch):
                part = chosen[start:start + batch]
                items = [ds[m[0]] for m in part]
                img, prop, lang, _ = prepare_batch(collate(items), 0, 0, params, "cpu", training=False)
                for name, to_step in moves:
                    moved = prop.clone()
                    for k, m in enumerate(part):
                        moved[k, 3] = time_input(to_step(m))
                    moved = model_proprio(moved, params.time_input)  # a --no-time policy never sees a time
                    grip = split_feat(model(img, moved, lang)["feat"])["grip"].argmax(-1)
                    for k, m in enumerate(part):  # grip class 1 is "open" (mvpdata.train.policy.targets)
                        got.setdefault(m[1], {}).setdefault(name, []).append(float(grip[k].item() == 0))
        return got

    g = closes(grasps, [("grasp_own", lambda m: m[2]), ("grasp_at_0", lambda m: 0), ("grasp_step_before", lambda m: m[2] - 1)])
    b = closes(before, [("before_own", lambda m: m[2]), ("before_at_grasp", lambda m: grasp_step[m[1]])])
    pooled = {src_key: {name: [x for per in src.values() for x in per.get(name, [])] for name in names}
              for src_key, src, names in (("g", g, ("grasp_own", "grasp_at_0", "grasp_step_before")),
                                          ("b", b, ("before_own", "before_at_grasp")))}
    table = {}
    for task, gt, bt in [(t, g.get(t, {}), b.get(t, {})) for t in sorted(set(g) | set(b))] + [("all tasks", pooled["g"], pooled["b"])]:
        row = {"grasps": len(gt.get("grasp_own", [])), "before": len(bt.get("before_own", []))}
        for name, v in (*gt.items(), *bt.items()):
            if v:
                row[name] = float(np.mean(v))
        table[task] = row
    return table


def run(a) -> None:
    """The `mvpdata analyze probe` command: a holds its options (cli/analyze.py)."""
    if a.time:
        table = time_probe(a.policy, a.demos, a.batch)
        cols = ["grasps", "grasp_own", "grasp_at_0", "grasp_step_before", "before", "before_own", "before_at_grasp"]
        print("task".ljust(30) + "".join(c.rjust(19) for c in cols))
        for task, row in table.items():
            print(task.ljust(30) + "".join((f"{row.get(c, 0):19d}" if c in ("grasps", "before") else f"{row.get(c, float('nan')):19.3f}")
                                          for c in cols))
        return
    table = probe(a.policy, a.demos, a.batch, a.every, a.switches)
    cols = ["samples", "trans_cm_mean", "trans_cm_median", "under_1cm", "under_3cm", "over_8cm", "trans_ce", "rot_deg_mean",
            "rot_under_10deg", "grip_ok", "collide_ok", "lang_tv", "grip_prop", "switch_ok", "grasp_ok"]
    print("task".ljust(30) + "".join(c.rjust(16) for c in cols))
    for task, row in table.items():
        print(task.ljust(30) + "".join((f"{row[c]:16d}" if c == "samples" else f"{row[c]:16.3f}") for c in cols))

