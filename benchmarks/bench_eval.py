"""What an evaluation episode costs, split into its parts (docs/benchmarks.md, "eval").

    python benchmarks/bench_eval.py [--episodes 3] [--tasks open_drawer,turn_tap,meat_off_grill | all]
                                    [--arch small] [--image-size 66] [--camera-size 128]

Runs `mvpdata.stages.eval.closed_loop` exactly as `mvpdata eval` does, with an actor that does all of a
policy's work on every observation (fuse the four cameras into a cloud, render RVT's five virtual
views, the network's forward, decode its action) and then executes the scripted expert's action
instead, so the episodes move through the task as a good policy's would (a fresh network's
actions would end them early). Each part is timed where it is called, side by side in the same
episodes: scene set-up, the four 128 px cameras (pybullet's TinyRenderer), simulation (the
controller executing a keyframe), fusing, the virtual views, the network, decoding. Prints each
part's ms per step and share of the episode, and the parts' sum against the episode's wall time
(the rest: Python between them).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np
import torch

import mvpdata.ops.actions
import mvpdata.policies.rvt.actor
import mvpdata.sim.cameras
import mvpdata.sim.controller
import mvpdata.sim.episode
import mvpdata.sim.scene
from mvpdata.configs.models import arch_config
from mvpdata.models.language import context_embeddings
from mvpdata.policies.rvt.files import build_policy
from mvpdata.stages import eval as ev

TIMES: dict[str, float] = defaultdict(float)


def timed(name: str, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            TIMES[name] += time.perf_counter() - t
    return wrapper


class PolicyWorkExpertActs(ev.ExpertActor):
    observes = True  # it does a policy's work on every observation, so the cameras render

    def __init__(self, policy: ev.PolicyActor):
        super().__init__()
        self.policy = policy

    def __call__(self, obs: dict, step: int) -> np.ndarray:
        out = self.policy(obs, step)  # all of a policy's work, timed by part
        assert out.shape == (9,)
        return super().__call__(obs, step)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=3, help="per task")
    ap.add_argument("--tasks", default="open_drawer,turn_tap,meat_off_grill", help="comma-separated, or all")
    ap.add_argument("--camera-size", type=int, default=128, help="the four cameras' size (px)")
    ap.add_argument("--arch", default="small")
    ap.add_argument("--image-size", type=int, default=66)
    a = ap.parse_args()
    mvpdata.sim.scene.make_scene = timed("scene set-up", mvpdata.sim.scene.make_scene)
    mvpdata.sim.episode.setup_episode = timed("scene set-up", mvpdata.sim.episode.setup_episode)
    mvpdata.sim.cameras.render_all = timed("cameras (4 x 128 px)", mvpdata.sim.cameras.render_all)
    mvpdata.sim.controller.execute = timed("simulation (execute a keyframe)", mvpdata.sim.controller.execute)
    mvpdata.ops.actions.observation_cloud = timed("fuse the cameras", mvpdata.ops.actions.observation_cloud)
    mvpdata.policies.rvt.actor.render_batch = timed("virtual views (5)", mvpdata.policies.rvt.actor.render_batch)
    ev.decode_action = timed("decode", ev.decode_action)
    model = build_policy(arch_config(a.arch, img_size=a.image_size))
    policy = ev.PolicyActor(model, a.image_size, embed=timed("instruction embedding", context_embeddings))
    policy.model = timed("network forward", model)
    from mvpdata.sim.tasks import TASKS

    tasks = sorted(TASKS) if a.tasks == "all" else a.tasks.split(",")
    print(f"{torch.get_num_threads()} threads; {a.arch} at {a.image_size} px; cameras {a.camera_size} px; "
          f"{a.episodes} episodes a task")
    wall, steps, ok = 0.0, 0, 0
    for task, var, seed in ev.episode_plan(tasks, a.episodes, 0, "val"):
        actor = PolicyWorkExpertActs(policy)
        t = time.perf_counter()
        o = ev.closed_loop(task, seed, var, actor, on_setup=actor.on_setup, image_size=a.camera_size)
        wall += time.perf_counter() - t
        steps += o.steps
        ok += o.success
    n = a.episodes * len(tasks)
    print(f"{n} episodes ({ok} solved by the expert's actions), {steps} steps: {wall / n:.2f} s an episode, "
          f"{1000 * wall / steps:.0f} ms a step")
    print("| part | ms a step | share of the episode |")
    print("|---|---|---|")
    for name, s in sorted(TIMES.items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {1000 * s / steps:.1f} | {100 * s / wall:.0f}% |")
    rest = wall - sum(TIMES.values())
    print(f"| the rest (Python between the parts) | {1000 * rest / steps:.1f} | {100 * rest / wall:.0f}% |")


if __name__ == "__main__":
    main()
