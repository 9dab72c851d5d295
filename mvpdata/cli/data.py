"""The data commands: point stores (build-objaverse, build-3dfront, build-scenes), demonstrations
(collect-demos, import-rlbench), views (render-views) and merging shards (merge). Their options
are generated from their settings (mvpdata.configs.commands)."""

from __future__ import annotations

from dataclasses import replace

import click

from mvpdata.cli.common import exit_if_none_ok, main, perturbation, reported_errors
from mvpdata.cli.options import settings_command
from mvpdata.configs import commands as C


@settings_command(main, "build-objaverse", C.BuildObjaverse)
def build_objaverse(a: C.BuildObjaverse) -> None:
    """Sample coloured point clouds with normals from a mesh corpus into a zarr store.

    Each object is loaded with every node transform, coloured as glTF defines it, sampled
    area-weighted, filtered for quality, and normalised into the RVT workspace. Kill it at any
    time and rerun the same command: it resumes."""
    from mvpdata.core.parallel import parse_shard
    from mvpdata.stages.build_points import build_points, select_objects

    with reported_errors():
        table = a.uids if a.uids is not None and a.uids.suffix == ".parquet" else None
        uids = [u.strip() for u in a.uids.read_text().splitlines() if u.strip()] if a.uids and not table else None
        lv = None if a.lvis is None else (() if a.lvis.strip() == "any" else
                                          tuple(c.strip() for c in a.lvis.split(",") if c.strip()))
        selection = replace(a.selection, lvis=lv, quality=str(a.quality.resolve()) if a.quality else None,
                            seed=a.params.seed)
        licenses = a.license.split(",") if a.license else None
        if a.select_to is not None:
            rep = select_objects(a.source, a.select_to, uids=uids, licenses=licenses, up=a.up, selection=selection,
                                 overwrite=a.how.overwrite)
            click.echo(f"{a.select_to}: {rep['objects']} objects selected; build them with --uids {a.select_to} "
                       "--shard I/N")
            return
        if a.out is None:
            raise ValueError("--out is required (unless --select-to writes a selection)")
        man = build_points(a.source, a.out, params=a.params, workers=a.how.workers, shard=parse_shard(a.shard), uids=uids,
                           licenses=licenses, up=a.up, download=a.download, max_failures=a.how.max_failures,
                           overwrite=a.how.overwrite, progress=not a.how.quiet, selection=selection,
                           selection_file=table)
    s = man["summary"]
    if man.get("selection"):
        sel = man["selection"]
        dropped = ", ".join(f"{k} {v}" for k, v in sel["dropped"].items() if v)
        click.echo(f"selected {sel['kept']} of {sel['considered']} annotated objects" + (f" (dropped: {dropped})" if dropped else ""))
    click.echo(f"{a.out}: {s['ok']} objects ok, {s['failed']} failed, {s['points']} points")
    exit_if_none_ok(a.out, s, "object")


@settings_command(main, "build-3dfront", C.Build3DFront)
def build_3dfront(a: C.Build3DFront) -> None:
    """Cut 3D-FRONT rooms into crops and sample them into a point store (as build-objaverse)."""
    from mvpdata.configs.stages import PointParams
    from mvpdata.core.parallel import parse_shard
    from mvpdata.sources import front3d
    from mvpdata.stages.build_points import build_points

    with reported_errors():
        kinds = a.crops.kinds()
        bad = [k for k in kinds if k not in front3d.ARCH_KINDS]
        if bad:
            raise ValueError(f"--arch: unknown kind(s) {bad}")
        c = a.crops
        items = front3d.items(a.front, a.future, crop=c.crop, crops_per_room=c.crops_per_room, arch=kinds,
                              crop_size=c.crop_size)
        params = PointParams(points=a.points, seed=a.seed, voxel_size=a.voxel_size, objects_per_shard=a.objects_per_shard)
        man = build_points(f"3dfront:{a.front}", a.out, params=params, workers=a.how.workers, shard=parse_shard(a.shard),
                           items=items,
                           source_info={"kind": "3d-front", "front": str(a.front.resolve()), "future": str(a.future.resolve()),
                                        "crop": c.crop, "crop_size": c.crop_size, "crops_per_room": c.crops_per_room,
                                        "arch": list(kinds)},
                           inputs=[a.front, a.future], max_failures=a.how.max_failures, overwrite=a.how.overwrite,
                           progress=not a.how.quiet, stage="build-3dfront")
    s = man["summary"]
    click.echo(f"{a.out}: {s['ok']} crops ok, {s['failed']} failed, {s['points']} points")
    exit_if_none_ok(a.out, s, "crop")


@settings_command(main, "build-scenes", C.BuildScenes)
def build_scenes(a: C.BuildScenes) -> None:
    """Fuse the camera point clouds of collected demonstrations into a point store (robot scenes)."""
    from mvpdata.configs.stages import PointParams
    from mvpdata.core.outputs import check_input
    from mvpdata.core.parallel import parse_shard
    from mvpdata.sources import scenes
    from mvpdata.stages.build_points import build_points

    with reported_errors():
        if a.every != "keyframe" and (not a.every.isdigit() or int(a.every) < 1):
            raise ValueError("--every takes 'keyframe' or a whole number of at least 1")
        check_input(a.demos, "demos store")
        items = scenes.items(a.demos, every=a.every)
        params = PointParams(points=a.points, seed=a.seed, objects_per_shard=a.objects_per_shard)
        man = build_points(f"demos:{a.demos}", a.out, params=params, workers=a.workers, items=items,
                           shard=parse_shard(a.shard),
                           source_info={"kind": "robot-scenes", "demos": str(a.demos.resolve()), "every": a.every},
                           inputs=[a.demos], overwrite=a.overwrite, progress=not a.quiet, stage="build-scenes")
    s = man["summary"]
    click.echo(f"{a.out}: {s['ok']} scenes ok, {s['failed']} failed, {s['points']} points")
    exit_if_none_ok(a.out, s, "scene")


@settings_command(main, "collect-demos", C.CollectDemos)
def collect_demos_cmd(a: C.CollectDemos) -> None:
    """Collect seeded expert demonstrations in pybullet into a demos store.

    The same command regenerates the same bytes, for any worker count."""
    from mvpdata.configs.indices import parse_names
    from mvpdata.core.parallel import parse_shard
    from mvpdata.sim.tasks import TASKS
    from mvpdata.stages.collect_demos import collect_demos

    with reported_errors():
        names = parse_names(a.tasks, TASKS)
        params = replace(a.params, perturb=perturbation(a.params.perturb))
        man = collect_demos(names, a.out, params=params, workers=a.workers, overwrite=a.overwrite, progress=not a.quiet,
                            skip_inapplicable=a.tasks.strip() == "all", shard=parse_shard(a.shard))
    s = man["summary"]
    for name, why in s.get("skipped_tasks", {}).items():
        click.echo(f"skipped {name}: {why}")
    click.echo(f"{a.out}: {s['ok']} episodes ok, {s['failed']} failed, {s['retries']} retries, {s['keyframes']} keyframes")
    exit_if_none_ok(a.out, s, "episode")


@settings_command(main, "import-rlbench", C.ImportRLBench)
def import_rlbench_cmd(a: C.ImportRLBench) -> None:
    """Import RLBench demonstrations (RLBench's generator, PerAct's, RVT's or COLOSSEUM's data:
    ROOT/<task>/variation<N>/episodes/episode<K>/ or ROOT/<task>/all_variations/episodes/...)
    into a demos store with collect-demos' schema. docs/rlbench.md."""
    from mvpdata.configs.indices import parse_names
    from mvpdata.core.manifest import manifest_records
    from mvpdata.stages.import_rlbench import import_rlbench

    with reported_errors():
        names = parse_names(a.tasks)
        man = import_rlbench(a.root, a.out, tasks=names, params=a.params, workers=a.workers, overwrite=a.overwrite,
                             progress=not a.quiet, follow_symlinks=a.follow_symlinks)
    s = man["summary"]
    for item in manifest_records(man, a.out, "items", columns=["uid", "status", "reason"]):
        if item["status"] != "ok":
            click.echo(f"left out {item['uid']}: {item['reason']}", err=True)
    if s.get("skipped_folders"):
        click.echo(f"{s['skipped_folders']} folders skipped (their reasons above)", err=True)
    click.echo(f"{a.out}: {s['ok']} episodes imported, {s['failed']} left out, {s['keyframes']} keyframes, "
               f"{s['camera_frames']} camera frames of {s['image_size']} px")


@settings_command(main, "merge", C.Merge)
def merge_cmd(a: C.Merge) -> None:
    """Join the N shards of one build (--shard I/N of build-objaverse, build-3dfront, build-scenes,
    render-views or collect-demos; paths or a quoted glob) into the store the same command writes
    on one machine, hash for hash. Refuses unfinished, damaged, missing or foreign shards."""
    from mvpdata.stages.merge import merge

    with reported_errors():
        man = merge(list(a.shards), a.out, overwrite=a.overwrite, progress=not a.quiet)
    s = man["summary"]
    what = ", ".join(f"{v} {k}" for k, v in s.items() if isinstance(v, int) and k in ("objects", "samples", "episodes", "ok", "failed"))
    click.echo(f"{a.out}: {man['stage']} store merged from {len(man['params']['merged_from'])} shards ({what})")


@settings_command(main, "render-views", C.RenderViews)
def render_views_cmd(a: C.RenderViews) -> None:
    """Render a point store into RVT's ten-channel virtual views (a views store).

    Each object is rendered --renders times under augmentation drawn from (seed, uid, k)."""
    from mvpdata.core.parallel import parse_shard
    from mvpdata.stages.render_views import render_views_stage

    with reported_errors():
        man = render_views_stage(a.points, a.out, params=a.params, workers=a.how.workers, scenes=a.scenes, limit=a.limit,
                                 overwrite=a.how.overwrite, progress=not a.how.quiet, max_failures=a.how.max_failures,
                                 shard=parse_shard(a.shard))
    s = man["summary"]
    click.echo(f"{a.out}: {s['ok']} samples ok, {s['failed']} failed")
    exit_if_none_ok(a.out, s, "sample")
