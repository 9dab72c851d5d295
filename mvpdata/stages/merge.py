"""merge: the N shards of one build (`--shard I/N` on build-objaverse, build-3dfront, build-scenes,
render-views, collect-demos) -> the one store that the same command would have written on one
machine, hash for hash.

Every item's bytes depend only on the settings, the seed and the item (an object's uid, a
sample's members and render index, an episode's task and index), never on which machine made
it, so a merge reads each item from its shard and writes the store again in the unsharded order
and layout, with the unsharded writer. Refused, naming the shard: an unfinished shard (no
manifest yet: rerun its command), a damaged one (its content hashes no longer match its
manifest), shards of different builds (settings that differ, named), a missing, repeated or
foreign slice.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import block_digests, combine_digests, new_manifest, output_record, read_manifest
from mvpdata.core.outputs import finish_output, output_damage, prepare_output

POINT_STAGES = ("build-objaverse", "build-3dfront", "build-scenes")
MERGEABLE = POINT_STAGES + ("render-views", "collect-demos")


def _shard_of(identity: dict) -> tuple[int, int]:
    s = identity.get("shard") or [0, 1]
    return int(s[0]), int(s[1])


def _common(identity: dict) -> dict:
    return {k: v for k, v in identity.items() if k not in ("shard", "items_sha256")}


def check_shards(shards: list[Path]) -> tuple[str, list[dict]]:
    """(stage, manifests in slice order) of a complete, undamaged, consistent set of shards."""
    if not shards:
        raise StageError("merge: no shards given")
    mans = []
    for p in shards:
        if not (p / contract.MANIFEST_NAME).is_file():
            raise StageError(f"{p}: unfinished shard (no manifest yet; run its command again to finish it)")
        man = read_manifest(p)
        if man.get("stage") not in MERGEABLE:
            raise StageError(f"{p}: a {man.get('stage')} output; merge takes shards of {', '.join(MERGEABLE)}")
        damage = output_damage(p)  # trusts a stamp of an earlier full check while its files are unchanged
        if damage:
            raise StageError(f"{p}: damaged shard ({'; '.join(damage[:3])}); rebuild it with its command")
        mans.append(man)
    stages = {m["stage"] for m in mans}
    if len(stages) > 1:
        raise StageError(f"merge: shards of different stages ({', '.join(sorted(stages))})")
    ref = _common(mans[0]["identity"])
    for p, m in zip(shards[1:], mans[1:]):
        other = _common(m["identity"])
        diff = sorted(k for k in set(ref) | set(other) if ref.get(k) != other.get(k))
        if diff:
            raise StageError(f"{p}: not a shard of the same build as {shards[0]} (differs in {', '.join(diff)})")
    slices = [_shard_of(m["identity"]) for m in mans]
    ns = {n for _, n in slices}
    if len(ns) > 1:
        by_n = {n: [str(p) for p, (_, m) in zip(shards, slices) if m == n] for n in sorted(ns)}
        whole = f"; {', '.join(by_n[1])} {'is a whole build' if len(by_n[1]) == 1 else 'are whole builds'} " \
                "(a merged or unsharded store), not a shard" if 1 in by_n else ""
        raise StageError("merge: shards cut in different numbers of slices: "
                         + "; ".join(f"{n} slice{'s' if n > 1 else ''}: {', '.join(ps)}" for n, ps in by_n.items())
                         + whole)
    n = ns.pop()
    seen: dict[int, Path] = {}
    for p, (i, _) in zip(shards, slices):
        if i in seen:
            raise StageError(f"{p}: slice {i}/{n} given twice (also {seen[i]})")
        seen[i] = p
    missing = [f"{i}/{n}" for i in range(n) if i not in seen]
    if missing:
        raise StageError(f"merge: slices {', '.join(missing)} missing (have {len(seen)} of {n})")
    order = sorted(range(len(shards)), key=lambda j: slices[j][0])
    return stages.pop(), [dict(mans[j], _path=str(shards[j])) for j in order]


def merge(shards, out: str | Path, *, overwrite: bool = False, progress: bool = True) -> dict:
    """Merge shards (paths, or a glob) into out; returns out's manifest."""
    from mvpdata.core import location as loc
    from mvpdata.store.common import expand_stores

    paths = []
    for p in expand_stores(shards, "shard"):
        local = loc.local_path(p)
        if local is None:
            raise StageError(f"{p}: merge reads shards from a file system (it hashes and rewrites every array); "
                             "copy the shards there first (e.g. `aws s3 sync`)")
        paths.append(local)
    out = Path(out)
    stage, mans = check_shards(paths)
    identity = dict(_common(mans[0]["identity"]))
    fn = {"render-views": _merge_views, "collect-demos": _merge_demos}.get(stage, _merge_points)
    return fn(stage, [Path(m["_path"]) for m in mans], mans, identity, out, overwrite, progress)


def _bar(total: int, desc: str, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="item", disable=not progress, file=sys.stderr, dynamic_ncols=True)


class BlockReader:
    """Rows of one shard's arrays, read a whole block (one zarr shard: a group of objects or
    samples) at a time and kept until a row of another block is asked for. A merge takes each
    shard's items in that shard's own order, so every block is decoded once and every array's
    metadata read once, instead of once an item (~1 ms to open, ~2 ms to decode a chunk of 4
    objects to take one)."""

    def __init__(self, path: Path, names, block_rows: int):
        import zarr

        root = zarr.open_group(str(path), mode="r")
        self.arrays = {a: root[a] for a in names}
        self.block_rows = int(block_rows)
        self._block, self._data = None, {}

    def rows(self, lo: int, hi: int) -> dict[str, np.ndarray]:
        """{array: rows lo..hi}; the rows lie in one block."""
        g = lo // self.block_rows
        if g != self._block:
            a0 = g * self.block_rows
            self._data = {a: arr[a0:a0 + self.block_rows] for a, arr in self.arrays.items()}
            self._block = g
        base = g * self.block_rows
        return {a: d[lo - base:hi - base] for a, d in self._data.items()}


# --- point stores -------------------------------------------------------------------------------

def _merge_points(stage, paths, mans, identity, out, overwrite, progress) -> dict:
    import hashlib

    import zarr

    from mvpdata.ops.geometry import PointCloud
    from mvpdata.store.points import POINT_ARRAYS, PointsWriter, create_points_store, finalize_points_store

    recs = sorted(((rec["uid"], j, rec) for j, m in enumerate(mans) for rec in m["items"]), key=lambda r: r[0])
    uids = [u for u, _, _ in recs]
    if len(set(uids)) != len(uids):
        raise StageError("merge: an object is in two shards (were they cut from different sources?)")
    identity.update(shard=[0, 1], items_sha256=hashlib.sha256("\n".join(uids).encode()).hexdigest())
    n, b = int(identity["points"]), int(identity["objects_per_shard"])
    inputs = [p for p in paths]
    done = prepare_output(out, identity, overwrite=overwrite, inputs=inputs, stage=stage, create=lambda: create_points_store(
        out, n_objects=len(recs), points_per_object=n, objects_per_shard=b, attrs={"stage": stage}))
    if done is not None:
        return done
    from concurrent.futures import ThreadPoolExecutor

    readers = [BlockReader(p, POINT_ARRAYS, n * b) for p in paths]  # a shard's group region: n * b rows
    writer = PointsWriter(out)
    records, digests = [], {name: [] for name in POINT_ARRAYS}
    bar = _bar(len(recs), "merge", progress)

    def assemble(g: int) -> list:
        clouds = []
        for uid, j, rec in recs[g * b:(g + 1) * b]:
            if rec["status"] == "ok":
                rows = readers[j].rows(*rec["offsets"])
                clouds.append(PointCloud(rows["xyz"], rows["rgb"], rows["normals"]))
            else:
                clouds.append(None)
        return clouds

    def take(g: int, written) -> None:
        offsets, dg = written.result()
        for name in POINT_ARRAYS:
            digests[name].append(dg[name])
        for (uid, j, rec), off in zip(recs[g * b:(g + 1) * b], offsets):
            records.append(dict(rec, offsets=list(off)))
        bar.update(len(offsets))

    # group g is written (compressed, hashed) on a thread while group g + 1 is read: zarr's codecs
    # and sha256 release the GIL; groups are written to distinct shards, and taken back in order
    with ThreadPoolExecutor(1) as pool:
        prev = None
        for g in range(-(-len(recs) // b)):
            written = pool.submit(writer.write, g, assemble(g))
            if prev is not None:
                take(*prev)
            prev = (g, written)
        if prev is not None:
            take(*prev)
    bar.close()
    offsets = np.array([r["offsets"] for r in records], np.int64)
    status = np.array([r["status"] == "ok" for r in records], np.uint8)
    index = finalize_points_store(out, uids=uids, offsets=offsets, status=status)
    root = zarr.open_group(str(out), mode="r")
    blocks = {name: [d.hex() for d in digests[name]] for name in POINT_ARRAYS}
    blocks.update({name: block_digests(arr, len(arr)) for name, arr in index.items()})
    outputs = {name: output_record(root[name], combine_digests([bytes.fromhex(d) for d in blocks[name]]),
                                   n * b if name in POINT_ARRAYS else len(index[name])) for name in blocks}
    man = new_manifest(stage, mans[0]["params"], seed=mans[0].get("seed"), source=mans[0].get("source"))
    man["params"] = dict(man["params"], shard="0/1", merged_from=[str(p) for p in paths])
    man["identity"] = identity
    man["outputs"] = outputs
    by_uid: dict[str, list] = {}
    for m in mans:
        for r in m.get("inputs", []):
            by_uid.setdefault(r.get("uid"), []).append(r)
    man["inputs"] = [r for u in uids for r in by_uid.get(u, [])]
    man["items"] = records
    n_ok = int(status.sum())
    man["summary"] = {"objects": len(records), "ok": n_ok, "failed": len(records) - n_ok,
                      "points": int((offsets[:, 1] - offsets[:, 0]).sum()), "shards": len(paths)}
    return finish_output(out, man, blocks=blocks)


# --- views stores -------------------------------------------------------------------------------

def _merge_views(stage, paths, mans, identity, out, overwrite, progress) -> dict:
    import zarr

    from mvpdata.configs.stages import ViewParams
    from mvpdata.store.points import open_points
    from mvpdata.store.views import (
        GROUP_ARRAYS,
        SAMPLE_ARRAYS,
        create_views_store,
        finalize_views_store,
        plan_samples,
        sample_key,
        write_views_group,
    )

    fields = ViewParams.__dataclass_fields__
    params = ViewParams(**{k: (tuple(v) if k == "views" else v) for k, v in identity.items() if k in fields})
    pts = open_points(identity["points"])
    n_obj = len(pts) if identity.get("limit") is None else min(identity["limit"], len(pts))
    plan = plan_samples(n_obj, renders=params.renders, objects_per_scene=params.objects_per_scene, seed=params.seed,
                        scenes=identity.get("scenes"))
    slots: dict[str, list[int]] = {}
    for pos, (members, k) in enumerate(plan):
        slots.setdefault(sample_key(members, k), []).append(pos)
    where: list = [None] * len(plan)  # plan position -> (shard, row, record)
    for j, m in enumerate(mans):
        for row, rec in enumerate(m["items"]):
            free = slots.get(sample_key(rec["members"], rec["render"]))
            if not free:
                raise StageError(f"{paths[j]}: sample {rec['uid']} render {rec['render']} is not in the build's plan")
            where[free.pop(0)] = (j, row, rec)
    lost = [pos for pos, w in enumerate(where) if w is None]
    if lost:
        raise StageError(f"merge: {len(lost)} samples of the plan are in no shard (first: plan position {lost[0]})")
    roots = [zarr.open_group(str(p), mode="r") for p in paths]
    attrs = {"points": roots[0].attrs.get("points")}
    b = params.samples_per_shard
    done = prepare_output(out, identity, overwrite=overwrite, inputs=list(paths), stage=stage, create=lambda: create_views_store(
        out, n_samples=len(plan), views=params.views, image_size=params.image_size, members=params.objects_per_scene,
        samples_per_shard=b, xyz_mode=params.xyz_mode, attrs=attrs))
    if done is not None:
        return done
    names = [a for a in GROUP_ARRAYS if a in roots[0]]
    readers = [BlockReader(p, names, b) for p in paths]
    protos = {a: roots[0][a] for a in names}
    digests = {a: [] for a in names}
    per_sample = {a: [] for a in names if a in SAMPLE_ARRAYS}  # written whole by finalize_views_store
    bar = _bar(len(plan), "merge", progress)
    for g in range(-(-len(plan) // b)):
        group = where[g * b:(g + 1) * b]
        arrays = {a: np.full((b, *protos[a].shape[1:]), -1 if a == "members" else 0, dtype=protos[a].dtype)
                  for a in names}
        for r, (j, row, _) in enumerate(group):
            for a, val in readers[j].rows(row, row + 1).items():
                arrays[a][r] = val[0]
        for a, d in write_views_group(out, g, arrays).items():
            digests[a].append(d)
        for a in per_sample:
            per_sample[a].append(arrays[a])
        bar.update(len(group))
    bar.close()
    records = [rec for _, _, rec in where]
    status = np.array([r["status"] == "ok" for r in records], np.uint8)
    index = finalize_views_store(out, uids=[r["uid"] for r in records], status=status,
                                 samples={a: np.concatenate(v) for a, v in per_sample.items()})
    root = zarr.open_group(str(out), mode="r")
    blocks = {a: [d.hex() for d in digests[a]] for a in names}
    blocks.update({name: block_digests(arr, len(arr)) for name, arr in index.items()})
    outputs = {a: output_record(root[a], combine_digests([bytes.fromhex(d) for d in blocks[a]]),
                                b if a in names else len(index[a])) for a in blocks}
    man = new_manifest(stage, dict(mans[0]["params"], merged_from=[str(p) for p in paths]), seed=mans[0].get("seed"),
                       source=mans[0].get("source"))
    man["params"].pop("shard", None)
    man["identity"] = identity
    man["outputs"] = outputs
    man["inputs"] = mans[0]["inputs"]
    man["items"] = records
    n_ok = int(status.sum())
    man["summary"] = {"samples": len(records), "ok": n_ok, "failed": len(records) - n_ok, "shards": len(paths)}
    return finish_output(out, man, blocks=blocks)


# --- demos stores -------------------------------------------------------------------------------

def _merge_demos(stage, paths, mans, identity, out, overwrite, progress) -> dict:
    import zarr

    from mvpdata.store.common import read_strings
    from mvpdata.store.demos import CAMERA_FIELDS, FRAME_FIELDS, write_demos

    found: dict[tuple[str, int], tuple[int, int, dict]] = {}
    roots = [zarr.open_group(str(p), mode="r") for p in paths]
    for j, root in enumerate(roots):
        for e, s in enumerate(read_strings(root["episodes"])):
            meta = json.loads(s)
            found[(meta["task"], int(meta["index"]))] = (j, e, meta)
    order = [(t, i) for t in identity["tasks"] for i in range(int(identity["episodes"]))]
    lost = [f"{t}/{i}" for t, i in order if (t, i) not in found]
    if lost:
        raise StageError(f"merge: episodes {', '.join(lost[:5])} are in no shard")
    done = prepare_output(out, identity, overwrite=overwrite, inputs=list(paths), stage=stage,
                          create=lambda: zarr.open_group(str(out), mode="w", zarr_format=3))
    if done is not None:
        return done
    ends = [{k: r[k][:] for k in ("episode_ends", "cam_ends", "keyframe_ends")} for r in roots]
    # each array's metadata read once a shard, not once an episode
    roots = [{k: r[k] for k in (*FRAME_FIELDS, *CAMERA_FIELDS, "cam_frame", "keyframe", "action")} for r in roots]
    first_attrs = zarr.open_group(str(paths[0]), mode="r").attrs
    staged, metas = [], []
    bar = _bar(len(order), "merge", progress)
    for key in order:
        j, e, meta = found[key]
        r, en = roots[j], ends[j]
        f0, f1 = (int(en["episode_ends"][e - 1]) if e else 0), int(en["episode_ends"][e])
        c0, c1 = (int(en["cam_ends"][e - 1]) if e else 0), int(en["cam_ends"][e])
        k0, k1 = (int(en["keyframe_ends"][e - 1]) if e else 0), int(en["keyframe_ends"][e])
        z = {f"frame_{k}": r[k][f0:f1] for k in FRAME_FIELDS}
        z.update({f"cam_{k}": r[k][c0:c1] for k in CAMERA_FIELDS})
        z.update({"cam_frame": r["cam_frame"][c0:c1] - f0, "keyframe": r["keyframe"][k0:k1] - f0,
                  "action": r["action"][k0:k1]})
        staged.append(z)
        metas.append(meta)
        bar.update(1)
    bar.close()
    root = zarr.open_group(str(out), mode="r+")
    outputs, totals = write_demos(root, staged, metas, cameras=list(first_attrs["cameras"]),
                                  image_size=int(first_attrs["image_size"]))
    man = new_manifest(stage, {k: v for k, v in mans[0]["params"].items() if k != "shard"}, seed=mans[0].get("seed"),
                       source=mans[0].get("source"))
    man["params"]["merged_from"] = [str(p) for p in paths]
    man["identity"] = identity
    man["outputs"] = outputs
    man["items"] = [dict(m, uid=f"{m['task']}/{m['index']}", status="ok" if m["success"] else "failed") for m in metas]
    ok = sum(m["success"] for m in metas)
    man["summary"] = {"episodes": len(metas), "ok": ok, "failed": len(metas) - ok,
                      "retries": sum(m["retries"] for m in metas), **totals,
                      "skipped_tasks": mans[0]["summary"].get("skipped_tasks", {}), "shards": len(paths)}
    return finish_output(out, man)
