"""Checking a store against its manifest (`mvpdata manifest verify`): every output's content hash
recomputed block by block (mvpdata.core.manifest says how it is defined), its zarr.json files and
per-item record files against the hashes the manifest keeps, a stamp reused where the files are
unchanged since a clean check (mvpdata.core.stamps)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from mvpdata import contract
from mvpdata.core.files import read_plain
from mvpdata.core.manifest import block_digest, combine_digests, file_sha256, metadata_hashes, read_manifest


def _metadata_problems(store, man: dict) -> list[str]:
    """What differs between a local store's zarr.json files and its manifest's "metadata" (a
    manifest from before it was kept: each zarr.json must at least be zarr v3 metadata)."""
    from mvpdata.core import location as loc

    if loc.is_url(store) or not (Path(store) / "zarr.json").exists():
        return []
    have = metadata_hashes(store)
    want = man.get("metadata")
    if isinstance(want, dict):
        return ([f"{k}: metadata differs from the manifest" for k in sorted(want) if k in have and have[k] != want[k]]
                + [f"{k}: metadata missing from the store" for k in sorted(set(want) - set(have))]
                + [f"{k}: metadata in the store but not in the manifest" for k in sorted(set(have) - set(want))])
    problems = []
    for k in have:
        try:
            meta = json.loads((Path(store) / k).read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            meta = None
        if not (isinstance(meta, dict) and meta.get("zarr_format") == 3 and meta.get("node_type") in ("group", "array")
                and (k != "zarr.json" or meta["node_type"] == "group")):
            problems.append(f"{k}: not zarr v3 metadata")
    return problems


def _hash_blocks(arrays: dict, *, workers: int, progress: bool, known: dict | None = None) -> tuple[dict, dict]:
    """({name: content hash, or the exception reading it raised}, {name: [block digest hex]}) of
    (array, block_rows) pairs. Every block (a zarr shard of the writers: a group of objects or
    samples) is read and hashed on its own thread (blosc, zstd and sha256 release the GIL, so the
    blocks of every array overlap), except those in known ({name: {block index: digest hex}}: a
    stamp vouches for them)."""
    from concurrent.futures import ThreadPoolExecutor

    from tqdm import tqdm

    known = known or {}
    plan = [(name, k, i) for name, (arr, rows) in arrays.items()
            for k, i in enumerate(range(0, max(arr.shape[0], 1), rows))]
    todo = [(name, k, i) for name, k, i in plan if k not in known.get(name, {})]
    got: dict = {}
    failed: dict = {}

    def one(task):
        name, k, i = task
        arr, rows = arrays[name]
        try:
            return task, block_digest(arr[i:i + rows]).hex()
        except Exception as exc:  # noqa: BLE001 - a damaged chunk is a finding, not a crash
            return task, exc

    bar = tqdm(total=len(todo), desc="verify", unit="block", disable=not progress, file=sys.stderr)
    with ThreadPoolExecutor(max(1, workers)) as pool:
        for (name, k, _), d in pool.map(one, todo):
            if isinstance(d, Exception):
                failed.setdefault(name, d)
            else:
                got[(name, k)] = d
            bar.update(1)
    bar.close()
    hashes, blocks = {}, {}
    for name in arrays:
        if name in failed:
            hashes[name] = failed[name]
            continue
        ks = [k for n, k, _ in plan if n == name]
        blocks[name] = [known.get(name, {}).get(k) or got[(name, k)] for k in ks]
        hashes[name] = combine_digests([bytes.fromhex(d) for d in blocks[name]])
    return hashes, blocks


def verify(store: str | Path, *, progress: bool = False, workers: int | None = None, reuse: bool = True,
           record: bool = False, stats: dict | None = None) -> list[str]:
    """Recompute every output hash of a store against its manifest; return what differs.

    workers: threads reading and hashing blocks (default: the CPUs this process may use, at most
    8). reuse: for a local store, take from its verified stamp (mvpdata.core.stamps) the digest
    of every block whose files are unchanged since, and hash only the others; reuse=False hashes
    every block. record: after a clean check, stamp the store (its files and block digests) for
    the next one. stats, if given, receives how many blocks were hashed and reused."""
    if workers is None:
        workers = min(8, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
    import zarr

    from mvpdata.core import location as loc
    from mvpdata.core import stamps

    store = loc.location(store)
    local = not loc.is_url(store)
    stamp = stamps.read_stamp(Path(store)) if local and reuse else None
    if stamp is not None and stamps.all_unchanged(Path(store), stamp):
        if stats is not None:
            stats.update(hashed=0, reused="all")
        return []  # every file as the clean check that wrote the stamp found it
    man = read_manifest(store, items=False)
    problems = record_file_problems(store, man)
    import warnings

    warnings.filterwarnings("ignore", message=".*not recognized as a component.*")
    outputs = man.get("outputs", {})
    if not outputs:
        problems.append("the manifest lists no outputs")
    files = {k: r for k, r in outputs.items() if "file" in r}  # plain files of a run folder (train)
    for name, rec in files.items():
        path = loc.join(store, rec["file"])
        if not loc.is_file(path):
            problems.append(f"{name}: missing from {store}")
        elif file_sha256(path) != rec["sha256"]:
            problems.append(f"{name}: sha256 differs from the manifest")
    outputs = {k: r for k, r in outputs.items() if k not in files}
    if files and not outputs:
        if record and local and not problems:
            stamps.write_stamp(Path(store), {})
        return problems
    problems += _metadata_problems(store, man)
    try:
        root = zarr.open_group(str(store), mode="r")
    except Exception as exc:
        return problems + [f"{store}: cannot open as a zarr store: {exc}"]
    arrays = {}
    for name, rec in outputs.items():
        try:
            arr = root[name]
        except KeyError:
            problems.append(f"{name}: missing from the store")
            continue
        if list(arr.shape) != rec["shape"]:
            problems.append(f"{name}: shape {list(arr.shape)} != manifest {rec['shape']}")
            continue
        arrays[name] = (arr, max(1, int(rec["block_rows"])))
    known = {name: stamps.reusable_blocks(Path(store), stamp, name, arr, rows)
             for name, (arr, rows) in arrays.items()} if stamp is not None else {}
    hashes, blocks = _hash_blocks(arrays, workers=workers, progress=progress, known=known)
    if stats is not None:
        reused = sum(len(v) for v in known.values())
        stats.update(hashed=sum(len(v) for v in blocks.values()) - reused, reused=reused)
    for name, got in hashes.items():
        if isinstance(got, Exception):
            problems.append(f"{name}: unreadable: {type(got).__name__}: {got}")
        elif got != outputs[name]["sha256"]:
            problems.append(f"{name}: content hash {got[:16]}... != manifest {outputs[name]['sha256'][:16]}...")
    for name in root.array_keys():
        if name not in outputs:
            problems.append(f"{name}: in the store but not in the manifest")
    if record and local and not problems:
        stamps.write_stamp(Path(store), blocks)
    return problems


def record_file_problems(store, man: dict) -> list[str]:
    """What differs between the parquet files of a manifest's per-item records and the manifest
    (missing, another size or sha256)."""
    from mvpdata.core import location as loc
    from mvpdata.core import records

    problems = []
    for field, name in contract.RECORD_FILES.items():
        ref = man.get(field)
        if not isinstance(ref, dict):
            continue
        where = loc.join(store, name)
        try:
            data = loc.read_bytes(where) if loc.is_url(where) else read_plain(Path(where))
        except OSError:
            problems.append(f"{name}: missing from the store (the manifest's {field})")
            continue
        if records.sha256_of(data) != ref.get("sha256"):
            problems.append(f"{name}: sha256 differs from the manifest")
    return problems


def compare_outputs(store_manifest: dict, reference: dict) -> list[str]:
    """What differs between the outputs of a store's manifest and a reference (committed) one."""
    ours, theirs = store_manifest.get("outputs", {}), reference.get("outputs", {})
    problems = []
    for name in sorted(set(ours) | set(theirs)):
        if name not in ours:
            problems.append(f"{name}: in the reference manifest but not in the store")
        elif name not in theirs:
            problems.append(f"{name}: in the store but not in the reference manifest")
        elif ours[name]["sha256"] != theirs[name]["sha256"] or ours[name].get("shape") != theirs[name].get("shape"):
            problems.append(f"{name}: differs from the reference ({ours[name]['sha256'][:16]}... != {theirs[name]['sha256'][:16]}...)")
    return problems
