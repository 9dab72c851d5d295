"""The data commands: point stores (build-objaverse, build-3dfront, build-scenes), demonstrations
(collect-demos, import-rlbench), views (render-views) and merging shards (merge)."""

from __future__ import annotations

from pathlib import Path

import click

from mvpdata import contract
from mvpdata.cli.common import defaults, exit_if_none_ok, main, overwrite_option, perturb_value, quiet_option, reported_errors
from mvpdata.config import (DemoParams, ExportParams, ImportParams, MaeConfig,
                            MaeParams, PointParams, PolicyParams, TrainConfig, ViewParams)

#: the defaults every option below shows and passes on: read from the settings, never restated
_TC, _MAE, _MP, _PP = (defaults(c) for c in (TrainConfig, MaeConfig, MaeParams, PolicyParams))
_PT, _VP, _DP, _IP, _EP = (defaults(c) for c in (PointParams, ViewParams, DemoParams, ImportParams, ExportParams))



@main.command("build-objaverse")
@click.option("--source", required=True, help="builtin:pybullet, an Objaverse download root, or a folder of meshes.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Output zarr store (a folder).")
@click.option("--points", default=_PT.points, show_default=True, type=click.IntRange(min=1), help="Points sampled per object.")
@click.option("--seed", default=_PT.seed, show_default=True)
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=0), help="Worker processes (the output does not depend on it).")
@click.option("--shard", default=None, help="Build only slice I of N (I/N, I counting from 0: 0 <= I < N), e.g. for cluster array jobs.")
@click.option("--uids", "uids_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="A file with one uid per line: build only these.")
@click.option("--license", "licenses", default=None, help="Comma-separated Objaverse licences to keep (e.g. by,by-sa,cc0).")
@click.option("--up", type=click.Choice(["auto", "y", "z"]), default="auto", show_default=True,
              help="Up axis of mesh files (auto: y for glTF/GLB, z otherwise). Objaverse is y-up.")
@click.option("--download", is_flag=True, help="Fetch --uids missing from an Objaverse root through the objaverse package.")
@click.option("--fill", default=_PT.fill, show_default=True, type=click.FloatRange(min=0, min_open=True, max=1), help="Longest side of an object as a fraction of the 1 m workspace.")
@click.option("--random-yaw", is_flag=True, help="Rotate each object by a random yaw drawn from (seed, uid).")
@click.option("--scale-jitter", default=_PT.scale_jitter, show_default=True, type=click.FloatRange(min=0, max=1, max_open=True), help="Scale each object by U(1-j, 1+j), drawn from (seed, uid).")
@click.option("--voxel-size", default=_PT.voxel_size, type=click.FloatRange(min=0, min_open=True), help="Open3D voxel down-sampling, in metres (after normalising).")
@click.option("--min-faces", default=_PT.min_faces, show_default=True, type=click.IntRange(min=1), help="Reject objects with fewer triangles.")
@click.option("--max-faces", default=_PT.max_faces, show_default=True, type=click.IntRange(min=1), help="Reject objects with more triangles.")
@click.option("--require-texture", is_flag=True, help="Reject objects without a texture.")
@click.option("--objects-per-shard", default=_PT.objects_per_shard, show_default=True, type=click.IntRange(min=1), help="Objects per zarr shard (one worker task).")
@click.option("--min-face-count", default=None, type=click.IntRange(min=0), help="Objaverse: keep objects annotated with at least this many faces.")
@click.option("--max-face-count", default=None, type=click.IntRange(min=0), help="Objaverse: ... at most this many faces.")
@click.option("--min-vertex-count", default=None, type=click.IntRange(min=0), help="Objaverse: ... at least this many vertices.")
@click.option("--max-vertex-count", default=None, type=click.IntRange(min=0), help="Objaverse: ... at most this many vertices.")
@click.option("--min-likes", default=None, type=click.IntRange(min=0), help="Objaverse: keep objects with at least this many likes.")
@click.option("--min-views", default=None, type=click.IntRange(min=0), help="Objaverse: ... at least this many views.")
@click.option("--staff-picks", is_flag=True, help="Objaverse: keep only Sketchfab staff picks.")
@click.option("--lvis", default=None, help="Objaverse: keep objects in these LVIS categories (comma-separated), or 'any'.")
@click.option("--quality", default=None, type=click.Path(exists=True, dir_okay=False),
              help="A CSV or parquet file of uid and score (e.g. Objaverse++'s quality scores).")
@click.option("--min-quality", default=None, type=float, help="Keep objects whose --quality score is at least this.")
@click.option("--limit", default=None, type=click.IntRange(min=1),
              help="Then keep this many, drawn with --seed from what the other rules kept (the paper: 200K, or 18K).")
@click.option("--max-failures", default=None, type=click.IntRange(min=0), help="Stop once more objects than this have failed.")
@overwrite_option
@quiet_option
def build_objaverse(source, out, points, seed, workers, shard, uids_file, licenses, up, download, fill, random_yaw,
                    scale_jitter, voxel_size, min_faces, max_faces, require_texture, objects_per_shard,
                    min_face_count, max_face_count, min_vertex_count, max_vertex_count, min_likes, min_views,
                    staff_picks, lvis, quality, min_quality, limit, max_failures, overwrite, quiet):
    """Sample coloured point clouds with normals from a mesh corpus into a zarr store.

    Each object is loaded with every node transform, coloured as glTF defines it, sampled
    area-weighted, filtered for quality, and normalised into the RVT workspace. Kill it at any
    time and rerun the same command: it resumes."""
    from mvpdata.core.parallel import parse_shard
    from mvpdata.config import PointParams
    from mvpdata.stages.build_points import build_points

    with reported_errors():
        uids = [u.strip() for u in uids_file.read_text().splitlines() if u.strip()] if uids_file else None
        params = PointParams(points=points, seed=seed, fill=fill, random_yaw=random_yaw, scale_jitter=scale_jitter,
                             voxel_size=voxel_size, min_faces=min_faces, max_faces=max_faces,
                             require_texture=require_texture, objects_per_shard=objects_per_shard)
        from mvpdata.sources.objaverse import Selection

        lv = None if lvis is None else (() if lvis.strip() == "any" else tuple(c.strip() for c in lvis.split(",") if c.strip()))
        selection = Selection(min_faces=min_face_count, max_faces=max_face_count, min_vertices=min_vertex_count,
                              max_vertices=max_vertex_count, min_likes=min_likes, min_views=min_views,
                              staff_picks=staff_picks, lvis=lv, quality=str(Path(quality).resolve()) if quality else None,
                              min_quality=min_quality, limit=limit, seed=seed)
        man = build_points(source, out, params=params, workers=workers, shard=parse_shard(shard), uids=uids,
                           licenses=licenses.split(",") if licenses else None, up=up, download=download,
                           max_failures=max_failures, overwrite=overwrite, progress=not quiet, selection=selection)
    s = man["summary"]
    if man.get("selection"):
        sel = man["selection"]
        dropped = ", ".join(f"{k} {v}" for k, v in sel["dropped"].items() if v)
        click.echo(f"selected {sel['kept']} of {sel['considered']} annotated objects" + (f" (dropped: {dropped})" if dropped else ""))
    click.echo(f"{out}: {s['ok']} objects ok, {s['failed']} failed, {s['points']} points")
    exit_if_none_ok(out, s, "object")


@main.command("build-3dfront")
@click.option("--front", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Folder of 3D-FRONT house JSON files.")
@click.option("--future", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="The 3D-FUTURE-model folder (<jid>/raw_model.obj).")
@click.option("--out", required=True, type=click.Path(path_type=Path))
@click.option("--points", default=_PT.points, show_default=True, type=click.IntRange(min=1))
@click.option("--crop", type=click.Choice(["furniture", "random", "room"]), default="furniture", show_default=True,
              help="furniture: a cube around each furniture item; random: --crops-per-room random cubes; room: the whole room.")
@click.option("--crop-size", default=1.0, show_default=True, type=click.FloatRange(min=0, min_open=True), help="Side of a crop cube in metres (mapped onto the 1 m workspace).")
@click.option("--crops-per-room", default=4, show_default=True, type=click.IntRange(min=1))
@click.option("--arch", default="floor,wall", show_default=True,
              help="Architecture kinds to keep: any of floor, wall, ceiling, other (or 'none').")
@click.option("--seed", default=_PT.seed, show_default=True)
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=0))
@click.option("--shard", default=None, help="Build only slice I of N (I/N, I counting from 0: 0 <= I < N).")
@click.option("--voxel-size", default=_PT.voxel_size, type=click.FloatRange(min=0, min_open=True))
@click.option("--objects-per-shard", default=_PT.objects_per_shard, show_default=True, type=click.IntRange(min=1))
@click.option("--max-failures", default=None, type=click.IntRange(min=0))
@overwrite_option
@quiet_option
def build_3dfront(front, future, out, points, crop, crop_size, crops_per_room, arch, seed, workers, shard, voxel_size,
                  objects_per_shard, max_failures, overwrite, quiet):
    """Cut 3D-FRONT rooms into crops and sample them into a point store (as build-objaverse)."""
    from mvpdata.core.parallel import parse_shard
    from mvpdata.sources import front3d
    from mvpdata.config import PointParams
    from mvpdata.stages.build_points import build_points

    with reported_errors():
        kinds = () if arch == "none" else tuple(a.strip() for a in arch.split(","))
        bad = [k for k in kinds if k not in front3d.ARCH_KINDS]
        if bad:
            raise ValueError(f"--arch: unknown kind(s) {bad}")
        items = front3d.items(front, future, crop=crop, crops_per_room=crops_per_room, arch=kinds, crop_size=crop_size)
        params = PointParams(points=points, seed=seed, voxel_size=voxel_size, objects_per_shard=objects_per_shard)
        source = f"3dfront:{front}"
        man = build_points(source, out, params=params, workers=workers, shard=parse_shard(shard), items=items,
                           source_info={"kind": "3d-front", "front": str(front.resolve()), "future": str(future.resolve()),
                                        "crop": crop, "crop_size": crop_size, "crops_per_room": crops_per_room,
                                        "arch": list(kinds)},
                           inputs=[front, future], max_failures=max_failures, overwrite=overwrite, progress=not quiet, stage="build-3dfront")
    s = man["summary"]
    click.echo(f"{out}: {s['ok']} crops ok, {s['failed']} failed, {s['points']} points")
    exit_if_none_ok(out, s, "crop")


@main.command("build-scenes")
@click.option("--demos", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A demos store written by collect-demos.")
@click.option("--out", required=True, type=click.Path(path_type=Path))
@click.option("--points", default=_PT.points, show_default=True, type=click.IntRange(min=1))
@click.option("--every", default="keyframe", show_default=True,
              help="'keyframe': one sample per keyframe; N: every Nth camera frame.")
@click.option("--seed", default=_PT.seed, show_default=True)
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=0))
@click.option("--objects-per-shard", default=_PT.objects_per_shard, show_default=True, type=click.IntRange(min=1))
@click.option("--shard", default=None, help="Build only slice I of N (I/N, I counting from 0: 0 <= I < N) of the scenes; `mvpdata merge` joins them.")
@overwrite_option
@quiet_option
def build_scenes(demos, out, points, every, seed, workers, objects_per_shard, shard, overwrite, quiet):
    """Fuse the camera point clouds of collected demonstrations into a point store (robot scenes)."""
    from mvpdata.sources import scenes
    from mvpdata.config import PointParams
    from mvpdata.stages.build_points import build_points

    with reported_errors():
        from mvpdata.core.outputs import check_input

        if every != "keyframe" and (not every.isdigit() or int(every) < 1):
            raise ValueError("--every takes 'keyframe' or a whole number of at least 1")
        check_input(demos, "demos store")
        items = scenes.items(demos, every=every)
        params = PointParams(points=points, seed=seed, objects_per_shard=objects_per_shard)
        from mvpdata.core.parallel import parse_shard

        man = build_points(f"demos:{demos}", out, params=params, workers=workers, items=items, shard=parse_shard(shard),
                           source_info={"kind": "robot-scenes", "demos": str(demos.resolve()), "every": every},
                           inputs=[demos], overwrite=overwrite, progress=not quiet, stage="build-scenes")
    s = man["summary"]
    click.echo(f"{out}: {s['ok']} scenes ok, {s['failed']} failed, {s['points']} points")
    exit_if_none_ok(out, s, "scene")


@main.command("collect-demos")
@click.option("--tasks", required=True, help="Comma-separated RLBench task names, or 'all'.")
@click.option("--episodes", default=_DP.episodes, show_default=True, type=click.IntRange(min=1), help="Episodes per task.")
@click.option("--out", required=True, type=click.Path(path_type=Path))
@click.option("--seed", default=_DP.seed, show_default=True)
@click.option("--split", default=_DP.split, show_default=True, type=click.Choice(list(contract.SPLITS)),
              help="train, val or test: each derives its own episode seeds (demonstrations train on train).")
@click.option("--camera-every", default=_DP.camera_every, show_default=True, type=click.IntRange(min=1), help="Render the cameras every Nth frame (and at keyframes).")
@click.option("--max-retries", default=_DP.max_retries, show_default=True, type=click.IntRange(min=0), help="Retries of a failed expert episode, with the next seed.")
@click.option("--perturb", default=_DP.perturb, callback=perturb_value,
              help="A COLOSSEUM factor (mo_color, ro_color, mo_texture, ro_texture, mo_size, ro_size, light_color, "
                   "table_color, table_texture, distractor, background_texture, camera_pose) or all_mixed.")
@click.option("--robot-visuals", type=click.Choice(["lowpoly", "full"]), default=_DP.robot_visuals, show_default=True,
              help="The Panda's visual meshes in camera images: decimated (faster frames) or pybullet_data's.")
@click.option("--detours", default=_DP.detours, show_default=True, type=click.IntRange(min=0),
              help="The expert first makes 0 to N extra waypoints (drawn per episode), so that its grasp's keyframe "
                   "index varies: the time input stops telling when to grasp. The scenes are unchanged.")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=0))
@click.option("--shard", default=None, help="Collect only slice I of N (I/N, I counting from 0: 0 <= I < N) of the tasks x episodes; `mvpdata merge` joins them.")
@overwrite_option
@quiet_option
def collect_demos_cmd(tasks, episodes, out, seed, split, camera_every, max_retries, perturb, robot_visuals, detours,
                      workers, shard, overwrite, quiet):
    """Collect seeded expert demonstrations in pybullet into a demos store.

    The same command regenerates the same bytes, for any worker count."""
    from mvpdata.sim.tasks import TASKS
    from mvpdata.config import DemoParams
    from mvpdata.stages.collect_demos import collect_demos

    with reported_errors():
        names = sorted(TASKS) if tasks == "all" else [t.strip() for t in tasks.split(",") if t.strip()]
        params = DemoParams(episodes=episodes, seed=seed, split=split, camera_every=camera_every, max_retries=max_retries,
                            perturb=perturb, robot_visuals=robot_visuals, detours=detours)
        from mvpdata.core.parallel import parse_shard

        man = collect_demos(names, out, params=params, workers=workers, overwrite=overwrite, progress=not quiet,
                            skip_inapplicable=tasks == "all", shard=parse_shard(shard))
    s = man["summary"]
    for name, why in s.get("skipped_tasks", {}).items():
        click.echo(f"skipped {name}: {why}")
    click.echo(f"{out}: {s['ok']} episodes ok, {s['failed']} failed, {s['retries']} retries, {s['keyframes']} keyframes")
    exit_if_none_ok(out, s, "episode")


@main.command("import-rlbench")
@click.argument("root", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Output demos store (a folder).")
@click.option("--tasks", default=None, help="Comma-separated task folders to import [all under ROOT].")
@click.option("--cameras", default=",".join(_IP.cameras), show_default=True,
              help="Comma-separated RLBench cameras to keep, in store order (RLBench's: front, left_shoulder, "
                   "right_shoulder, wrist, overhead).")
@click.option("--camera-every", default=_IP.camera_every, show_default=True, type=click.IntRange(min=1),
              help="Keep the cameras of every Nth frame (and of every keyframe); RLBench records all.")
@click.option("--seed", default=_IP.seed, show_default=True, help="Picks each episode's instruction among its variation's.")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=0))
@click.option("--follow-symlinks", is_flag=True,
              help="Read files that links in ROOT lead to outside it (by default such an episode is left out).")
@overwrite_option
@quiet_option
def import_rlbench_cmd(root, out, tasks, cameras, camera_every, seed, workers, follow_symlinks, overwrite, quiet):
    """Import RLBench demonstrations (RLBench's generator, PerAct's, RVT's or COLOSSEUM's data:
    ROOT/<task>/variation<N>/episodes/episode<K>/ or ROOT/<task>/all_variations/episodes/...)
    into a demos store with collect-demos' schema. docs/rlbench.md."""
    from mvpdata.config import ImportParams
    from mvpdata.stages.import_rlbench import import_rlbench

    with reported_errors():
        names = [t.strip() for t in tasks.split(",") if t.strip()] if tasks else None
        params = ImportParams(cameras=tuple(c.strip() for c in cameras.split(",") if c.strip()),
                              camera_every=camera_every, seed=seed)
        man = import_rlbench(root, out, tasks=names, params=params, workers=workers, overwrite=overwrite,
                             progress=not quiet, follow_symlinks=follow_symlinks)
    s = man["summary"]
    for item in man["items"]:
        if item["status"] != "ok":
            click.echo(f"left out {item['uid']}: {item['reason']}", err=True)
    if s.get("skipped_folders"):
        click.echo(f"{s['skipped_folders']} folders skipped (their reasons above)", err=True)
    click.echo(f"{out}: {s['ok']} episodes imported, {s['failed']} left out, {s['keyframes']} keyframes, "
               f"{s['camera_frames']} camera frames of {s['image_size']} px")


@main.command("merge")
@click.argument("shards", nargs=-1, required=True)
@click.option("--out", required=True, type=click.Path(path_type=Path), help="The merged store.")
@overwrite_option
@quiet_option
def merge_cmd(shards, out, overwrite, quiet):
    """Join the N shards of one build (--shard I/N of build-objaverse, build-3dfront, build-scenes,
    render-views or collect-demos; paths or a quoted glob) into the store the same command writes
    on one machine, hash for hash. Refuses unfinished, damaged, missing or foreign shards."""
    from mvpdata.stages.merge import merge

    with reported_errors():
        man = merge(list(shards), out, overwrite=overwrite, progress=not quiet)
    s = man["summary"]
    what = ", ".join(f"{v} {k}" for k, v in s.items() if isinstance(v, int) and k in ("objects", "samples", "episodes", "ok", "failed"))
    click.echo(f"{out}: {man['stage']} store merged from {len(man['params']['merged_from'])} shards ({what})")


@main.command("render-views")
@click.option("--points", "points", required=True, help="A point store: a folder, or a URL fsspec opens (s3://...).")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Output views store (a folder).")
@click.option("--image-size", default=_VP.image_size, show_default=True, type=click.IntRange(min=1), help="Pixels per side (RVT-1: 220).")
@click.option("--views", default=",".join(_VP.views), show_default=True,
              help="Comma-separated views, in tensor order.")
@click.option("--renders", default=_VP.renders, show_default=True, type=click.IntRange(min=1), help="Augmented renders per object (or scene).")
@click.option("--objects-per-scene", default=_VP.objects_per_scene, show_default=True, type=click.IntRange(min=1),
              help="M > 1 places M objects on a table plane per sample (tabletop-like).")
@click.option("--scenes", default=None, type=click.IntRange(min=1), help="Number of scenes (default: objects / M).")
@click.option("--scale-min", default=_VP.scale_min, show_default=True, type=click.FloatRange(min=0, min_open=True), help="Object scale augmentation, lower end.")
@click.option("--scale-max", default=_VP.scale_max, show_default=True, type=click.FloatRange(min=0, min_open=True), help="Object scale augmentation, upper end.")
@click.option("--no-yaw", is_flag=True, help="No random yaw.")
@click.option("--keep-pose", is_flag=True, help="No augmentation: render clouds where they are (robot scenes).")
@click.option("--table-points", default=_VP.table_points, show_default=True, type=click.IntRange(min=0), help="Points on the table plane of a scene.")
@click.option("--xyz", "xyz_mode", type=click.Choice(["depth", "composite"]), default=_VP.xyz_mode, show_default=True,
              help="depth: xyz channels recomputed from stored depth (compact); composite: store RVT's "
                   "composited xyz as float16 (about 4x larger).")
@click.option("--limit", default=None, type=click.IntRange(min=1), help="Render only the first N objects of the store.")
@click.option("--seed", default=_VP.seed, show_default=True)
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=0))
@click.option("--samples-per-shard", default=_VP.samples_per_shard, show_default=True, type=click.IntRange(min=1))
@click.option("--max-failures", default=None, type=click.IntRange(min=0))
@click.option("--shard", default=None, help="Render only slice I of N (I/N, I counting from 0: 0 <= I < N) of the samples; `mvpdata merge` joins them.")
@overwrite_option
@quiet_option
def render_views_cmd(points, out, image_size, views, renders, objects_per_scene, scenes, scale_min, scale_max, no_yaw, keep_pose,
                     table_points, xyz_mode, limit, seed, workers, samples_per_shard, max_failures, shard, overwrite, quiet):
    """Render a point store into RVT's ten-channel virtual views (a views store).

    Each object is rendered --renders times under augmentation drawn from (seed, uid, k)."""
    from mvpdata.config import ViewParams
    from mvpdata.stages.render_views import render_views_stage

    with reported_errors():
        params = ViewParams(image_size=image_size, views=tuple(v.strip() for v in views.split(",")), renders=renders,
                            seed=seed, objects_per_scene=objects_per_scene, yaw=not no_yaw, scale_min=scale_min,
                            scale_max=scale_max, table_points=table_points, xyz_mode=xyz_mode,
                            samples_per_shard=samples_per_shard, keep_pose=keep_pose)
        from mvpdata.core.parallel import parse_shard

        man = render_views_stage(points, out, params=params, workers=workers, scenes=scenes, limit=limit,
                                 overwrite=overwrite, progress=not quiet, max_failures=max_failures,
                                 shard=parse_shard(shard))
    s = man["summary"]
    click.echo(f"{out}: {s['ok']} samples ok, {s['failed']} failed")
    exit_if_none_ok(out, s, "sample")


