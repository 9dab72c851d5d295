"""What an evaluation episode costs, split into its parts (docs/benchmarks.md, "eval").

    python benchmarks/bench_eval.py [--episodes 3] [--tasks open_drawer,turn_tap,meat_off_grill | all]
                                    [--arch small] [--image-size 66] [--camera-size 128] [--threads 1]

Runs `mvpdata.stages.eval.closed_loop` exactly as `mvpdata eval` does, with an actor that does all of a
policy's work on every observation (fuse the four cameras into a cloud, render RVT's five virtual
views, the network's forward, decode its action) and then executes the scripted expert's action
instead, so the episodes move through the task as a good policy's would (a fresh network's
actions would end them early). Each part is timed where it is called, side by side in the same
episodes: scene set-up, the four 128 px cameras (pybullet's TinyRenderer), simulation (the
controller executing a keyframe), fusing, the virtual views, the network, decoding. Prints each
part's ms per step and share of the episode, and the parts' sum against the episode's wall time
(the rest: Python between them).

The same episodes run twice, side by side: with the floor rendered (the code before
sim.scene.hide_floor) and without it (eval's policy actor: cloud_only), and the clouds the policy
reads are compared. Then the network's forward alone at 1, 2, 4 and 8 rows (what `eval --batch`
shares among episodes), in ms a row, at --threads (1: what each of `eval --workers N`'s
processes has).
"""

from __future__ import annotations

import argparse
import hashlib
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
from mvpdata.policies.rvt.actor import PolicyActor
from mvpdata.policies.rvt.files import build_policy
from mvpdata.sim.plan import episode_plan
from mvpdata.sim.rollout import ExpertActor, closed_loop

TIMES: dict[str, float] = defaultdict(float)


def timed(name: str, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            TIMES[name] += time.perf_counter() - t
    return wrapper


class PolicyWorkExpertActs(ExpertActor):
    observes = True  # it does a policy's work on every observation, so the cameras render

    def __init__(self, policy: PolicyActor, cloud_only: bool):
        super().__init__()
        self.policy, self.cloud_only = policy, cloud_only

    def __call__(self, obs: dict, step: int) -> np.ndarray:
        out = self.policy(obs, step)  # all of a policy's work, timed by part
        assert out.shape == (9,)
        return super().__call__(obs, step)


CLOUDS: list[str] = []  # sha256 of each cloud the policy fused, in order


def fused(fn):
    def wrapper(*args, **kwargs):
        xyz, rgb = out = fn(*args, **kwargs)
        CLOUDS.append(hashlib.sha256(xyz.tobytes() + rgb.tobytes()).hexdigest())
        return out
    return wrapper


def forward_rows(model, image_size: int) -> dict[int, float]:
    """ms a row of the network's forward at 1, 2, 4 and 8 rows (best of 5 after a warm-up)."""
    out = {}
    for rows in (1, 2, 4, 8):
        img, prop, lang = torch.randn(rows, 5, 10, image_size, image_size), torch.randn(rows, 4), torch.randn(rows, 77, 512)
        with torch.no_grad():
            model(img, prop, lang)
            best = min(_time(lambda: model(img, prop, lang)) for _ in range(5))
        out[rows] = 1000 * best / rows
    return out


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=3, help="per task")
    ap.add_argument("--tasks", default="open_drawer,turn_tap,meat_off_grill", help="comma-separated, or all")
    ap.add_argument("--camera-size", type=int, default=128, help="the four cameras' size (px)")
    ap.add_argument("--arch", default="small")
    ap.add_argument("--image-size", type=int, default=66)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    mvpdata.sim.scene.make_scene = timed("scene set-up", mvpdata.sim.scene.make_scene)
    mvpdata.sim.episode.setup_episode = timed("scene set-up", mvpdata.sim.episode.setup_episode)
    mvpdata.sim.cameras.render_all = timed("cameras (4 x 128 px)", mvpdata.sim.cameras.render_all)
    mvpdata.sim.controller.execute = timed("simulation (execute a keyframe)", mvpdata.sim.controller.execute)
    mvpdata.policies.rvt.actor.actions.observation_cloud = fused(timed("fuse the cameras",
                                                                       mvpdata.ops.actions.observation_cloud))
    mvpdata.policies.rvt.actor.render_batch = timed("virtual views (5)", mvpdata.policies.rvt.actor.render_batch)
    mvpdata.policies.rvt.actor.decode_action = timed("decode", mvpdata.policies.rvt.actor.decode_action)
    model = build_policy(arch_config(a.arch, img_size=a.image_size)).eval()
    policy = PolicyActor(model, a.image_size, embed=timed("instruction embedding", context_embeddings))
    policy.model = timed("network forward", model)
    from mvpdata.sim.tasks import TASKS

    tasks = sorted(TASKS) if a.tasks == "all" else a.tasks.split(",")
    print(f"{torch.get_num_threads()} threads; {a.arch} at {a.image_size} px; cameras {a.camera_size} px; "
          f"{a.episodes} episodes a task")
    clouds = {}
    for label, cloud_only in (("floor rendered (before)", False), ("floor hidden (eval's policy actor)", True)):
        TIMES.clear()
        CLOUDS.clear()
        wall, steps, ok = 0.0, 0, 0
        for task, var, seed in episode_plan(tasks, a.episodes, 0, "val"):
            actor = PolicyWorkExpertActs(policy, cloud_only)
            t = time.perf_counter()
            o = closed_loop(task, seed, var, actor, on_setup=actor.on_setup, image_size=a.camera_size)
            wall += time.perf_counter() - t
            steps += o.steps
            ok += o.success
        clouds[cloud_only] = list(CLOUDS)
        n = a.episodes * len(tasks)
        print(f"\n{label}: {n} episodes ({ok} solved by the expert's actions), {steps} steps: {wall / n:.2f} s an "
              f"episode, {1000 * wall / steps:.0f} ms a step")
        print("| part | ms a step | share of the episode |")
        print("|---|---|---|")
        for name, s in sorted(TIMES.items(), key=lambda kv: -kv[1]):
            print(f"| {name} | {1000 * s / steps:.1f} | {100 * s / wall:.0f}% |")
        rest = wall - sum(TIMES.values())
        print(f"| the rest (Python between the parts) | {1000 * rest / steps:.1f} | {100 * rest / wall:.0f}% |")
    same = sum(x == y for x, y in zip(clouds[False], clouds[True]))
    print(f"\nclouds the policy read, floor rendered vs hidden: {same} of {len(clouds[False])} the same to the byte")
    rows = forward_rows(model, a.image_size)
    print(f"\nnetwork forward alone, {torch.get_num_threads()} threads: "
          + ", ".join(f"{r} rows {ms:.1f} ms a row" for r, ms in rows.items()))


if __name__ == "__main__":
    main()
