"""Where objects come from. `resolve` turns a --source string into a sorted list of Items."""

from __future__ import annotations

from pathlib import Path

from mvpdata.sources import builtin, meshdir, objaverse
from mvpdata.sources.base import Item, LoadError, load_item

__all__ = ["Item", "LoadError", "load_item", "resolve", "describe"]


def resolve(source: str, *, uids: list[str] | None = None, licenses: list[str] | None = None,
            up: str = "auto", download: bool = False, selection=None, report: dict | None = None,
            shard: tuple[int, int] = (0, 1)) -> list[Item]:
    """Items of a source: `builtin:pybullet` (or `builtin:pybullet-textured`, the same meshes under
    pybullet_data's textures), an Objaverse root, or a folder of meshes.

    uids restricts the items to those ids (for any source); licenses filters Objaverse objects by
    their annotated licence; selection (objaverse.Selection) picks by the annotations, its report
    going into `report`. shard: an Objaverse root lists only that slice's objects (a caller
    still cuts every source's items by slice: mvpdata.core.parallel.slice_of)."""
    if source in ("builtin:pybullet", "builtin"):
        found = builtin.items()
    elif source == "builtin:pybullet-textured":
        found = builtin.textured_items()
    elif source.startswith("builtin:"):
        raise LoadError(f"unknown builtin source {source!r} (known: builtin:pybullet, builtin:pybullet-textured)")
    else:
        root = Path(source)
        if not root.is_dir():
            raise LoadError(f"{source}: no such folder")
        if objaverse.find_base(root) is not None:
            return objaverse.items(root, uids=uids, licenses=licenses, download_missing=download, selection=selection,
                                   report=report, shard=shard)
        found = meshdir.items(root, up=up)
    if licenses is not None:
        raise LoadError("--license needs an Objaverse root with annotations")
    if selection is not None and selection.active():
        raise LoadError("selecting by annotations (--min-likes, --lvis, --quality, --limit, ...) needs an Objaverse root")
    if uids is not None:
        # a uid the source lacks is an item that fails with the reason (recorded in the manifest,
        # the rest built), as an Objaverse uid missing from disk is; never silently dropped
        wanted, known = set(uids), {it.uid for it in found}
        found = [it for it in found if it.uid in wanted] + [
            Item(uid=u, path="", extra={"error": f"uid {u} not found in {source}"}) for u in sorted(wanted - known)]
    return found


def describe(source: str) -> dict:
    """What the manifest says about a source."""
    if source.startswith("builtin:"):
        return {"kind": "builtin", "name": source, "pybullet": _dist_version("pybullet")}
    root = Path(source)
    kind = "objaverse" if objaverse.find_base(root) is not None else "mesh-folder"
    return {"kind": kind, "root": str(root.resolve())}


def _dist_version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None
