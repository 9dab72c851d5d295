"""import-rlbench: RLBench-layout demonstrations on disk (RLBench's generator, PerAct's, RVT's,
COLOSSEUM's) -> a demos store with collect-demos' schema + manifest.

Episodes are found in both layouts (mvpdata.sources.rlbench), read by workers (pickles through a
restricted unpickler, PNGs decoded, depth to metres, cameras to mvpdata's convention), keyframes
found by PerAct's rule (mvpdata.ops.keyframes), and staged as .npz files; the main process writes the
store in episode order, so the bytes do not depend on the worker count and a kill loses only the
episodes in flight. An episode that cannot be read is left out of the store with its reason in
the manifest; the others are imported.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.configs.stages import ImportParams
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import new_manifest
from mvpdata.core.outputs import finish_output, prepare_output
from mvpdata.core.parallel import run_units
from mvpdata.sources.rlbench import RLBenchError, printable, read_episode, scan_episodes
from mvpdata.store.demos import write_demos

STAGING = "_staging"


def _import(unit: tuple) -> dict:
    """Worker: one episode, staged as an .npz (or its reason)."""
    uid, ref, pdict, staging, follow = unit
    p = ImportParams(**{**pdict, "cameras": tuple(pdict["cameras"])})
    try:
        arrays, meta = read_episode(ref, cameras=p.cameras, camera_every=p.camera_every, seed=p.seed,
                                    follow_symlinks=follow)
    except Exception as exc:  # RLBenchError names the file; anything else is a bug or a case not foreseen
        reason = str(exc) if isinstance(exc, RLBenchError) else f"{printable(ref.path)}: {type(exc).__name__}: {exc}"
        meta = {"task": ref.task, "variation": ref.variation, "index": ref.index, "source": printable(ref.path),
                "success": False, "reason": reason}
        return {"unit": uid, "meta": meta, "n_items": 1, "n_failed": 1}
    tmp = Path(staging) / f".{uid:06d}.npz"
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, Path(staging) / f"{uid:06d}.npz")
    return {"unit": uid, "meta": meta, "n_items": 1, "n_failed": 0}


def import_rlbench(root: str | Path, out: str | Path, *, tasks: list[str] | None = None,
                   params: ImportParams = ImportParams(), workers: int = 1, overwrite: bool = False,
                   progress: bool = True, follow_symlinks: bool = False) -> dict:
    """Import the episodes under root (a folder of RLBench task folders) into a demos store at out
    (or resume, or find it up to date). Returns the manifest.

    follow_symlinks: read files that links inside root lead to outside it (by default such an
    episode is left out, naming the link)."""
    import zarr

    root, out = Path(root), Path(out)
    try:
        refs, skipped = scan_episodes(root, tasks)
    except RLBenchError as exc:
        raise StageError(str(exc)) from None
    from collections import Counter

    twice = sorted(u for u, n in Counter(r.uid for r in refs).items() if n > 1)
    if twice:  # scan_episodes keeps one folder a number; anything else is a bug to stop at
        raise StageError(f"{root}: episodes with one uid: {', '.join(twice[:3])}")
    pdict = params.identity()
    identity = {**pdict, "stage": "import-rlbench", "root": str(root.resolve()), "tasks": sorted(tasks or []),
                "episodes": [r.uid for r in refs]}
    if follow_symlinks:
        identity["follow_symlinks"] = True
    if skipped:
        identity["skipped"] = [printable(p) for p, _ in skipped]
    done_man = prepare_output(out, identity, overwrite=overwrite, inputs=[root], stage="import-rlbench",
                              create=lambda: zarr.open_group(str(out), mode="w", zarr_format=3))
    if done_man is not None:
        return done_man
    staging = out / STAGING
    staging.mkdir(exist_ok=True)
    units = [(u, ref, pdict, str(staging), follow_symlinks) for u, ref in enumerate(refs)]
    done = run_units(_import, units, ledger=out / contract.LEDGER_DIR, workers=workers, desc="import-rlbench",
                     progress=progress)
    metas = [done[u]["meta"] for u, *_ in units]
    # one image size per store: the first good episode's; others are left out with their reason
    size = next((m["image_size"] for m in metas if m.get("success")), None)
    for m in metas:
        if m.get("success") and m["image_size"] != size:
            m.update(success=False, reason=f"{m['source']}: {m['image_size']} px images; this store's are {size} px "
                                           "(import episodes of one size into one store)")
    good = [u for u, *_ in units if metas[u].get("success")]
    if not good:
        raise StageError(f"{root}: none of the {len(refs)} episodes could be imported: "
                         + "; ".join(m["reason"] for m in metas[:3]) + (" ..." if len(metas) > 3 else ""))
    staged = [np.load(staging / f"{u:06d}.npz") for u in good]
    root_group = zarr.open_group(str(out), mode="r+")
    outputs, totals = write_demos(root_group, staged, [metas[u] for u in good], cameras=list(params.cameras),
                                  image_size=size)
    root_group.attrs.update({"origin": "rlbench", "source_root": str(root.resolve())})
    man = new_manifest("import-rlbench", pdict, seed=params.seed, source={"kind": "rlbench", "root": str(root.resolve())})
    man["identity"] = identity
    man["outputs"] = outputs
    man["params"]["workers"] = workers
    man["items"] = [dict(m, uid=refs[i].uid, status="ok" if m.get("success") else "failed") for i, m in enumerate(metas)]
    man["items"] += [{"uid": printable(p.relative_to(root)), "source": printable(p), "success": False,
                      "status": "skipped", "reason": why} for p, why in skipped]
    man["summary"] = {"episodes": len(metas), "ok": len(good), "failed": len(metas) - len(good),
                      "skipped_folders": len(skipped), **totals,
                      "tasks": sorted({metas[u]["task"] for u in good}), "image_size": size}
    shutil.rmtree(staging, ignore_errors=True)
    return finish_output(out, man)

