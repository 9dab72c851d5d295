"""build-objaverse (and the other point-cloud sources): objects -> one point store + manifest.

Callable from Python: ``build_points("builtin:pybullet", "data/points.zarr", points=20000)``.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.configs.stages import PointParams
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import block_digests, combine_digests, new_manifest, output_record
from mvpdata.core.outputs import finish_output, prepare_output
from mvpdata.core.parallel import run_units, slice_of
from mvpdata.core.seeds import item_rng
from mvpdata.ops import geometry
from mvpdata.sources import Item, describe, load_item, resolve
from mvpdata.store.points import POINT_ARRAYS, create_points_store, finalize_points_store, write_points_group


def object_to_cloud(subs: list[geometry.SubMesh], uid: str, p: PointParams) -> tuple[geometry.PointCloud, dict]:
    """The maths of one object: quality filter, sampling, optional voxel filter, normalisation."""
    geometry.check_quality(subs, min_faces=p.min_faces, max_faces=p.max_faces, require_texture=p.require_texture)
    rng = item_rng(p.seed, uid)
    yaw = float(rng.uniform(0.0, 2.0 * np.pi)) if p.random_yaw else 0.0
    jitter = float(rng.uniform(1.0 - p.scale_jitter, 1.0 + p.scale_jitter)) if p.scale_jitter else 1.0
    pc = geometry.sample_surface(subs, p.points, rng)
    pc, tf = geometry.normalise_into_workspace(pc, fill=p.fill, rotation=geometry.yaw_matrix(yaw), scale_factor=jitter)
    if p.voxel_size:
        pc = geometry.voxel_downsample(pc, p.voxel_size)
    return pc, {"yaw": yaw, "scale": tf["scale"], "translation": tf["translation"]}


def _process_group(unit: tuple) -> dict:
    """Worker: load, sample and write one group of objects (one shard of each point array)."""
    gid, items, out, pdict = unit
    p = PointParams(**pdict)
    clouds, records = [], []
    for it in items:
        item = Item(**it)
        rec = {"uid": item.uid, "path": item.path}
        try:
            if item.extra.get("error"):
                raise geometry.GeometryError(item.extra["error"])
            if not Path(item.path).exists():
                raise geometry.GeometryError(f"{item.path}: not found (not downloaded?)")
            if item.kind in ("front3d", "scene"):  # a 3D-FRONT crop, a robot scene: the source samples it
                if item.kind == "front3d":
                    from mvpdata.sources.front3d import crop_cloud as make_cloud
                else:
                    from mvpdata.sources.scenes import scene_cloud as make_cloud

                pc, tf, inputs, more = make_cloud(item, p, item_rng(p.seed, item.uid))
                rec["inputs"] = inputs
                rec.update(more)
                if p.voxel_size:
                    pc = geometry.voxel_downsample(pc, p.voxel_size)
            else:
                subs, inputs = load_item(item)
                if inputs and "gltf_extensions" in inputs[0]:  # the item's fact, not the file record's
                    rec["gltf_extensions"] = inputs[0].pop("gltf_extensions")
                rec["inputs"] = inputs
                try:
                    pc, tf = object_to_cloud(subs, item.uid, p)
                except geometry.GeometryError as exc:
                    raise geometry.GeometryError(f"{item.path}: {exc}") from None
            rec.update(status="ok", n_points=len(pc), **tf)
            clouds.append(pc)
        except geometry.GeometryError as exc:
            rec.update(status="failed", reason=str(exc))
            clouds.append(None)
        except Exception as exc:  # a bug or a library error on one object must not stop the build
            rec.update(status="failed", reason=f"{item.path}: {type(exc).__name__}: {exc}"[:300])
            clouds.append(None)
        records.append(rec)
    offsets, digests = write_points_group(out, gid, clouds)
    for rec, off in zip(records, offsets):
        rec["offsets"] = list(off)
    return {"unit": gid, "records": records, "digests": {k: v.hex() for k, v in digests.items()},
            "n_items": len(items), "n_failed": sum(r["status"] != "ok" for r in records)}


def build_points(
    source: str,
    out: str | Path,
    *,
    params: PointParams = PointParams(),
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    uids: list[str] | None = None,
    licenses: list[str] | None = None,
    up: str = "auto",
    download: bool = False,
    max_failures: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    stage: str = "build-objaverse",
    items: list[Item] | None = None,
    source_info: dict | None = None,
    inputs: list[Path] | None = None,
    selection=None,
    selection_file: str | Path | None = None,
) -> dict:
    """Build (or resume, or find up to date) a point store from a source; returns its manifest.

    items/source_info let other stages (3D-FRONT crops, robot scenes) reuse this writer."""
    out = Path(out)
    chosen: dict = {}
    if items is None and selection_file is not None:  # written once by select_objects: this slice's rows only
        from mvpdata.core.files import read_plain
        from mvpdata.sources import objaverse

        items = objaverse.selection_items(selection_file, source, shard)
        source_info = dict(describe(source), selection_file=str(Path(selection_file).resolve()),
                           selection_sha256=hashlib.sha256(read_plain(selection_file, links=True)).hexdigest())
    elif items is None:
        items = resolve(source, uids=uids, licenses=licenses, up=up, download=download, selection=selection,
                        report=chosen, shard=shard)
        source_info = describe(source)
    items = sorted((it for it in items if slice_of(it.uid, shard)), key=lambda it: it.uid)
    if not items:
        raise StageError(f"{source}: no objects to build (empty source, or nothing matches --uids/--license/--shard)")
    uid_list = [it.uid for it in items]
    if len(set(uid_list)) != len(uid_list):
        raise StageError(f"{source}: duplicate uids in the source")
    pdict = asdict(params)
    identity = {**params.identity(), "source": source, "source_info": source_info, "shard": list(shard), "stage": stage,
                "items_sha256": hashlib.sha256("\n".join(uid_list).encode()).hexdigest()}
    if chosen:
        identity["selection"] = chosen["settings"]

    if inputs is None:  # a folder source is an input: never written into, never deleted
        inputs = [Path(source)] if not source.startswith("builtin:") and Path(source).exists() else []
    done_man = prepare_output(out, identity, overwrite=overwrite, inputs=inputs, stage=stage, create=lambda: create_points_store(
        out, n_objects=len(items), points_per_object=params.points, objects_per_shard=params.objects_per_shard,
        attrs={"stage": stage}))
    if done_man is not None:
        return done_man

    b = params.objects_per_shard
    units = [(g, [asdict(it) for it in items[g * b:(g + 1) * b]], str(out), pdict) for g in range(-(-len(items) // b))]

    def report(res: dict) -> None:
        for rec in res["records"]:
            if rec["status"] != "ok":
                from tqdm import tqdm

                tqdm.write(f"mvpdata: failed {rec['uid']}: {rec['reason']}", file=sys.stderr)

    done = run_units(_process_group, units, ledger=out / contract.LEDGER_DIR, workers=workers, desc=stage,
                     unit_size=lambda u: len(u[1]), max_failures=max_failures, on_result=report, progress=progress,
                     start="spawn" if "torch" in sys.modules else "fork")  # fork is unsafe once torch runs

    records = [rec for g in range(len(units)) for rec in done[g]["records"]]
    offsets = np.array([rec["offsets"] for rec in records], dtype=np.int64)
    status = np.array([rec["status"] == "ok" for rec in records], dtype=np.uint8)
    index = finalize_points_store(out, uids=uid_list, offsets=offsets, status=status)

    import zarr

    root = zarr.open_group(str(out), mode="r")
    region = params.points * b
    outputs, blocks = {}, {}
    for name in POINT_ARRAYS:
        blocks[name] = [done[g]["digests"][name] for g in range(len(units))]
        outputs[name] = output_record(root[name], combine_digests([bytes.fromhex(d) for d in blocks[name]]), region)
    for name, arr in index.items():
        blocks[name] = block_digests(arr, len(arr))
        outputs[name] = output_record(root[name], combine_digests([bytes.fromhex(d) for d in blocks[name]]), len(arr))

    man = new_manifest(stage, pdict, seed=params.seed, source=source_info)
    man["identity"] = identity
    man["outputs"] = outputs
    man["params"].update({"shard": f"{shard[0]}/{shard[1]}", "workers": workers})
    man["inputs"] = [dict(r, uid=rec["uid"]) for rec in records for r in rec.get("inputs", [])]
    man["items"] = [{k: v for k, v in rec.items() if k not in ("inputs", "path")} for rec in records]
    if chosen:
        man["selection"] = chosen
    n_ok = int(status.sum())
    man["summary"] = {"objects": len(records), "ok": n_ok, "failed": len(records) - n_ok,
                      "points": int((offsets[:, 1] - offsets[:, 0]).sum())}
    return finish_output(out, man, blocks=blocks)


def select_objects(source: str, dest: str | Path, *, uids: list[str] | None = None, licenses: list[str] | None = None,
                   up: str = "auto", selection=None, overwrite: bool = False) -> dict:
    """Resolve a source's objects once (annotations, selection rules, licences, what is on disk)
    and write them to a parquet selection file (uid, path, kind, up axis, licence, slice key)
    that every task of an array then builds its slice of (`--uids FILE.parquet --shard I/N`)
    without loading the annotations, the path index or a stat of every file. Returns the
    selection's report (kept, considered, dropped by each rule) with "objects" and "file"."""
    from mvpdata.core import records
    from mvpdata.core.files import atomic_write
    from mvpdata.sources import objaverse

    dest = Path(dest)
    if dest.suffix != ".parquet":
        raise StageError(f"{dest}: a selection file is a .parquet file")
    chosen: dict = {}
    found = resolve(source, uids=uids, licenses=licenses, up=up, selection=selection, report=chosen)
    if not found:
        raise StageError(f"{source}: no objects to select")
    root = None if source.startswith("builtin:") else Path(source)  # paths relative to --source
    rows = objaverse.selection_records(sorted(found, key=lambda it: it.uid), root)
    data = records.to_parquet(rows)
    if dest.is_symlink() or (dest.exists() and not dest.is_file()):
        raise StageError(f"{dest}: not a plain file; choose another path for the selection")
    if dest.is_file() and dest.read_bytes() != data and not overwrite:
        raise StageError(f"{dest}: holds another selection; pass --overwrite to replace it, or choose another path")
    atomic_write(dest, data)
    return {**(chosen or {}), "objects": len(rows), "file": str(dest)}
