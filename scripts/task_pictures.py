"""Pictures of the suite's tasks for docs/demos.md: one row a task, the front camera at each of
its expert's keyframes (--keyframes), or one picture a COLOSSEUM factor, a task a column, the
front camera at the episode's start (--factors).

    python scripts/task_pictures.py --keyframes --tasks reach_and_drag,stack_cups --out docs/img/tasks-new.png
    python scripts/task_pictures.py --factors --tasks reach_and_drag,stack_cups --out docs/img/factors-new.png

Episodes are seed 0 of the val split, variation 1 (mvpdata.sim.episode.episode_seed)."""

from __future__ import annotations

import argparse

import numpy as np
from PIL import Image, ImageDraw

from mvpdata.sim import cameras
from mvpdata.sim.episode import episode_seed, run_episode, setup_episode
from mvpdata.sim.scene import make_scene
from mvpdata.sim.tasks import get_task

PAD, TOP = 3, 14


def _label(img: Image.Image, xy, text: str) -> None:
    ImageDraw.Draw(img).text(xy, text, fill=(0, 0, 0))


def keyframe_sheet(tasks: list[str], size: int, variation: int = 1) -> Image.Image:
    rows = []
    for name in tasks:
        task = get_task(name)
        v = variation % task.n_variations
        res = run_episode(task, episode_seed(0, "val", name, v, 0, 0), v, camera_every=10 ** 6, image_size=size)
        at = {int(f): c for c, f in enumerate(res.camera_frames)}
        frames = [res.cams["rgb"][at[0], 0]] + [res.cams["rgb"][at[int(k)], 0] for k in res.keyframes]
        rows.append((f"{name}: {res.instruction} ({'success' if res.success else 'failed'})", frames))
    width = max(len(f) for _, f in rows) * (size + PAD) + PAD
    img = Image.new("RGB", (width, len(rows) * (size + TOP + PAD) + PAD), (255, 255, 255))
    for r, (title, frames) in enumerate(rows):
        y = PAD + r * (size + TOP + PAD)
        _label(img, (PAD, y), title + "   start, then keyframe 1, 2, ...")
        for c, f in enumerate(frames):
            img.paste(Image.fromarray(np.asarray(f)), (PAD + c * (size + PAD), y + TOP))
    return img


def factor_sheet(tasks: list[str], size: int, variation: int = 1) -> Image.Image:
    from mvpdata.sim import perturb

    factors = [None] + list(perturb.FACTORS)
    cells: dict = {}
    for name in tasks:
        task = get_task(name)
        v = variation % task.n_variations
        seed = episode_seed(0, "val", name, v, 0, 0)
        for f in factors:
            try:
                if f is not None:
                    perturb.factors_for(task, f)
            except ValueError:
                continue  # the factor does not apply to this task
            scene = make_scene()
            try:
                setup_episode(scene, task, seed, v, f)
                cells[(f, name)] = cameras.render_all(scene, size=size)["front"].rgb
            finally:
                scene.close()
    img = Image.new("RGB", (PAD + 90 + len(tasks) * (size + PAD), TOP + len(factors) * (size + PAD) + PAD),
                    (255, 255, 255))
    for c, name in enumerate(tasks):
        _label(img, (PAD + 90 + c * (size + PAD), 1), name[:18])
    for r, f in enumerate(factors):
        y = TOP + r * (size + PAD)
        _label(img, (PAD, y + size // 2), "none" if f is None else f)
        for c, name in enumerate(tasks):
            if (f, name) in cells:
                img.paste(Image.fromarray(np.asarray(cells[(f, name)])), (PAD + 90 + c * (size + PAD), y))
            else:
                _label(img, (PAD + 90 + c * (size + PAD) + 4, y + size // 2), "n/a")
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--keyframes", action="store_true")
    mode.add_argument("--factors", action="store_true")
    ap.add_argument("--tasks", required=True, help="comma-separated task names")
    ap.add_argument("--size", type=int, default=112, help="camera image size (px)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    tasks = [t.strip() for t in a.tasks.split(",") if t.strip()]
    img = keyframe_sheet(tasks, a.size) if a.keyframes else factor_sheet(tasks, a.size)
    img.save(a.out)
    print(f"wrote {a.out} ({img.size[0]} x {img.size[1]})")


if __name__ == "__main__":
    main()
