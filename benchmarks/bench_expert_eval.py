"""An expert evaluation with and without the cameras, side by side in one process
(docs/benchmarks.md, "eval --expert").

    python benchmarks/bench_expert_eval.py [--episodes 2] [--tasks all]

The scripted expert reads the simulator's state, not the cameras, so `closed_loop` renders
nothing for it (ExpertActor.observes = False). The baseline is the same actor with observes =
True: the four 128 px cameras rendered at every step, as every actor's were before. The two
alternate episode by episode over the same plan (val split), so the machine's noise falls on both.
"""

from __future__ import annotations

import argparse
import time

from mvpdata.sim.plan import episode_plan
from mvpdata.sim.rollout import ExpertActor, closed_loop
from mvpdata.sim.tasks import TASKS


class LookingExpert(ExpertActor):
    observes = True


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=2, help="per task")
    ap.add_argument("--tasks", default="all", help="comma-separated, or all")
    a = ap.parse_args()
    tasks = sorted(TASKS) if a.tasks == "all" else a.tasks.split(",")
    wall = {"without cameras": 0.0, "with the cameras (baseline)": 0.0}
    ok = {k: 0 for k in wall}
    plan = episode_plan(tasks, a.episodes, 0, "val")
    for task, var, seed in plan:
        for name, cls in (("without cameras", ExpertActor), ("with the cameras (baseline)", LookingExpert)):
            actor = cls()
            t = time.perf_counter()
            o = closed_loop(task, seed, var, actor, on_setup=actor.on_setup)
            wall[name] += time.perf_counter() - t
            ok[name] += o.success
    n = len(plan)
    for name, s in wall.items():
        print(f"{name}: {n} episodes, {ok[name]} solved, {s / n:.2f} s an episode")
    base, new = wall["with the cameras (baseline)"], wall["without cameras"]
    print(f"speed-up: {base / new:.2f}x; an 18-task x 25-episode expert evaluation: "
          f"{new / n * 18 * 25 / 60:.1f} min (was {base / n * 18 * 25 / 60:.1f})")


if __name__ == "__main__":
    main()
