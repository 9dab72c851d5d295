"""Objaverse as the `objaverse` package lays it out on disk, with optional download through it.

Layout: `<root>/hf-objaverse-v1/object-paths.json.gz` maps uid -> `glbs/<000-xxx>/<uid>.glb`;
annotations are gzipped JSON shards `<root>/hf-objaverse-v1/metadata/<000-xxx>.json.gz`, each a
dict uid -> annotation (name, license, tags, faceCount, ...). `root` may also be the
`hf-objaverse-v1` folder itself.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from mvpdata.sources.base import Item, LoadError

PATHS_FILE = "object-paths.json.gz"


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
            with gzip.open(shard, "rt") as fh:
                out.update(json.load(fh))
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
          download_missing: bool = False) -> list[Item]:
    """Objects of a local Objaverse root, sorted by uid.

    uids: select these (a uid not on disk still becomes an item, which fails to load with the
    reason "not downloaded"); licenses: keep objects whose annotated licence is one of these
    (needs annotations); without uids, only objects present on disk are listed."""
    base = find_base(root)
    if base is None:
        raise LoadError(f"{root}: not an Objaverse root (no {PATHS_FILE})")
    with gzip.open(base / PATHS_FILE, "rt") as fh:
        paths: dict[str, str] = json.load(fh)
    ann = load_annotations(base)
    if uids is None:
        selected = sorted(u for u, rel in paths.items() if (base / rel).is_file())
    else:
        selected = sorted(set(uids))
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
