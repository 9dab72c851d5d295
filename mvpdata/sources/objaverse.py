"""Objaverse as the `objaverse` package lays it out on disk, with optional download through it.

Layout: `<root>/hf-objaverse-v1/object-paths.json.gz` maps uid -> `glbs/<000-xxx>/<uid>.glb`;
annotations are gzipped JSON shards `<root>/hf-objaverse-v1/metadata/<000-xxx>.json.gz`, each a
dict uid -> annotation (name, license, tags, faceCount, vertexCount, likeCount, viewCount,
staffpickedAt, ...); the LVIS categories are `<root>/hf-objaverse-v1/lvis-annotations.json.gz`
(category -> uids), as the objaverse package's load_lvis_annotations reads them. `root` may also
be the `hf-objaverse-v1` folder itself.

Picking a subset (the paper's 200K of 800K, or an 18K small set): `Selection`, applied by
`select` to the annotations: licence, annotated face and vertex counts, likes, views, staff
picks, LVIS categories, a quality list (a CSV or parquet file of uid and score, e.g.
Objaverse++'s), then `limit` objects drawn from what is left with the seed. The report (how many
each rule dropped) goes into the build's manifest.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from mvpdata.configs.stages import Selection
from mvpdata.sources.base import Item, LoadError

PATHS_FILE = "object-paths.json.gz"
LVIS_FILE = "lvis-annotations.json.gz"


def load_lvis(base: Path) -> dict[str, list[str]]:
    """category -> uids, from lvis-annotations.json.gz (empty if absent)."""
    path = base / LVIS_FILE
    if not path.is_file():
        return {}
    with gzip.open(path, "rt") as fh:
        return json.load(fh)


def load_quality(path: str | Path) -> dict[str, float]:
    """uid -> score from a CSV (columns uid and score, or uid and the first numeric column) or a
    parquet file."""
    path = Path(path)
    if not path.is_file():
        raise LoadError(f"{path}: no such quality file")
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        rows = pq.read_table(path).to_pylist()
    else:
        import csv

        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    cols = list(rows[0])
    uid_col = next((c for c in cols if c.lower() in ("uid", "object_uid", "id")), None)
    score_col = next((c for c in cols if c.lower() in ("score", "quality", "quality_score")), None)
    if uid_col is None or score_col is None:
        raise LoadError(f"{path}: needs a uid column and a score (or quality) column, found {', '.join(cols)}")
    out = {}
    for r in rows:
        try:
            out[str(r[uid_col])] = float(r[score_col])
        except (TypeError, ValueError):
            raise LoadError(f"{path}: score {r[score_col]!r} of {r[uid_col]} is not a number") from None
    return out


def select(uids: list[str], ann: dict[str, dict], sel: Selection, *, lvis: dict[str, list[str]] | None = None,
           quality: dict[str, float] | None = None) -> tuple[list[str], dict]:
    """(kept uids, sorted; report) after each rule of sel in turn, then the seeded limit.
    The report counts what each rule dropped; an object without the annotation a rule needs is
    dropped by that rule."""
    import numpy as np

    kept = sorted(set(uids))
    report = {"considered": len(kept), "dropped": {}, "settings": sel.to_dict()}

    def rule(name: str, keep) -> None:
        nonlocal kept
        before = len(kept)
        kept = [u for u in kept if keep(u)]
        report["dropped"][name] = before - len(kept)

    def num(u: str, key: str):
        v = ann.get(u, {}).get(key)
        return v if isinstance(v, (int, float)) else None

    if sel.licenses is not None:
        wanted = {x.strip().lower() for x in sel.licenses}
        rule("license", lambda u: str(ann.get(u, {}).get("license", "")).lower() in wanted)
    for key, lo, hi, name in (("faceCount", sel.min_faces, sel.max_faces, "faces"),
                              ("vertexCount", sel.min_vertices, sel.max_vertices, "vertices")):
        if lo is not None or hi is not None:
            rule(name, lambda u, key=key, lo=lo, hi=hi: num(u, key) is not None and (lo is None or num(u, key) >= lo)
                 and (hi is None or num(u, key) <= hi))
    if sel.min_likes is not None:
        rule("likes", lambda u: (num(u, "likeCount") or 0) >= sel.min_likes)
    if sel.min_views is not None:
        rule("views", lambda u: (num(u, "viewCount") or 0) >= sel.min_views)
    if sel.staff_picks:
        rule("staff_picks", lambda u: bool(ann.get(u, {}).get("staffpickedAt")))
    if sel.lvis is not None:
        cats = set(sel.lvis) or set(lvis or {})
        unknown = sorted(set(sel.lvis) - set(lvis or {}))
        if unknown:
            raise LoadError(f"--lvis: no LVIS category {', '.join(unknown[:5])} in the annotations")
        members = {u for c in cats for u in (lvis or {}).get(c, [])}
        rule("lvis", lambda u: u in members)
    if sel.min_quality is not None:
        q = quality or {}
        rule("quality", lambda u: q.get(u, float("-inf")) >= sel.min_quality)
    if sel.limit is not None and len(kept) > sel.limit:
        rng = np.random.default_rng(sel.seed)
        pick = sorted(rng.choice(len(kept), size=sel.limit, replace=False).tolist())
        report["dropped"]["limit"] = len(kept) - sel.limit
        kept = [kept[i] for i in pick]
    report["kept"] = len(kept)
    return kept, report


def find_base(root: str | Path) -> Path | None:
    """The folder holding object-paths.json.gz under root, or None if root is no Objaverse root."""
    root = Path(root)
    for cand in (root, root / "hf-objaverse-v1"):
        if (cand / PATHS_FILE).is_file():
            return cand
    return None


def load_annotations(base: Path) -> dict[str, dict]:
    """uid -> annotation from every metadata shard present (empty if there are none)."""
    out: dict[str, dict] = {}
    meta = base / "metadata"
    if meta.is_dir():
        for shard in sorted(meta.glob("*.json.gz")):
            try:
                with gzip.open(shard, "rt") as fh:
                    got = json.load(fh)
            except (OSError, EOFError, ValueError) as exc:
                raise LoadError(f"{shard}: not a gzipped JSON annotation shard ({type(exc).__name__}: {exc})") from None
            if not isinstance(got, dict):
                raise LoadError(f"{shard}: not an object of uid -> annotation")
            out.update(got)
    return out


def download(uids: list[str], root: Path, processes: int = 1) -> None:
    """Fetch missing objects through the `objaverse` package into root (needs network)."""
    try:
        import objaverse
    except ImportError:
        raise LoadError("--download needs the 'objaverse' package: pip install objaverse") from None
    objaverse.BASE_PATH = str(root)
    objaverse._VERSIONED_PATH = str(Path(root) / "hf-objaverse-v1")
    objaverse.load_objects(uids=uids, download_processes=processes)


def items(root: str | Path, *, uids: list[str] | None = None, licenses: list[str] | None = None,
          download_missing: bool = False, selection: Selection | None = None, report: dict | None = None,
          shard: tuple[int, int] = (0, 1)) -> list[Item]:
    """Objects of a local Objaverse root, sorted by uid.

    uids: select these (a uid not on disk still becomes an item, which fails to load with the
    reason "not downloaded"); licenses: keep objects whose annotated licence is one of these
    (needs annotations); without uids, only objects present on disk are listed (with a
    selection, every annotated object is considered, and the selected ones missing on disk are
    fetched with download_missing, else fail as "not downloaded"). report, if given, receives
    the selection's report. shard (I, N): only the objects of slice I of N (a `--shard` task), cut
    before any file is looked at, so a task stats and fetches its own slice only; a selection
    rule is still applied to the whole pool first (a --limit draws from all of it).

    The annotations (metadata/*.json.gz: 7.7 KB of memory an object once loaded, 77 GB at
    Objaverse-XL's 10M) are read only when a selection rule or a licence filter needs them; an
    item then records its licence, and otherwise none."""
    from mvpdata.core.parallel import slice_of

    base = find_base(root)
    if base is None:
        raise LoadError(f"{root}: not an Objaverse root (no {PATHS_FILE})")
    with gzip.open(base / PATHS_FILE, "rt") as fh:
        paths: dict[str, str] = json.load(fh)
    needs = (selection is not None and selection.active()) or licenses is not None
    ann = load_annotations(base) if needs else {}
    if selection is not None and selection.active():
        if not ann:
            raise LoadError(f"{base}: selecting objects needs annotations under {base / 'metadata'}")
        pool = uids if uids is not None else sorted(set(ann) & set(paths))
        quality = load_quality(selection.quality) if selection.quality else None
        if selection.min_quality is not None and quality is None:
            raise LoadError("--min-quality needs --quality FILE")
        lvis = load_lvis(base) if selection.lvis is not None else None
        if selection.lvis is not None and not lvis:
            raise LoadError(f"{base}: --lvis needs {base / LVIS_FILE}")
        uids, rep = select(pool, ann, selection, lvis=lvis, quality=quality)
        if report is not None:
            report.update(rep)
    if uids is None:
        selected = sorted(u for u, rel in paths.items() if slice_of(u, shard) and (base / rel).is_file())
    else:
        selected = sorted(u for u in set(uids) if slice_of(u, shard))
        if download_missing:
            missing = [u for u in selected if u in paths and not (base / paths[u]).is_file()]
            if missing:
                download(missing, base.parent)
    if licenses is not None:
        if not ann:
            raise LoadError(f"{base}: --license needs annotations under {base / 'metadata'}")
        wanted = {x.strip().lower() for x in licenses}
        selected = [u for u in selected if str(ann.get(u, {}).get("license", "")).lower() in wanted]
    out = []
    for u in selected:
        rel = paths.get(u)
        path = str(base / rel) if rel else str(base / "glbs" / f"{u}.glb")
        lic = ann.get(u, {}).get("license")
        out.append(Item(uid=u, path=path, kind="mesh", up="y", license=lic,
                        extra={} if rel else {"error": f"uid {u} not in {PATHS_FILE}"}))
    return out


# --- a selection written once, read by every task of an array -----------------------------------

#: what `build-objaverse --select-to FILE` writes and `--uids FILE.parquet` reads
SELECTION_SCHEMA = "mvpdata.selection/1"


def selection_records(found: list[Item], root: str | Path | None) -> list[dict]:
    """The rows of a selection file: each item's uid, its file (relative to the source root when
    it lies under it, so the file works wherever the root is mounted), kind, up axis, licence,
    and the 64-bit key --shard slices by (so a task picks its slice without hashing every uid)."""
    from mvpdata.core.parallel import slice_key

    base = Path(root).resolve() if root is not None else None
    rows = []
    for it in found:
        p = Path(it.path) if it.path else None
        try:
            rel = "" if p is None else str(p) if base is None else p.resolve().relative_to(base).as_posix()
        except ValueError:
            rel = str(p)
        row = {"uid": it.uid, "path": rel, "kind": it.kind, "up": it.up, "license": it.license,
               "slice_key": slice_key(it.uid)}
        if it.extra.get("error"):
            row["error"] = it.extra["error"]
        rows.append(row)
    return rows


def selection_items(file: str | Path, root: str | Path, shard: tuple[int, int] = (0, 1)) -> list[Item]:
    """The items of slice `shard` of a selection file, its paths resolved against `root`. Reads
    the slice keys as one column and only the slice's rows; the slice's keys are checked against
    its uids (every task checks its own, so an edited file cannot drop an object unseen)."""
    import numpy as np

    from mvpdata.core import records
    from mvpdata.core.files import read_plain
    from mvpdata.core.parallel import slice_key

    try:
        data = read_plain(file, links=True)
        keys = records.read_array(data, "slice_key").astype(np.uint64)
    except (OSError, ValueError, KeyError) as exc:
        raise LoadError(f"{file}: not a selection file written by --select-to ({type(exc).__name__}: {exc})") from None
    i, n = shard
    rows = np.nonzero(keys % np.uint64(n) == np.uint64(i))[0] if n > 1 else np.arange(len(keys))
    base = Path(root)
    out = []
    for r in records.read_records(data, rows=rows):
        uid = r.get("uid")
        if not isinstance(uid, str) or slice_key(uid) != r.get("slice_key"):
            raise LoadError(f"{file}: row for {uid!r} has a slice key that is not its uid's (the file was edited)")
        rel = str(r.get("path") or "")
        path = str(base / rel) if rel and not Path(rel).is_absolute() else rel
        extra = {"error": r["error"]} if r.get("error") else {}
        out.append(Item(uid=uid, path=path, kind=str(r.get("kind") or "mesh"), up=str(r.get("up") or "y"),
                        license=r.get("license"), extra=extra))
    return out
