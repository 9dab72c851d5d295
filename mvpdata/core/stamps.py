"""Verified stamps: what a full check of a local store found, kept beside it, so that a later
check rehashes only what changed since (git's index does the same for a work tree).

A stamp is `.<store>.verified.json` in the store's parent folder (never inside the store): the
time it was taken, every file below the store with its size and mtime, and each output array's
block digests (mvpdata.core.manifest: an array's hash is the sha256 of its blocks' digests). A
later verify reuses a block's digest when every file that holds the block's rows (its zarr
shards or chunks, by their chunk keys) is the same file it was (the same names, sizes and
mtimes) and was not written within 2 s of the stamp ("racily clean", in git's words: a file
rewritten within one tick of the file system's clock keeps its mtime); it rehashes the others.
A stamp vouches for nothing more than file metadata: `mvpdata manifest verify --full` rehashes
every block whatever the stamps say.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

#: wider than any file system's mtime granularity (FAT's is 2 s)
RACY_NS = 2_000_000_000


def stamp_path(out: Path) -> Path:
    o = Path(out).resolve()
    return o.parent / f".{o.name}.verified.json"


def tree(out: Path) -> list:
    """Every file below out as [relative path, size, mtime in ns], in a fixed order."""
    rows = []
    for root, dirs, files in os.walk(out):
        dirs.sort()
        for f in sorted(files):
            full = os.path.join(root, f)
            st = os.stat(full)
            rows.append([os.path.relpath(full, out), st.st_size, st.st_mtime_ns])
    return rows


def write_stamp(out: Path, blocks: dict[str, list[str]] | None = None) -> None:
    """Record, beside a local store whose every byte was just checked, its files and (blocks)
    each array's block digests (hex). Best effort: a read-only parent is simply not stamped."""
    from mvpdata.core.files import atomic_write

    try:
        atomic_write(stamp_path(out), json.dumps({"store": Path(out).name, "taken_ns": time.time_ns(),
                                                  "files": tree(Path(out)), "blocks": blocks or {}}))
    except OSError:
        pass


def read_stamp(out: Path) -> dict | None:
    """The stamp beside a local store, or None (none, unreadable, or not one of ours)."""
    try:
        rec = json.loads(stamp_path(out).read_text())
        int(rec["taken_ns"])
        if not isinstance(rec["files"], list):
            return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return rec


def all_unchanged(out: Path, rec: dict | None) -> bool:
    """Whether every file of the store is as the stamp recorded it, none added or removed, and
    none written within RACY_NS of the stamp."""
    if rec is None:
        return False
    taken = int(rec["taken_ns"])
    if any(taken - mtime < RACY_NS for _, _, mtime in rec["files"]):
        return False
    try:
        return rec["files"] == tree(Path(out))
    except OSError:
        return False


def _chunk_row(key: str, sep: str) -> int | None:
    """The first (row) index of a chunk key ("c.12.0.0" or "c/12/0/0"), None if it is not one."""
    parts = key.split(sep) if sep == "." else key.split("/")
    if len(parts) < 2 or parts[0] != "c":
        return None
    try:
        return int(parts[1])
    except ValueError:
        return None


def reusable_blocks(out: Path, rec: dict | None, name: str, arr, block_rows: int) -> dict[int, str]:
    """{block index: digest (hex)} of array `name`'s blocks that the stamp may vouch for: its
    recorded digest, where the files holding those rows, and the array's zarr.json, are unchanged
    (names, sizes, mtimes) and older than the stamp by RACY_NS. {} when nothing can be reused."""
    if rec is None or not isinstance(rec.get("blocks"), dict):
        return {}
    digests = rec["blocks"].get(name)
    n = arr.shape[0] if arr.shape else 0
    n_blocks = max(1, -(-n // block_rows))
    if not isinstance(digests, list) or len(digests) != n_blocks:
        return {}
    taken = int(rec["taken_ns"])
    prefix = f"{name}/"
    then = {r[0][len(prefix):]: (r[1], r[2]) for r in rec["files"] if isinstance(r, list) and str(r[0]).startswith(prefix)}
    try:
        now = {r[0]: (r[1], r[2]) for r in tree(Path(out) / name)}
    except OSError:
        return {}
    now = {k.replace(os.sep, "/"): v for k, v in now.items()}
    if "zarr.json" not in now or then.get("zarr.json") != now["zarr.json"] or taken - now["zarr.json"][1] < RACY_NS:
        return {}
    meta = arr.metadata
    enc = getattr(meta, "chunk_key_encoding", None)
    sep = getattr(enc, "separator", "/")
    outer = arr.shards if getattr(arr, "shards", None) is not None else arr.chunks
    rows_per_key = int(outer[0]) if outer else max(1, n)

    def files_of(state: dict) -> dict[int, dict] | None:
        by_row: dict[int, dict] = {}
        for key, st in state.items():
            if key == "zarr.json":
                continue
            k = _chunk_row(key, sep)
            if k is None:
                return None  # a file that is no chunk of this array: trust nothing here
            by_row.setdefault(k, {})[key] = st
        return by_row

    a, b = files_of(then), files_of(now)
    if a is None or b is None:
        return {}
    out_blocks = {}
    for i in range(n_blocks):
        lo, hi = i * block_rows, min(n, (i + 1) * block_rows)
        keys = range(lo // rows_per_key, max(lo, hi - 1) // rows_per_key + 1)
        held_then = {f: s for k in keys for f, s in a.get(k, {}).items()}
        held_now = {f: s for k in keys for f, s in b.get(k, {}).items()}
        if held_then == held_now and all(taken - mtime >= RACY_NS for _, mtime in held_now.values()):
            out_blocks[i] = digests[i]
    return out_blocks
