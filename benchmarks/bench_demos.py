"""collect-demos: expert success over 100 seeded episodes per task, demos per minute on 2 cores,
and where the time goes (simulation, rendering, writing); first, side by side, the four cameras
of one frame with the low-poly Panda against pybullet_data's full meshes. Run:

    python benchmarks/bench_demos.py [--episodes 100] [--tasks all]
    python benchmarks/bench_demos.py --episodes 25 --perturb all_mixed   # expert success only

With --perturb, only the expert's success under that COLOSSEUM factor is measured (simulation
only; factors that do not apply to a task are reported as such).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--tasks", default="all")
    ap.add_argument("--perturb", default=None)
    args = ap.parse_args()
    from mvpdata.configs.stages import DemoParams
    from mvpdata.sim.episode import episode_seed, run_episode
    from mvpdata.sim.tasks import TASKS, get_task
    from mvpdata.stages.collect_demos import collect_demos

    names = sorted(TASKS) if args.tasks == "all" else args.tasks.split(",")
    if args.perturb:
        from mvpdata.sim import perturb

        for name in names:
            task = get_task(name)
            try:
                perturb.factors_for(task, args.perturb)
            except ValueError as exc:
                print(f"{name}: {exc}")
                continue
            ok = sum(run_episode(task, episode_seed(0, "test", name, i % task.n_variations, i, 0), i % task.n_variations,
                                 render=False, perturb=args.perturb).success for i in range(args.episodes))
            print(f"{name}: expert success under {args.perturb}: {ok}/{args.episodes}")
        return
    from mvpdata.sim import cameras
    from mvpdata.sim.scene import make_scene

    rates = {}
    for visuals in ("full", "lowpoly", "full", "lowpoly"):
        scene = make_scene(robot_visuals=visuals)
        cameras.render_all(scene)
        t = time.perf_counter()
        for _ in range(20):
            cameras.render_all(scene)
        rates.setdefault(visuals, []).append((time.perf_counter() - t) / 20)
        scene.close()
    full, low = min(rates["full"]), min(rates["lowpoly"])
    print(f"four 128 x 128 cameras a frame: full meshes {full * 1e3:.0f} ms, low-poly {low * 1e3:.0f} ms: {full / low:.2f}x faster")
    for name in names:
        task = get_task(name)
        # expert success on first attempts (no retries), simulation only
        t = time.perf_counter()
        ok = 0
        for i in range(args.episodes):
            v = i % task.n_variations
            ok += run_episode(task, episode_seed(0, "train", name, v, i, 0), v, render=False).success
        sim = time.perf_counter() - t
        # one episode's rendering cost
        res_t = time.perf_counter()
        res = run_episode(task, episode_seed(0, "train", name, 0, 0, 0), 0)
        render_one = time.perf_counter() - res_t - sim / args.episodes
        # the whole stage, 2 workers; the episodes phase timed apart from writing the store
        import mvpdata.stages.collect_demos as stage

        phase = {}
        run_units = stage.run_units

        def timed_units(*a, **kw):
            t0 = time.perf_counter()
            try:
                return run_units(*a, **kw)
            finally:
                phase["episodes"] = time.perf_counter() - t0

        stage.run_units = timed_units
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            man = collect_demos([name], Path(tmp) / "d.zarr", params=DemoParams(episodes=args.episodes), workers=2,
                                progress=False)
            total = time.perf_counter() - t
        stage.run_units = run_units
        print(f"{name}: expert success {ok}/{args.episodes} on first attempts ({man['summary']['retries']} retries in the "
              f"stage); stage with 2 workers: {args.episodes} demos in {total / 60:.1f} min = "
              f"{args.episodes / total * 60:.1f} demos/min (episodes {phase['episodes']:.0f} s, writing the store "
              f"{total - phase['episodes']:.0f} s); per episode (1 core): simulation {sim / args.episodes:.2f} s, "
              f"rendering {len(res.camera_frames)} camera frames {render_one:.2f} s")


if __name__ == "__main__":
    main()
