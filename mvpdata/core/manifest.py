"""Manifests: what a stage read, how it was called, what came of each item, and output hashes.

Every stage writes ``manifest.json`` at the top of its output store. An output array's content hash
is independent of how it is chunked or compressed on disk:
``sha256( sha256(block_0) || sha256(block_1) || ... )`` over consecutive blocks of ``block_rows``
rows along axis 0, each block hashed as its little-endian C-order bytes (strings: UTF-8, NUL
separated). Writers hash each block while it is in memory; `core.verify` re-reads the store block by
block.
"""

from __future__ import annotations

import contextvars
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mvpdata import __version__, contract

#: 2: the per-item records ("items", "inputs") are parquet files beside the manifest, which names
#: them with their row count and sha256; 1: they are lists inside it (still read)
MANIFEST_VERSION = 2


def block_digest(block: np.ndarray) -> bytes:
    """sha256 digest (32 bytes) of one block of an array."""
    block = np.asarray(block)
    if block.dtype.kind in "OUT":
        data = "\0".join(str(x) for x in block.reshape(-1)).encode("utf-8")
    else:
        data = np.ascontiguousarray(block, dtype=block.dtype.newbyteorder("<")).tobytes()
    return hashlib.sha256(data).digest()


def combine_digests(digests: list[bytes]) -> str:
    """The array hash from its blocks' digests, in block order."""
    h = hashlib.sha256()
    for d in digests:
        h.update(d)
    return h.hexdigest()


def block_digests(arr, block_rows: int) -> list[str]:
    """The block digests (hex) that array_hash combines, in block order."""
    n = arr.shape[0]
    block_rows = max(1, int(block_rows))
    return [block_digest(arr[i: i + block_rows]).hex() for i in range(0, n, block_rows)] or [block_digest(arr[:0]).hex()]


def array_hash(arr, block_rows: int) -> str:
    """Content hash of an array (numpy or zarr) read in blocks of block_rows rows."""
    n = arr.shape[0]
    block_rows = max(1, int(block_rows))
    return combine_digests([block_digest(arr[i : i + block_rows]) for i in range(0, n, block_rows)] or [block_digest(arr[:0])])


def git_commit() -> str | None:
    """The git commit of the mvpdata checkout, or None when not run from one."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return None


#: set by `mvpdata run` while a stage runs: the pipeline file, its variants and changes, the stage
pipeline_context: contextvars.ContextVar[dict | None] = contextvars.ContextVar("pipeline_context", default=None)
#: the command line a manifest records when its stage was not started from one (a pipeline's stage)
command_line: contextvars.ContextVar[list[str] | None] = contextvars.ContextVar("command_line", default=None)


def new_manifest(stage: str, params: dict, *, seed: int | None, source: dict | None = None) -> dict:
    """The header of a stage's manifest; the stage fills inputs, items and outputs."""
    return {
        "manifest_version": MANIFEST_VERSION,
        "stage": stage,
        "mvpdata_version": __version__,
        "git_commit": git_commit(),
        "command": command_line.get() or [Path(sys.argv[0]).name] + sys.argv[1:],
        "pipeline": pipeline_context.get(),
        "params": params,
        "seed": seed,
        "source": source,
        "python": sys.version.split()[0],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "inputs": [],
        "items": [],
        "summary": {},
        "outputs": {},
    }


def write_manifest(store: str | Path, manifest: dict) -> Path:
    """Write manifest.json atomically into a store folder, its per-item records ("items",
    "inputs") first, each as a parquet file beside it (contract.RECORD_FILES) that the manifest
    names with its row count and sha256: the manifest, written last, is what marks the output
    finished. `manifest` itself keeps its lists."""
    from mvpdata.core import records
    from mvpdata.core.files import atomic_write

    store = Path(store)
    path = store / contract.MANIFEST_NAME
    manifest["finished"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())  # with "created": the stage's wall time
    doc = dict(manifest)
    for field, name in contract.RECORD_FILES.items():
        recs = doc.get(field)
        if isinstance(recs, list) and recs:
            data = records.to_parquet(recs)
            atomic_write(store / name, data)
            doc[field] = {"file": name, "rows": len(recs), "bytes": len(data), "sha256": records.sha256_of(data)}
        elif not isinstance(recs, dict):
            (store / name).unlink(missing_ok=True)  # left by an earlier build of this output
    # small now that the records are beside it: indented, so manifest_head can read a field
    atomic_write(path, json.dumps(doc, indent=1, sort_keys=False) + "\n")
    return path


def read_manifest(path, *, items: bool = True) -> dict:
    """Read the manifest of a store folder (or a manifest.json path itself), local or at a URL.

    items: load the per-item records ("items", "inputs") from their parquet files into lists,
    as version 1 manifests hold them; items=False leaves each as its reference ({file, rows,
    sha256}: what the header-only readers want, e.g. a stage reading its input's "outputs")."""
    from mvpdata.core import location as loc

    path = loc.location(path) if loc.is_url(path) else Path(path)
    if loc.is_dir(path):
        path = loc.join(path, contract.MANIFEST_NAME)
    if not loc.is_file(path):
        raise FileNotFoundError(f"{path}: no manifest (was the stage finished?)")
    try:
        man = json.loads(loc.read_bytes(path).decode())
    except ValueError as exc:
        raise ValueError(f"{path}: manifest is not valid JSON: {exc}") from None
    if items and isinstance(man, dict):
        store = manifest_folder(path)
        for field in contract.RECORD_FILES:
            if isinstance(man.get(field), dict):
                man[field] = manifest_records(man, store, field)
    return man


def manifest_folder(path):
    """The store folder of a store path or of its manifest.json path (local or a URL)."""
    from mvpdata.core import location as loc

    path = loc.location(path) if loc.is_url(path) else Path(path)
    if loc.name(path) == contract.MANIFEST_NAME and not loc.is_dir(path):
        return str(path).rsplit("/", 1)[0] if loc.is_url(path) else Path(path).parent
    return path


def manifest_records(man: dict, store, field: str = "items", *, columns: list[str] | None = None) -> list[dict]:
    """A manifest's per-item records (field "items" or "inputs") as a list of dicts, whether it
    holds them (version 1, or a manifest in memory) or names their parquet file in `store`
    (version 2); columns: only these keys. A file whose bytes differ from the manifest's sha256
    (damaged, replaced) is refused: ValueError naming it."""
    from mvpdata.core import location as loc
    from mvpdata.core import records

    ref = man.get(field)
    if ref is None:
        return []
    if isinstance(ref, list):
        return ref if columns is None else [{k: r[k] for k in columns if k in r} for r in ref if isinstance(r, dict)]
    if not (isinstance(ref, dict) and ref.get("file") == contract.RECORD_FILES.get(field)):
        raise ValueError(f"{store}: the manifest's {field} is neither a list nor {contract.RECORD_FILES.get(field)}")
    where = loc.join(loc.location(store) if loc.is_url(store) else Path(store), ref["file"])
    try:
        data = loc.read_bytes(where) if loc.is_url(where) else _read_plain(where)
    except OSError as exc:
        raise ValueError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if records.sha256_of(data) != ref.get("sha256"):
        raise ValueError(f"{where}: sha256 differs from the manifest (damaged or replaced)")
    return records.read_records(data, columns=columns)


def _read_plain(path: Path) -> bytes:
    from mvpdata.core.files import read_plain

    return read_plain(path)


def manifest_pipeline(path: Path, *, limit: int = 1 << 20) -> dict | None:
    """The `pipeline` field of a local manifest.json (manifest_head), None unless it is an object."""
    value = manifest_head(path, "pipeline", limit=limit)
    return value if isinstance(value, dict) else None


def manifest_head(path: Path, field: str, *, limit: int = 1 << 20):
    """A top-level field of a local manifest.json ("stage", "pipeline", ...), read from the file's
    head alone: a store of 800K objects has a manifest of hundreds of MB, whose per-item records
    come after the header fields (new_manifest's key order, which write_manifest keeps). None
    when the file has no such field in its first `limit` bytes, is not a plain file (a link, a
    fifo), or cannot be read."""
    import stat

    key = f'\n "{field}": '
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        head, size = b"", 1 << 16
        while True:
            head += os.read(fd, size - len(head))
            text = head.decode("utf-8", errors="ignore")
            at = text.find(key)
            if at >= 0:
                try:
                    value, _ = json.JSONDecoder().raw_decode(text, at + len(key))
                    return value
                except ValueError:
                    pass  # cut short by the head read: read more
            if len(head) < size or size >= limit:
                return None  # the whole file, or as far as it is read, holds no complete field
            size = min(2 * size, limit)
    except OSError:
        return None
    finally:
        os.close(fd)


def file_sha256(path) -> str:
    """The sha256 of a file's bytes (a local path or a URL)."""
    from mvpdata.core import location as loc

    h = hashlib.sha256()
    with loc.open_binary(path) as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def inputs_changed(manifest: dict, *, most: int = 3, store=None) -> list[str]:
    """The input files a build read (manifest["inputs"] records with path, size and sha256: the
    meshes, textures and materials) whose bytes are no longer what it read, as "path: why" (at
    most `most`). Cheap first: a stat a file; a file is hashed only where its size still matches
    and its mtime differs from the one recorded (or none was). A missing file, or one that is no
    longer a regular file, has changed; nothing is opened that could block."""
    import stat

    out, seen = [], set()
    if isinstance(manifest.get("inputs"), dict):  # in a parquet file beside the manifest (version 2)
        rows = manifest_records(manifest, store, "inputs", columns=["path", "size", "sha256", "mtime_ns"])
    else:
        rows = manifest.get("inputs") or []
    for r in rows:
        if not isinstance(r, dict) or not {"path", "size", "sha256"} <= set(r) or r["path"] in seen:
            continue
        seen.add(r["path"])
        try:
            st = os.stat(r["path"])
        except OSError:
            out.append(f"{r['path']}: missing")
        else:
            if not stat.S_ISREG(st.st_mode):
                out.append(f"{r['path']}: no longer a regular file")
            elif st.st_size != r["size"]:
                out.append(f"{r['path']}: {st.st_size} bytes, {r['size']} when built")
            elif r.get("mtime_ns") != st.st_mtime_ns and file_sha256(r["path"]) != r["sha256"]:
                out.append(f"{r['path']}: rewritten since it was built")
        if len(out) >= most:
            break
    return out


def file_record(path: Path, name: str | None = None) -> dict:
    """The output record of a plain file (e.g. a trained encoder): its name (name: its path
    relative to the output, for a file in a subfolder), size and sha256."""
    return {"file": name or path.name, "bytes": path.stat().st_size, "sha256": file_sha256(path)}


def output_record(arr, digest: str, block_rows: int) -> dict:
    return {"shape": list(arr.shape), "dtype": str(arr.dtype), "block_rows": int(block_rows), "sha256": digest}


def metadata_hashes(store: str | Path) -> dict[str, str]:
    """{relative path: sha256} of every zarr.json of a local store (its groups' and arrays'
    metadata, attributes included), the resume ledger left out: what a manifest's "metadata" keeps,
    so that a replaced or edited zarr.json is found as damage, not only a changed chunk."""
    import os

    root = Path(store)
    out = {}
    for folder, dirs, files in os.walk(root):
        rel = Path(folder).relative_to(root)
        dirs[:] = sorted(d for d in dirs if not (rel == Path(".") and d == contract.LEDGER_DIR))
        if "zarr.json" in files:
            out[(rel / "zarr.json").as_posix()] = hashlib.sha256((Path(folder) / "zarr.json").read_bytes()).hexdigest()
    return dict(sorted(out.items()))


def seconds_value(value: Any) -> float:
    """value as seconds when it is a finite, non-negative number, else 0.0: a hand-edited or
    cut-short time (a manifest's earlier_seconds, an output's clock) counts nothing."""
    import math

    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0:
        return float(value)
    return 0.0


def format_manifest(man: dict, *, max_failures: int = 20, store=None) -> str:
    """A readable summary of a manifest (store: where its record files are, for a manifest read
    with items=False: only the columns shown are read)."""
    lines = [
        f"stage        {man.get('stage')}",
        f"mvpdata      {man.get('mvpdata_version')}  (git {man.get('git_commit') or 'unknown'})",
        f"created      {man.get('created')}" + (f"  finished {man['finished']}" if man.get("finished") else "")
        + (f"  (and {seconds_value(man.get('earlier_seconds')):.0f} s in killed runs before)"
           if seconds_value(man.get("earlier_seconds")) else ""),
        f"command      {' '.join(man.get('command', []))}",
        f"seed         {man.get('seed')}",
    ]
    made_by = man.get("pipeline")
    if isinstance(made_by, dict):  # a stage of `mvpdata run` or `study`: which file, stage and changes
        variants = made_by.get("variants") or []
        lines.append(f"pipeline     {made_by.get('file')}, stage {made_by.get('stage')}"
                     + (f", variants {','.join(map(str, variants))}" if variants else "")
                     + (f"; stage sha256 {str(made_by['stage_sha256'])[:16]}" if made_by.get("stage_sha256") else ""))
    if man.get("source"):
        lines.append("source       " + ", ".join(f"{k}={v}" for k, v in man["source"].items()))
    lines.append("params       " + ", ".join(f"{k}={v}" for k, v in man.get("params", {}).items()))
    items = manifest_records(man, store, "items", columns=["uid", "status", "reason"])
    failed = [it for it in items if it.get("status") != "ok"]
    lines.append(f"items        {len(items)} ({len(items) - len(failed)} ok, {len(failed)} failed)")
    inputs = manifest_records(man, store, "inputs", columns=["size"])
    lines.append(f"inputs       {len(inputs)} files, {sum(r.get('size', 0) for r in inputs) / 1e6:.1f} MB")
    for k, v in man.get("summary", {}).items():
        lines.append(f"{k:<12} {v}")
    lines.append("outputs")
    for name, rec in man.get("outputs", {}).items():
        if "file" in rec:  # a plain file of a run folder
            lines.append(f"  {name:<10} file     {rec['bytes']:>12,} bytes    sha256 {rec['sha256'][:16]}")
        else:
            lines.append(f"  {name:<10} {rec['dtype']:<8} {str(tuple(rec['shape'])):<18} sha256 {rec['sha256'][:16]}")
    if failed:
        lines.append("failures")
        for it in failed[:max_failures]:
            lines.append(f"  {it.get('uid')}: {it.get('reason')}")
        if len(failed) > max_failures:
            lines.append(f"  ... and {len(failed) - max_failures} more")
    return "\n".join(lines)


def params_match(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Names of parameters that differ between two runs."""
    keys = sorted(set(old) | set(new))
    out = []
    for k in keys:
        a, b = old.get(k), new.get(k)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):  # name the setting inside: train.batch_size
            out += [f"{k}.{d}" for d in params_match(a, b)]
        elif _short(a) and _short(b):
            out.append(f"{k} {json.dumps(a)} -> {json.dumps(b)}")
        else:
            out.append(k)
    return out


def _short(v) -> bool:
    return v is None or isinstance(v, (bool, int, float)) or (isinstance(v, str) and len(v) <= 40)
