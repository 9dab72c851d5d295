"""Where does a policy's episode leave the expert's path? Eval's actions against the expert's keyframes.

    mvpdata analyze vs-expert EVAL_DIR DEMOS [--episodes 10] [--choice-cm 8]

EVAL_DIR: an eval run (its results.jsonl); DEMOS: the test-split demos of the same seeds
(`collect-demos --split test --episodes 10`: eval's first episodes per task). For each episode
found in both, the distance (cm) of the policy's k-th action from the expert's k-th keyframe,
(index by index: meaningful while the two run in step), and per task the share of episodes whose k-th action lies within
--choice-cm of the expert's (the next object is farther than that: a larger error is a wrong
object chosen, not an imprecise one). Prints one line per episode and the per-keyframe shares.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def expert_keyframes(demos: str) -> dict[tuple[str, int], np.ndarray]:
    """(task, seed) -> (K, 9) keyframe actions of every successful episode of a demos store."""
    import zarr

    from mvpdata.store.common import read_strings

    r = zarr.open_group(demos, mode="r")
    eps = [json.loads(s) for s in read_strings(r["episodes"])]
    ends, act = r["keyframe_ends"][:], r["action"][:]
    return {(m["task"], int(m["seed"])): act[(ends[e - 1] if e else 0):ends[e]]
            for e, m in enumerate(eps) if m.get("success")}


def compare(results: list[dict], expert: dict, episodes: int, choice_cm: float) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for task in sorted({r["task"] for r in results}):
        rows = [r for r in results if r["task"] == task and (task, int(r["seed"])) in expert][:episodes]
        errs = []
        for r in rows:
            ex, pa = expert[(task, int(r["seed"]))], np.asarray(r["actions"], np.float64)
            n = min(len(ex), len(pa))
            errs.append((r["success"], 100 * np.linalg.norm(pa[:n, :3] - ex[:n, :3], axis=1), len(ex)))
        k_max = max((e[2] for e in errs), default=0)
        within = [float(np.mean([len(e[1]) > k and e[1][k] < choice_cm for e in errs])) for k in range(k_max)]
        out[task] = {"episodes": errs, "within": within}
    return out


def run(a) -> None:
    """The `mvpdata analyze vs-expert` command: a holds its options (cli/analyze.py)."""
    results = [json.loads(line) for line in (Path(a.eval_dir) / "results.jsonl").read_text().splitlines() if line]
    table = compare(results, expert_keyframes(a.demos), a.episodes, a.choice_cm)
    for task, t in table.items():
        print(task)
        for ok, e, k in t["episodes"]:
            print(f"  {'success' if ok else 'failure'} ({k} keyframes): cm from the expert's k-th keyframe: "
                  + " ".join(f"{x:.1f}" for x in e))
        print(f"  share within {a.choice_cm:g} cm, keyframe by keyframe: " + " ".join(f"{x:.0%}" for x in t["within"]))

