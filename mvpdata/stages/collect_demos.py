"""collect-demos: seeded expert demonstrations in pybullet -> a demos store + manifest.

Each episode's scene comes from a seed derived from (seed, split, task, variation, episode index,
attempt): the same command regenerates the same bytes, for any worker count. A failed expert
episode is retried with the next attempt's seed (up to max_retries) and the retries are counted.
Workers stage finished episodes as .npz files (atomically); the main process then writes the
store in episode order, so a kill loses at most the episodes in flight.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.configs.stages import DemoParams
from mvpdata.core.manifest import new_manifest
from mvpdata.core.outputs import finish_output, prepare_output
from mvpdata.core.parallel import run_units, slice_of
from mvpdata.store.demos import keyframe_actions, write_demos

STAGING = "_staging"


def _collect(unit: tuple) -> dict:
    """Worker: one episode (with retries), staged as an .npz."""
    uid, task_name, index, pdict, staging = unit
    from mvpdata.sim.episode import episode_seed, run_episode
    from mvpdata.sim.tasks import get_task

    p = DemoParams(**pdict)
    task = get_task(task_name)
    variation = index % task.n_variations
    errors = []
    for attempt in range(p.max_retries + 1):
        seed = episode_seed(p.seed, p.split, task_name, variation, index, attempt)
        res = run_episode(task, seed, variation, camera_every=p.camera_every, image_size=p.image_size,
                          robot_visuals=p.robot_visuals, perturb=p.perturb, detours=p.detours,
                          render_failed=False)  # a failed attempt's frames are not kept
        if res.success:
            break
        errors.append(res.error or "the expert did not succeed")
    if not res.success:  # a failed episode keeps its state and keyframes, no camera frames
        res.camera_frames = res.camera_frames[:0]
        res.cams = {k: v[:0] for k, v in res.cams.items()}
    arrays = {**{f"frame_{k}": v for k, v in res.frames.items()}, **{f"cam_{k}": v for k, v in res.cams.items()},
              "cam_frame": res.camera_frames, "keyframe": res.keyframes,
              "action": keyframe_actions(res.frames, res.keyframes)}
    tmp = Path(staging) / f".{uid:06d}.npz"
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, Path(staging) / f"{uid:06d}.npz")
    meta = {"task": task_name, "variation": variation, "index": index, "seed": seed, "instruction": res.instruction,
            "descriptions": list(res.descriptions), "success": res.success, "retries": attempt, "split": p.split, "perturbation": res.perturbation,
            "n_frames": int(len(res.frames["joints"])), "n_camera_frames": int(len(res.camera_frames)),
            "n_keyframes": int(len(res.keyframes))}
    if p.detours:
        meta["detours"] = res.detours
    if not res.success:
        meta["reason"] = f"{task_name} episode {index}: failed {attempt + 1} attempts: {errors[-1]}"
    return {"unit": uid, "meta": meta, "n_items": 1, "n_failed": int(not res.success)}


def collect_demos(tasks: list[str], out: str | Path, *, params: DemoParams = DemoParams(), workers: int = 1,
                  overwrite: bool = False, progress: bool = True, skip_inapplicable: bool = False,
                  shard: tuple[int, int] = (0, 1)) -> dict:
    """Collect demonstrations of tasks into a demos store (or resume, or find it up to date).

    shard (I, N): only the episodes "<task>/<index>" whose stable hash falls in slice I of N
    (mvpdata.core.parallel.slice_of); `mvpdata merge` puts the N shards together into the store one
    machine would have written.

    A perturbation that does not apply to a named task is an error before any work; with
    skip_inapplicable (what `--tasks all` means) such tasks are left out instead, and the
    manifest's summary says which and why."""
    import zarr

    from mvpdata.sim import cameras
    from mvpdata.sim import perturb as perturbations
    from mvpdata.sim.tasks import get_task

    out = Path(out)
    if params.episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {params.episodes}")
    if not tasks:
        raise ValueError("no tasks given")
    dup = sorted({t for t in tasks if list(tasks).count(t) > 1})
    if dup:
        raise ValueError(f"--tasks names {', '.join(dup)} more than once")
    factor = perturbations.parse(params.perturb)
    skipped: dict[str, str] = {}
    for t in tasks:
        task = get_task(t)  # unknown names fail here, before any work
        if factor is not None:
            try:
                perturbations.factors_for(task, factor)  # so does a factor that does not apply
            except ValueError as exc:
                if not skip_inapplicable:
                    raise
                skipped[t] = str(exc)
    tasks = [t for t in tasks if t not in skipped]
    if not tasks:
        raise ValueError(f"--perturb {factor} applies to none of the tasks: " + "; ".join(skipped.values()))
    pairs = [(t, i) for t in tasks for i in range(params.episodes) if slice_of(f"{t}/{i}", shard)]
    if not pairs:
        raise ValueError(f"--shard {shard[0]}/{shard[1]}: no episodes fall in this slice")
    units = [(u, t, i) for u, (t, i) in enumerate(pairs)]
    pdict = params.identity()
    from mvpdata.sim.tasks import SUITE_VERSION

    # the experts' version: demonstrations of another version are other data (a rerun collects again)
    identity = {**pdict, "tasks": list(tasks), "stage": "collect-demos", "suite": SUITE_VERSION}
    if shard != (0, 1):
        identity["shard"] = list(shard)
    done_man = prepare_output(out, identity, overwrite=overwrite, stage="collect-demos",
                              create=lambda: zarr.open_group(str(out), mode="w", zarr_format=3))
    if done_man is not None:
        return done_man
    staging = out / STAGING
    staging.mkdir(exist_ok=True)
    done = run_units(_collect, [(u, t, i, pdict, str(staging)) for u, t, i in units], ledger=out / contract.LEDGER_DIR,
                     workers=workers, desc="collect-demos", unit_size=lambda u: 1, progress=progress, start="spawn")
    metas = [done[u]["meta"] for u, _, _ in units]
    staged = [np.load(staging / f"{u:06d}.npz") for u, _, _ in units]

    root = zarr.open_group(str(out), mode="r+")
    outputs, totals = write_demos(root, staged, metas, cameras=list(cameras.CAMERAS), image_size=params.image_size)
    man = new_manifest("collect-demos", pdict, seed=params.seed, source={"kind": "pybullet", "tasks": list(tasks)})
    man["identity"] = identity
    man["outputs"] = outputs
    man["params"]["workers"] = workers
    man["params"]["suite"] = SUITE_VERSION
    if shard != (0, 1):
        man["params"]["shard"] = f"{shard[0]}/{shard[1]}"
    man["items"] = [dict(m, uid=f"{m['task']}/{m['index']}", status="ok" if m["success"] else "failed") for m in metas]
    ok = sum(m["success"] for m in metas)
    man["summary"] = {"episodes": len(metas), "ok": ok, "failed": len(metas) - ok,
                      "retries": sum(m["retries"] for m in metas), **totals, "skipped_tasks": skipped}
    import shutil

    shutil.rmtree(staging, ignore_errors=True)
    return finish_output(out, man)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit("use: mvpdata collect-demos")
