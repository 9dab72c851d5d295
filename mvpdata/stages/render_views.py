"""render-views: a point store -> a views store of RVT ten-channel virtual views + manifest.

Each object is rendered K times (`renders`) under augmentation drawn from (seed, uid, k): a yaw,
a scale, and a placement that keeps it inside the scene bounds. With `objects_per_scene` M > 1,
each sample is a tabletop instead: M objects drawn from the store, scaled to table-top sizes,
standing on a table plane of points inside the workspace.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.configs.stages import ViewParams
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import block_digests, combine_digests, new_manifest, output_record, read_manifest
from mvpdata.core.outputs import check_input, finish_output, prepare_output
from mvpdata.core.parallel import run_units, slice_of
from mvpdata.core.seeds import item_rng
from mvpdata.store.views import (
    GROUP_ARRAYS,
    SAMPLE_ARRAYS,
    create_views_store,
    encode_sample,
    finalize_views_store,
    plan_samples,
    sample_key,
    sample_rows,
    write_views_group,
)

#: Height of the table top in world metres (RLBench's table is at about 0.75 m).
TABLE_Z = 0.76


def yaw_rotate(xyz: np.ndarray, yaw: float, about: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    rel = xyz - about
    out = rel.copy()
    out[:, 0] = c * rel[:, 0] - s * rel[:, 1]
    out[:, 1] = s * rel[:, 0] + c * rel[:, 1]
    return out + about


def augment_object(xyz: np.ndarray, rng: np.random.Generator, p: ViewParams) -> tuple[np.ndarray, list[float]]:
    """Yaw about the object's centre, scale, and a random placement that stays inside the bounds.

    xyz (N, 3) world metres -> (N, 3) float32, and [yaw, scale, tx, ty, tz]. The turn and scale
    run in a compiled kernel that does augment_numpy's arithmetic exactly (the tests hold it to
    the same bytes)."""
    from mvpdata.ops import kernels

    if p.keep_pose:  # already placed in the workspace (robot scenes): render as it is
        return np.asarray(xyz, np.float32), [0.0, 1.0, 0.0, 0.0, 0.0]
    yaw = float(rng.uniform(0, 2 * np.pi)) if p.yaw else 0.0
    scale = float(rng.uniform(p.scale_min, p.scale_max))
    pts = np.ascontiguousarray(xyz, np.float32)
    moved = np.empty((len(pts), 3), np.float64)
    lo, hi = np.empty(3), np.empty(3)
    kernels.turn_and_scale(pts, float(np.cos(yaw)), float(np.sin(yaw)), scale, moved, lo, hi)
    return _place(moved, lo, hi, rng, yaw, scale)


def _place(moved, lo, hi, rng, yaw, scale) -> tuple[np.ndarray, list[float]]:
    slack_lo = contract.BOUNDS_MIN - lo  # translation range that keeps the object inside
    slack_hi = contract.BOUNDS_MAX - hi
    t = np.where(slack_hi > slack_lo, rng.uniform(0, 1, 3) * (slack_hi - slack_lo) + slack_lo, contract.SCENE_CENTER)
    return (moved + t).astype(np.float32), [yaw, scale, *map(float, t)]


def augment_numpy(xyz: np.ndarray, rng: np.random.Generator, p: ViewParams) -> tuple[np.ndarray, list[float]]:
    """augment_object in plain NumPy: its statement (xyz float32)."""
    centre = (xyz.min(0) + xyz.max(0)) / 2
    yaw = float(rng.uniform(0, 2 * np.pi)) if p.yaw else 0.0
    scale = float(rng.uniform(p.scale_min, p.scale_max))
    moved = (yaw_rotate(xyz.astype(np.float64), yaw, centre) - centre) * scale
    return _place(moved, moved.min(0), moved.max(0), rng, yaw, scale)


def compose_scene(clouds: list[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator, p: ViewParams):
    """M clouds on a table: each scaled to a longest side of 0.12-0.3 m, turned, placed on a grid
    cell of the table (so they do not overlap), standing on it; plus a table plane of points.

    Returns xyz (N, 3) float32, rgb (N, 3) uint8, and per object [yaw, scale, tx, ty, tz]."""
    m = len(clouds)
    cols = int(np.ceil(np.sqrt(m)))
    rows = int(np.ceil(m / cols))
    x0, x1 = contract.BOUNDS_MIN[0] + 0.1, contract.BOUNDS_MAX[0] - 0.1
    y0, y1 = contract.BOUNDS_MIN[1] + 0.1, contract.BOUNDS_MAX[1] - 0.1
    cell = min((x1 - x0) / rows, (y1 - y0) / cols)
    cells = rng.permutation(rows * cols)[:m]
    xs, cs, augs = [], [], []
    for (xyz, rgb), c in zip(clouds, cells):
        centre = (xyz.min(0) + xyz.max(0)) / 2
        yaw = float(rng.uniform(0, 2 * np.pi)) if p.yaw else 0.0
        rotated = yaw_rotate(xyz.astype(np.float64), yaw, centre) - centre
        extent = float(np.ptp(rotated, axis=0).max()) or 1.0
        scale = float(min(rng.uniform(0.12, 0.3), 0.9 * cell)) / extent
        obj = rotated * scale
        r, k = divmod(int(c), cols)
        cx = x0 + (r + 0.5) * (x1 - x0) / rows + rng.uniform(-0.2, 0.2) * cell * 0.3
        cy = y0 + (k + 0.5) * (y1 - y0) / cols + rng.uniform(-0.2, 0.2) * cell * 0.3
        t = np.array([cx, cy, TABLE_Z - obj[:, 2].min()])
        xs.append(obj + t)
        cs.append(rgb)
        augs.append([yaw, scale, *map(float, t)])
    if p.table_points:
        tp = np.column_stack([rng.uniform(contract.BOUNDS_MIN[0], contract.BOUNDS_MAX[0], p.table_points),
                              rng.uniform(contract.BOUNDS_MIN[1], contract.BOUNDS_MAX[1], p.table_points),
                              np.full(p.table_points, TABLE_Z)])
        colour = rng.integers(60, 230, 3)
        xs.append(tp)
        cs.append(np.clip(colour + rng.integers(-12, 13, (p.table_points, 3)), 0, 255).astype(np.uint8))
    return np.concatenate(xs).astype(np.float32), np.concatenate(cs).astype(np.uint8), augs


def render_sample(clouds: list[tuple[str, np.ndarray, np.ndarray]], k: int, p: ViewParams):
    """The maths of one sample: augment (or compose a scene), render, encode.

    clouds: [(uid, xyz, rgb)] of its M objects. Returns (encoded arrays, augs (M, 5))."""
    from mvpdata.ops.render import render_views_and_means

    key = "+".join(u for u, _, _ in clouds)
    rng = item_rng(p.seed, key, k)
    if len(clouds) == 1:
        uid, xyz, rgb = clouds[0]
        if len(xyz) == 0:
            raise ValueError("empty cloud")
        xyz, aug = augment_object(xyz, rng, p)
        augs = [aug]
    else:
        xyz, rgb, augs = compose_scene([(x, c) for _, x, c in clouds], rng, p)
    views, means, filled = render_views_and_means(xyz, rgb, image_size=p.image_size, views=p.views)
    if not filled.any():  # every point in the cube lands on some pixel: none did, so none is inside
        raise ValueError("every point is outside the scene bounds")
    return encode_sample(views.numpy(), means.numpy(), filled.numpy(), p.xyz_mode), np.array(augs, np.float32)


def _process_group(unit: tuple) -> dict:
    gid, samples, spans, out, pdict = unit
    from mvpdata.store.points import read_spans

    p = ViewParams(**{**pdict, "views": tuple(pdict["views"])})
    b, v, s, m = p.samples_per_shard, len(p.views), p.image_size, p.objects_per_scene
    arrays = {"rgb": np.zeros((b, v, 3, s, s), np.uint8), "depth": np.zeros((b, v, s, s), np.uint16),
              **sample_rows(b, m)}
    if p.xyz_mode == "composite":
        arrays["xyz"] = np.zeros((b, v, 3, s, s), np.float16)
    records = []
    loaded = dict(zip(_needed(samples), read_spans(spans)))
    for row, (members, k) in enumerate(samples):
        clouds = [loaded[i] for i in members]
        uid = "+".join(c[0] for c in clouds)
        rec = {"uid": uid, "render": k, "members": list(members)}
        arrays["members"][row] = members
        arrays["render"][row] = k
        try:
            enc, augs = render_sample(clouds, k, p)
            for name, val in enc.items():
                arrays[name][row] = val
            arrays["aug"][row] = augs
            rec["status"] = "ok"
        except ValueError as exc:
            rec.update(status="failed", reason=f"{uid} render {k}: {exc}")
        records.append(rec)
    digests = write_views_group(out, gid, arrays)
    # the per-sample rows go back through the ledger (floats exact: a float32 is a float64 is
    # JSON), and the finished render writes each of those arrays once
    return {"unit": gid, "records": records, "digests": {k: d.hex() for k, d in digests.items()},
            "samples": {k: arrays[k].tolist() for k in SAMPLE_ARRAYS},
            "n_items": len(samples), "n_failed": sum(r["status"] != "ok" for r in records)}


def _needed(samples: list[tuple[list[int], int]]) -> list[int]:
    """The point-store indices a unit's samples read, sorted."""
    return sorted({i for members, _ in samples for i in members})


def _per_sample_arrays(out: Path, done: dict, n_groups: int, b: int, m: int) -> dict[str, np.ndarray]:
    """members, aug and render of every unit, padded, in unit order: from each unit's result, or,
    for a unit an earlier mvpdata finished (its result has none), from the rows it wrote itself."""
    import zarr

    proto = sample_rows(b, m)
    old = None
    parts: dict[str, list] = {k: [] for k in SAMPLE_ARRAYS}
    for g in range(n_groups):
        got = done[g].get("samples")
        for k in SAMPLE_ARRAYS:
            if got is not None:
                parts[k].append(np.asarray(got[k], proto[k].dtype).reshape(proto[k].shape))
            else:
                old = old if old is not None else zarr.open_group(str(out), mode="r")
                parts[k].append(np.asarray(old[k][g * b:(g + 1) * b], proto[k].dtype))
    return {k: np.concatenate(v) for k, v in parts.items()}


def render_views_stage(points: str | Path, out: str | Path, *, params: ViewParams = ViewParams(), workers: int = 1,
                       scenes: int | None = None, limit: int | None = None, overwrite: bool = False,
                       progress: bool = True, max_failures: int | None = None, shard: tuple[int, int] = (0, 1)) -> dict:
    """Render a point store into a views store (or resume, or find it up to date); returns the manifest.

    shard (I, N): only the samples whose sample_key falls in slice I of N, in store order;
    `mvpdata merge` puts the N shards together into the store one machine would have written."""
    from mvpdata.core import location as loc
    from mvpdata.store.points import open_points

    points, out = loc.location(str(points)), Path(out)  # the points may be at a URL
    check_input(points, "point store")
    pts = open_points(points)
    n_obj = len(pts) if limit is None else min(limit, len(pts))
    if n_obj == 0:
        raise StageError(f"{points}: no objects to render")
    src_man = read_manifest(points, items=False)  # its outputs: what the identity covers
    plan = plan_samples(n_obj, renders=params.renders, objects_per_scene=params.objects_per_scene,
                        seed=params.seed, scenes=scenes)
    params = params.for_samples(len(plan))  # the whole plan's count: every --shard task agrees
    samples = [s for s in plan if slice_of(sample_key(*s), shard)]
    if not samples:
        raise StageError(f"--shard {shard[0]}/{shard[1]}: no samples fall in this slice")
    pdict = params.identity()
    identity = {**pdict, "points": loc.identity(points), "scenes": scenes, "limit": limit,
                "points_hashes": hashlib.sha256(json.dumps(src_man["outputs"], sort_keys=True).encode()).hexdigest()}
    if shard != (0, 1):
        identity["shard"] = list(shard)
    done_man = prepare_output(out, identity, overwrite=overwrite, inputs=[points], stage="render-views", create=lambda: create_views_store(
        out, n_samples=len(samples), views=params.views, image_size=params.image_size,
        members=params.objects_per_scene, samples_per_shard=params.samples_per_shard, xyz_mode=params.xyz_mode,
        attrs={"points": str(points)}))
    if done_man is not None:
        return done_man

    b = params.samples_per_shard
    n_groups = -(-len(samples) // b)
    # each unit carries its objects' rows (PointsStore.spans), so a worker reads only those and
    # never the store's index: a unit costs the same whatever the store's size
    units = []
    for g in range(n_groups):
        part = samples[g * b:(g + 1) * b]
        units.append((g, part, pts.spans(_needed(part)), str(out), pdict))

    def report(res):
        from tqdm import tqdm

        for rec in res["records"]:
            if rec["status"] != "ok":
                tqdm.write(f"mvpdata: failed {rec['reason']}", file=sys.stderr)

    done = run_units(_process_group, units, ledger=out / contract.LEDGER_DIR, workers=workers, desc="render-views",
                     unit_size=lambda u: len(u[1]), max_failures=max_failures, on_result=report, progress=progress,
                     start="spawn")
    records = [r for g in range(n_groups) for r in done[g]["records"]]
    status = np.array([r["status"] == "ok" for r in records], np.uint8)
    per_sample = _per_sample_arrays(out, done, n_groups, b, params.objects_per_scene)
    index = finalize_views_store(out, uids=[r["uid"] for r in records], status=status, samples=per_sample)

    import zarr

    root = zarr.open_group(str(out), mode="r")
    outputs, blocks = {}, {}
    for name in GROUP_ARRAYS:
        if name in root:
            blocks[name] = [done[g]["digests"][name] for g in range(n_groups)]
            outputs[name] = output_record(root[name], combine_digests([bytes.fromhex(d) for d in blocks[name]]), b)
    for name, arr in index.items():
        blocks[name] = block_digests(arr, len(arr))
        outputs[name] = output_record(root[name], combine_digests([bytes.fromhex(d) for d in blocks[name]]), len(arr))
    man = new_manifest("render-views", pdict, seed=params.seed,
                       source={"kind": "points", "path": loc.identity(points), "stage": src_man.get("stage")})
    man["identity"] = identity
    man["outputs"] = outputs
    man["params"].update({"workers": workers, "scenes": scenes, "limit": limit})
    if shard != (0, 1):
        man["params"]["shard"] = f"{shard[0]}/{shard[1]}"
    man["inputs"] = [{"path": str(loc.join(points, contract.MANIFEST_NAME)), "outputs": src_man["outputs"]}]
    man["items"] = records
    n_ok = int(status.sum())
    man["summary"] = {"samples": len(records), "ok": n_ok, "failed": len(records) - n_ok}
    return finish_output(out, man, blocks=blocks)
