"""The stage commands: parse options, call one stage function, print the result."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mvpdata import contract
from mvpdata.cli.common import defaults, fail, main, overwrite_option, parse_indices, perturb_value, quiet_option, reported_errors
from mvpdata.config import (NO_VALIDATION, RVT_RECIPE, SMALL_DECODER, DemoParams, ExportParams, ImportParams, MaeConfig,
                            MaeParams, PointParams, PolicyParams, TrainConfig, ViewParams)

#: the defaults every option below shows and passes on: read from the settings, never restated
_TC, _MAE, _MP, _PP = (defaults(c) for c in (TrainConfig, MaeConfig, MaeParams, PolicyParams))
_PT, _VP, _DP, _IP, _EP = (defaults(c) for c in (PointParams, ViewParams, DemoParams, ImportParams, ExportParams))


def _exit_if_none_ok(out: Path, summary: dict, what: str) -> None:
    """A stage whose every unit failed exits non-zero (the manifest keeps the reasons)."""
    if summary.get("ok", 1) == 0:
        fail(RuntimeError(f"{out}: every {what} failed; the reasons are in its manifest "
                          f"(mvpdata manifest show {out})"))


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
    _exit_if_none_ok(out, s, "object")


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
    _exit_if_none_ok(out, s, "crop")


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
    _exit_if_none_ok(out, s, "scene")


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
              help="The Panda's visual meshes in camera images: decimated (2.5x faster frames) or pybullet_data's.")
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
    _exit_if_none_ok(out, s, "episode")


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
    _exit_if_none_ok(out, s, "sample")


@main.group("train")
def train() -> None:
    """Train models: `train mae` pretrains the MVT encoder as a masked autoencoder on a views store;
    `train policy` finetunes it, with an action decoder, on demonstrations."""


def _precision(spec: str, device: str, quiet: bool) -> str:
    """--precision as the run trains in it: auto measured here (and said)."""
    from mvpdata.train.flops import resolve_precision

    chosen = resolve_precision(spec, device)
    if spec == "auto" and not quiet:
        click.echo(f"--precision auto: {chosen} (the faster matmul on {device} here)", err=True)
    return chosen


@train.command("mae")
@click.option("--views", "views_path", required=True,
              help="A views store from render-views; several as one: a glob ('data/views-*.zarr') or a comma list.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Run folder (checkpoints, logs, encoder.pt).")
@click.option("--arch", "model_size", type=click.Choice(["small", "rvt", "3dmvp"]), default=_MP.arch, show_default=True,
              help="Network whose encoder is pretrained: small (RVT's at a CPU size), rvt (RVT-1), 3dmvp (the "
                   "paper's: 8 encoder layers of 1024, patch 10).")
@click.option("--masking", type=click.Choice(["rgb", "all"]), default=_MAE.masking, show_default=True,
              help="Hide only the RGB of masked patches (the paper's best) or every channel.")
@click.option("--mask-ratio", default=_MAE.mask_ratio, show_default=True, type=click.FloatRange(min=0, max=1, min_open=True, max_open=True), help="Share of each view's patches masked.")
@click.option("--loss-on", type=click.Choice(["masked", "all"]), default=_MAE.loss_on, show_default=True,
              help="Average the squared error over masked patches (MAE) or over every patch.")
@click.option("--decoder-dim", default=None, type=click.IntRange(min=1), help=f"MAE decoder width [{_MAE.decoder_dim}; small: {SMALL_DECODER['decoder_dim']}].")
@click.option("--decoder-depth", default=_MAE.decoder_depth, show_default=True, type=click.IntRange(min=0))
@click.option("--decoder-heads", default=None, type=click.IntRange(min=1), help=f"[{_MAE.decoder_heads}; small: {SMALL_DECODER['decoder_heads']}]")
@click.option("--steps", default=_TC.steps, show_default=True, type=click.IntRange(min=1), help="Optimiser steps.")
@click.option("--epochs", default=None, type=click.FloatRange(min=0, min_open=True), help="Passes over the training samples instead of --steps (the paper: 15).")
@click.option("--batch-size", default=_TC.batch_size, show_default=True, type=click.IntRange(min=1))
@click.option("--lr", default=_TC.lr, show_default=True)
@click.option("--min-lr", default=_TC.min_lr, show_default=True)
@click.option("--warmup", default=_TC.warmup, show_default=True, type=click.IntRange(min=0), help="Linear warm-up steps, then cosine decay.")
@click.option("--weight-decay", default=_TC.weight_decay, show_default=True)
@click.option("--precision", type=click.Choice(["fp32", "bf16", "auto"]), default=_TC.precision, show_default=True,
              help="bf16: the forward pass under autocast (2-2.5x faster on an AMX Xeon, 3-40x slower on a CPU "
                   "without bf16 units; not bit-equal to fp32). auto: whichever a matmul measures faster here.")
@click.option("--val-fraction", default=_MP.val_fraction, show_default=True, type=click.FloatRange(min=0, max=1, max_open=True), help="Share of objects held out (by uid) for validation.")
@click.option("--eval-every", default=_TC.eval_every, show_default=True, type=click.IntRange(min=1))
@click.option("--ckpt-every", default=_TC.ckpt_every, show_default=True, type=click.IntRange(min=1))
@click.option("--log-every", default=_TC.log_every, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=_TC.seed, show_default=True)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=0), help="DataLoader workers (the result does not depend on it).")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda, cuda:1, ...")
@overwrite_option
@quiet_option
def train_mae_cmd(views_path, out, model_size, masking, mask_ratio, loss_on, decoder_dim, decoder_depth, decoder_heads,
                  steps, epochs, batch_size, lr, min_lr, warmup, weight_decay, precision, val_fraction, eval_every,
                  ckpt_every, log_every, seed, workers, device, overwrite, quiet):
    """Pretrain the multi-view encoder as a masked autoencoder (3D-MVP) on a views store.

    Resumes from the run folder's last checkpoint; a finished run is left as it is."""
    from mvpdata.config import mae_config
    from mvpdata.train.mae import train_mae

    with reported_errors():
        mae = mae_config(model_size, masking=masking, mask_ratio=mask_ratio, loss_on=loss_on, decoder_dim=decoder_dim,
                         decoder_depth=decoder_depth, decoder_heads=decoder_heads)
        cfg = TrainConfig(steps=steps, batch_size=batch_size, lr=lr, min_lr=min_lr, warmup=warmup,
                          weight_decay=weight_decay, seed=seed, eval_every=eval_every, ckpt_every=ckpt_every,
                          log_every=log_every, precision=_precision(precision, device, quiet))
        views_path = views_path.split(",") if "," in views_path else views_path
        man = train_mae(views_path, out, params=MaeParams(arch=model_size, mae=mae, val_fraction=val_fraction),
                        train=cfg, epochs=epochs, workers=workers, device=device, overwrite=overwrite,
                        progress=not quiet)
    s = man["summary"]
    val = f", validation loss {s['final_val_loss']:.4f}" if s.get("final_val_loss") is not None else ""
    click.echo(f"{out}: {s['steps']} steps, loss {s['final_loss']:.4f}{val}; encoder in {out / 'encoder.pt'}")


def shares(text: str, option: str) -> float | tuple[float, float, float]:
    """A share of the bounds' extent for every axis ("0.125") or per axis ("0.125,0.125,0"), each >= 0."""
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise click.BadParameter(f"{text!r}: give one number or three, x,y,z", param_hint=option) from None
    if len(vals) not in (1, 3) or any(v < 0 for v in vals):
        raise click.BadParameter(f"{text!r}: give one number or three, x,y,z, none below 0", param_hint=option)
    return vals[0] if len(vals) == 1 else (vals[0], vals[1], vals[2])


@train.command("policy")
@click.option("--demos", required=True,
              help="A demos store from collect-demos; several as one: a glob ('data/demos-*.zarr') or a comma list.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Run folder (policy.pt, checkpoints, logs).")
@click.option("--encoder", default=None, type=click.Path(exists=True, path_type=Path),
              help="Start the encoder from train mae's encoder.pt (or its run folder): 3D-MVP. Else from scratch.")
@click.option("--init-rvt", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Start every weight from an RVT checkpoint (RVT's model_*.pth or `mvpdata export rvt`'s file).")
@click.option("--pretrained-proprio", is_flag=True,
              help="With --encoder: load fc_bef_attn's proprio-half columns too, as pretraining left them "
                   "(tuned to the position encoding); by default they start fresh, as from scratch. docs/policy.md.")
@click.option("--arch", type=click.Choice(["rvt", "small", "3dmvp"]), default=_PP.arch, show_default=True,
              help="Network when starting from scratch: rvt (RVT-1), small (RVT's at a CPU size), 3dmvp (the paper's).")
@click.option("--image-size", default=_PP.image_size, show_default=True, type=click.IntRange(min=1), help="Virtual view size in pixels.")
@click.option("--patch-size", default=None, type=click.IntRange(min=1),
              help="Patch size in pixels when starting from scratch [the arch's: 11, RVT's at 220 px]; must divide --image-size.")
@click.option("--no-augment", is_flag=True, help="No SE(3) augmentation of cloud and action.")
@click.option("--no-time", is_flag=True,
              help="Hold the proprioception's time input at 0 in training and eval, so that the policy cannot "
                   "read the keyframe index (an ablation; RVT feeds it). docs/policy.md.")
@click.option("--aug-translation", default=str(_PP.aug_translation), show_default=True, metavar="S|X,Y,Z",
              help="SE(3) augmentation: largest shift, as a share of the bounds' extent, on every axis or per "
                   "axis x,y,z (RVT's transform_augmentation_xyz: 0.125 on each).")
@click.option("--aug-yaw", default=_PP.aug_yaw, show_default=True, type=click.FloatRange(min=0, max=180),
              help="SE(3) augmentation: largest yaw in degrees (RVT: 45).")
@click.option("--img-aug", default=_PP.img_aug, show_default=True, help="RVT's image noise: its largest amplitude (0: none).")
@click.option("--text", type=click.Choice(list(contract.TEXT_ENCODERS)), default=_PP.text, show_default=True,
              help="Instruction embeddings for RVT's (77, 512) language slot: hashed words (offline), context "
                   "(the hashed words with the sentence at every token, as CLIP's outputs have it; offline), lexicon "
                   "(context whose colour words carry their RGB; offline), or clip "
                   "(RVT's: CLIP RN50's text transformer on --clip-weights). docs/policy.md.")
@click.option("--clip-weights", default=None, type=click.Path(exists=True, dir_okay=False),
              help="CLIP's weights file (OpenAI's RN50.pt, or a state_dict file); implies --text clip.")
@click.option("--clip-vocab", default=None, type=click.Path(exists=True, dir_okay=False),
              help="CLIP's BPE vocabulary (bpe_simple_vocab_16e6.txt.gz) [beside --clip-weights].")
@click.option("--steps", default=None, type=click.IntRange(min=1),
              help="Optimiser steps [RVT's schedule: 15 epochs of 160,000 samples, i.e. 2,400,000 / --batch-size].")
@click.option("--epochs", default=None, type=click.FloatRange(min=0, min_open=True), help="Passes over the samples instead of --steps.")
@click.option("--batch-size", default=RVT_RECIPE["batch_size"], show_default=True, type=click.IntRange(min=1))
@click.option("--snapshots", default=None,
              help="Comma-separated steps at which a policy file is also kept (policy-<step>.pt), for learning curves.")
@click.option("--optimizer", type=click.Choice(["lamb", "adamw"]), default=RVT_RECIPE["optimizer"], show_default=True)
@click.option("--lr", default=RVT_RECIPE["lr"], show_default=True, help="Learning rate (per sample: times the batch size, as RVT).")
@click.option("--min-lr", default=RVT_RECIPE["min_lr"], show_default=True, help="Where the cosine heads (per sample too).")
@click.option("--lr-absolute", is_flag=True, help="Take --lr and --min-lr as they are, not per sample.")
@click.option("--warmup", default=RVT_RECIPE["warmup"], show_default=True, type=click.IntRange(min=0))
@click.option("--cosine-span", type=click.Choice(["total", "after_warmup"]), default=RVT_RECIPE["cosine_span"], show_default=True,
              help="total: RVT's cosine period of all steps (it stops short of --min-lr); after_warmup: reach it.")
@click.option("--encoder-lr-scale", default=1.0, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="Multiply --lr and --min-lr by this for the encoder's pretrained weights (with --encoder or "
                   "--init-rvt); 1: one rate for all, as RVT and the paper.")
@click.option("--weight-decay", default=RVT_RECIPE["weight_decay"], show_default=True, help="RVT's lambda_weight_l2 (every parameter with LAMB).")
@click.option("--grad-clip", default=RVT_RECIPE["grad_clip"], show_default=True, help="Clip the gradient norm (0: never, as RVT).")
@click.option("--precision", type=click.Choice(["fp32", "bf16", "auto"]), default=_TC.precision, show_default=True,
              help="bf16: the forward pass under autocast (2-2.5x faster on an AMX Xeon, 3-40x slower on a CPU "
                   "without bf16 units; not bit-equal to fp32). auto: whichever a matmul measures faster here.")
@click.option("--ckpt-every", default=_TC.ckpt_every, show_default=True, type=click.IntRange(min=1))
@click.option("--log-every", default=_TC.log_every, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=_TC.seed, show_default=True)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=0), help="DataLoader workers (the result does not depend on it).")
@click.option("--device", default="cpu", show_default=True)
@overwrite_option
@quiet_option
def train_policy_cmd(demos, out, encoder, init_rvt, pretrained_proprio, arch, image_size, patch_size, no_augment, no_time, aug_translation, aug_yaw, img_aug, text, clip_weights,
                     clip_vocab, steps, epochs,
                     batch_size, snapshots, optimizer, lr, min_lr, lr_absolute, warmup, cosine_span, encoder_lr_scale,
                     weight_decay, grad_clip, precision, ckpt_every, log_every, seed, workers, device, overwrite, quiet):
    """Train RVT's network on demonstrations as RVT trains it (from scratch, from a 3D-MVP encoder,
    or from an RVT checkpoint), rendering its views on the fly. Resumes from the run folder's last
    checkpoint. Defaults: RVT-1's recipe (docs/policy.md lists each and every difference)."""
    from mvpdata.config import rvt_train_config
    from mvpdata.train.policy import train_policy

    with reported_errors():
        text = "clip" if clip_weights else text
        aug_translation = shares(aug_translation, "--aug-translation")
        params = PolicyParams(arch=arch, image_size=image_size, patch_size=patch_size, augment=not no_augment, aug_translation=aug_translation,
                              aug_yaw=aug_yaw, img_aug=img_aug, text=text,
                              clip_weights=clip_weights, clip_vocab=clip_vocab, time_input=not no_time)
        from mvpdata.config import rvt_steps
        from mvpdata.train.dist import world

        steps = steps if steps is not None else rvt_steps(batch_size, world()[1])
        cfg = rvt_train_config(steps=steps, batch_size=batch_size, optimizer=optimizer, lr=lr, min_lr=min_lr,
                               lr_scale="absolute" if lr_absolute else "per_sample", warmup=warmup,
                               cosine_span=cosine_span, pretrained_lr_scale=encoder_lr_scale, weight_decay=weight_decay,
                               grad_clip=grad_clip, seed=seed, ckpt_every=ckpt_every, log_every=log_every,
                               eval_every=NO_VALIDATION, precision=_precision(precision, device, quiet))
        try:
            snaps = tuple(int(x) for x in snapshots.split(",")) if snapshots else ()
        except ValueError:
            raise ValueError(f"--snapshots {snapshots!r}: give whole step numbers, e.g. 600,1200") from None
        demos = demos.split(",") if "," in demos else demos
        man = train_policy(demos, out, params=params, encoder=encoder, init_rvt=init_rvt, train=cfg, epochs=epochs,
                           workers=workers, device=device, overwrite=overwrite, progress=not quiet, snapshots=snaps,
                           pretrained_proprio=pretrained_proprio)
    s = man["summary"]
    click.echo(f"{out}: {s['steps']} steps on {s['samples']} samples of {', '.join(s['tasks'])}, loss {s['final_loss']:.4f}; "
               f"policy in {out / 'policy.pt'}")


@main.group("export")
def export_group() -> None:
    """Write mvpdata's weights and data in other projects' layouts (RVT, LeRobot)."""


@export_group.command("lerobot")
@click.argument("demos", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="The dataset folder to write.")
@click.option("--episodes", default=_EP.episodes, help="Store episode indices to export, e.g. 0,3,5-9 [every successful one].")
@click.option("--cameras", default=_EP.cameras, help="Comma-separated cameras to export as videos [all of the store's].")
@click.option("--fps", default=_EP.fps, show_default=True, type=click.IntRange(min=1), help="Frames per second in the videos and timestamps.")
@click.option("--vcodec", type=click.Choice(["libsvtav1", "h264"]), default=_EP.vcodec, show_default=True,
              help="Video codec (LeRobot's default: libsvtav1, i.e. AV1).")
@click.option("--crf", default=_EP.crf, show_default=True, type=click.IntRange(min=0, max=63), help="Video quality (LeRobot's: 30).")
@overwrite_option
@quiet_option
def export_lerobot_cmd(demos, out, episodes, cameras, fps, vcodec, crf, overwrite, quiet):
    """A demos store as a LeRobot dataset (codebase_version v3.0, as LeRobot 0.4.4 writes it):
    joint state, gripper pose, the next keyframe's action, one video per camera, the instruction
    as the task. Open it with LeRobotDataset(repo_id, root=OUT). docs/lerobot.md."""
    from mvpdata.config import ExportParams
    from mvpdata.stages.export_lerobot import export_lerobot

    with reported_errors():
        eps = parse_indices(episodes, "--episodes") if episodes is not None else None
        params = ExportParams(fps=fps, vcodec=vcodec, crf=crf, episodes=eps,
                              cameras=tuple(c.strip() for c in cameras.split(",")) if cameras is not None else None)
        man = export_lerobot(demos, out, params=params, overwrite=overwrite, progress=not quiet)
    s = man["summary"]
    click.echo(f"{out}: LeRobot {s['codebase_version']} dataset, {s['episodes']} episodes, {s['frames']} frames, "
               f"{s['tasks']} tasks, videos of {', '.join(s['cameras'])}")


@export_group.command("rvt")
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="The .pth file to write.")
@click.option("--pretrained-proprio", is_flag=True,
              help="For an encoder: write fc_bef_attn's proprio-half columns as pretraining left them "
                   "(by default they are a fresh draw, as train policy --encoder starts them).")
@click.option("--seed", default=0, show_default=True, type=int,
              help="For an encoder: the seed of the fresh proprio-half columns (train policy's --seed draws the same).")
def export_rvt_cmd(source, out, pretrained_proprio, seed):
    """A policy.pt or encoder.pt (or its run folder) as an RVT checkpoint: {"epoch", "model_state"}
    with the weights under RVT's names (mvt1.*). A policy's file loads into RVT's MVT strictly; an
    encoder's with strict=False, the keys it lacks printed here; its fc_bef_attn columns that
    receive the proprioception start fresh, as in train policy --encoder (docs/policy.md)."""
    from mvpdata.stages.export_rvt import export_rvt

    with reported_errors():
        path, missing = export_rvt(source, out, pretrained_proprio=pretrained_proprio, seed=seed)
    if missing:
        click.echo(f"{path}: the encoder E; RVT's network also has {len(missing)} keys it lacks "
                   f"(load with strict=False): " + ", ".join(missing))
    else:
        click.echo(f"{path}: every weight of RVT's network (loads strictly)")


@main.command("eval")
@click.option("--policy", default=None, type=click.Path(exists=True, path_type=Path),
              help="train policy's policy.pt or its run folder.")
@click.option("--expert", is_flag=True, help="Evaluate the scripted experts instead (checks the harness).")
@click.option("--oracle-size", default=None, type=click.IntRange(min=1),
              help="With --expert: pass the experts' actions through the policy's action representation at "
                   "this view size (the success a perfect policy would reach).")
@click.option("--tasks", default=None, help="Comma-separated task names, or 'all'.")
@click.option("--episodes", default=25, show_default=True, type=click.IntRange(min=1), help="Episodes per task (seeds of --split).")
@click.option("--split", default="test", show_default=True, type=click.Choice(list(contract.EVAL_SPLITS)),
              help="Whose episodes: val for every choice (recipe, steps, checkpoint), test for the final table of a finished one.")
@click.option("--episodes-of", default=None, type=click.Path(exists=True, path_type=Path),
              help="Run the episodes of this demos store instead (their seeds, of the train split): does the "
                   "policy reproduce what it was trained on? --tasks then selects among them.")
@click.option("--out", required=True, type=click.Path(path_type=Path))
@click.option("--max-steps", default=25, show_default=True, type=click.IntRange(min=1), help="Keyframe actions allowed per episode.")
@click.option("--perturb", default=None, callback=perturb_value, help="A COLOSSEUM factor or all_mixed (see collect-demos).")
@click.option("--seed", default=0, show_default=True)
@click.option("--device", default="cpu", show_default=True)
@overwrite_option
@click.option("--clip-weights", default=None, type=click.Path(exists=True, dir_okay=False),
              help="For a policy trained with --text clip: its CLIP weights file, if no longer where training read it.")
@click.option("--clip-vocab", default=None, type=click.Path(exists=True, dir_okay=False))
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1),
              help="Episodes run in this many processes (one thread each); the results do not depend on it.")
@click.option("--instruction", default="own", show_default=True, type=click.Choice(list(contract.INSTRUCTIONS)),
              help="swapped: tell each episode another variation's instruction (half its task's variations on) "
                   "and judge it by its own, to measure grounding: the drop from own is how far the words are followed.")
@quiet_option
def eval_cmd(policy, expert, oracle_size, tasks, episodes, split, episodes_of, out, max_steps, perturb, seed, device, overwrite,
             clip_weights, clip_vocab, workers, instruction, quiet):
    """Run a policy closed loop in the simulator; write success rates (results.json, success.png).

    An interrupted evaluation resumes: episodes already in out/results.jsonl are not run again."""
    from mvpdata.stages.eval import evaluate

    if (policy is None) == (not expert):
        fail(ValueError("give --policy or --expert"))
    with reported_errors():
        from mvpdata.sim.tasks import TASKS

        if tasks is None and episodes_of is None:
            raise ValueError("give --tasks (or --episodes-of)")
        if tasks is None or tasks.strip() == "all":
            names = [] if episodes_of is not None else sorted(TASKS)
        else:
            names = [t.strip() for t in tasks.split(",")]
        if episodes_of is not None and split != "test":
            raise ValueError("--split and --episodes-of: the episodes of a demos store are its own (train split)")
        man = evaluate(policy, out, tasks=names, episodes=episodes, split=split, seed=seed, episodes_of=episodes_of,
                       max_steps=max_steps, device=device, perturb=perturb, expert=expert, oracle_size=oracle_size,
                       overwrite=overwrite, progress=not quiet, clip_weights=clip_weights, clip_vocab=clip_vocab,
                       workers=workers, instruction=instruction)
    for name, row in man["summary"]["table"].items():
        click.echo(f"  {name:<32} {row['successes']:>3}/{row['episodes']:<3} {row['success_rate']:5.1f}%")
    click.echo(f"{out}: results.json, success.png")


@main.command("preview")
@click.argument("store", type=click.Path(exists=True, path_type=Path))
@click.option("--index", default=0, show_default=True, type=click.IntRange(min=0), help="Sample (views store) or object (point store) index.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="PNG file to write.")
@click.option("--episode", default=None, type=int, help="Demos store: the episode to show (cameras at each keyframe).")
@click.option("--scale", default=1, show_default=True, help="Enlarge each pixel this many times.")
@click.option("--gif", "gif", default=None, type=click.Path(path_type=Path),
              help="Demos store: also write an animated GIF of the episode's camera frames here.")
def preview(store, index, out, scale, episode, gif):
    """Write a PNG grid of a sample's views (RGB and depth per view).

    A views store shows its stored sample; a point store renders object --index on the fly."""
    import zarr


    with reported_errors(IndexError):
        from mvpdata.core.outputs import check_output_path

        for target in (out, gif):
            if target is not None:
                check_output_path(target, [store])
        kind = zarr.open_group(str(store), mode="r").attrs.get("schema")
        from mvpdata.analyze.preview import save_views_png

        if kind == contract.VIEWS_SCHEMA:
            from mvpdata.store import open_views

            ds = open_views(store)
            item = ds[index]
            save_views_png(item["views"], ds.views, out, title=f"{item['uid']} (render {item['render']})", scale=scale)
        elif kind == contract.DEMOS_SCHEMA:
            from mvpdata.analyze.preview import save_episode_png

            save_episode_png(store, index if episode is None else episode, out)
            if gif is not None:
                from mvpdata.analyze.preview import save_episode_gif

                save_episode_gif(store, index if episode is None else episode, gif)
        elif kind == contract.POINTS_SCHEMA:
            from mvpdata.ops.render import render_views
            from mvpdata.store import open_points

            uid, xyz, rgb = open_points(store)[index]
            save_views_png(render_views(xyz, rgb), contract.VIEWS, out, title=uid, scale=scale)
        else:
            raise ValueError(f"{store}: not a views or point store (schema {kind!r})")
    click.echo(f"wrote {out}")


@main.group("manifest")
def manifest_group() -> None:
    """Show or verify the manifest of a built store."""


@manifest_group.command("show")
@click.argument("path")
@click.option("--json", "as_json", is_flag=True, help="Print the raw JSON.")
def manifest_show(path, as_json):
    """Print a store's manifest readably."""
    import json

    from mvpdata.core.manifest import format_manifest, read_manifest

    with reported_errors():
        man = read_manifest(path)
    click.echo(json.dumps(man, indent=1) if as_json else format_manifest(man))


@manifest_group.command("verify")
@click.argument("paths", nargs=-1, required=True)
@click.option("--against", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Also require the outputs to equal those of this (committed) manifest, e.g. manifests/*.json.")
def manifest_verify(paths, against):
    """Recompute every output hash of each store (paths or quoted globs, e.g. 'data/views-*.zarr');
    name what differs and exit 1 if anything does.

    With --against, the store must also reproduce a reference manifest's outputs byte for byte."""
    from mvpdata.core.manifest import compare_outputs, read_manifest, verify
    from mvpdata.store.common import expand_stores

    failed = False
    with reported_errors():
        stores = expand_stores(list(paths), "store")
        if against and len(stores) > 1:
            raise ValueError("--against compares one store; give one path")
        from mvpdata.store import location as loc

        for path in stores:
            if not loc.exists(path):
                raise FileNotFoundError(f"{path}: no such store")
            problems = verify(path, progress=True)
            if against:
                problems += [f"against {against}: {p}" for p in compare_outputs(read_manifest(path), read_manifest(against))]
            for p in problems:
                click.echo(f"{path}: {p}", err=True)
            if problems:
                failed = True
            else:
                click.echo(f"{path}: ok, every output matches its manifest")
    if failed:
        sys.exit(1)


