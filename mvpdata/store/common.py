"""Helpers shared by the store layouts: codecs, array creation, string arrays, schema checks."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np


def codec(level: int = 1, cname: str = "lz4"):
    """The compressor used for numeric arrays: blosc (lz4 by default: fast to write), byte-shuffled."""
    from zarr.codecs import BloscCodec, BloscShuffle

    return BloscCodec(cname=cname, clevel=level, shuffle=BloscShuffle.shuffle)


#: chunk keys "c.0.0.0" beside zarr.json instead of "c/0/0/0": no folder a shard per dimension
#: (0.63 folders a sample in a views store of 16-sample shards), the same bytes
FLAT_KEYS = {"name": "default", "separator": "."}


def create_array(group, name: str, *, shape, dtype, chunks, shards=None, level: int = 1, cname: str = "lz4",
                 fill_value=0):
    """A zarr v3 array in group, sharded where shards is given, its chunk keys flat (FLAT_KEYS)."""
    kwargs = dict(name=name, shape=tuple(shape), dtype=dtype, chunks=tuple(chunks), fill_value=fill_value,
                  compressors=[codec(level, cname)], overwrite=True, chunk_key_encoding=FLAT_KEYS)
    if shards is not None:
        kwargs["shards"] = tuple(shards)
    return group.create_array(**kwargs)


def write_strings(group, name: str, values: list[str]):
    """A 1-D array of variable-length UTF-8 strings (one chunk)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arr = group.create_array(name=name, shape=(len(values),), dtype=str, chunks=(max(1, len(values)),),
                                 overwrite=True, chunk_key_encoding=FLAT_KEYS)
        if values:
            arr[:] = np.array(values, dtype=object)
    return arr


def read_strings(arr) -> list[str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [str(x) for x in arr[:]] if arr.shape[0] else []


def check_schema(group, path: str | Path, schema: str, version: int) -> None:
    """Raise a clear error if a store is not of the expected schema."""
    attrs = dict(group.attrs)
    got = attrs.get("schema")
    if got != schema:
        raise ValueError(f"{path}: not a {schema} store (schema {got!r})")
    if attrs.get("schema_version", 0) > version:
        raise ValueError(f"{path}: {schema} version {attrs.get('schema_version')} is newer than this mvpdata reads ({version})")


class StoreReadError(ValueError):
    """A store or one of its samples cannot be read: the message names the store, the sample and why."""


def open_group_read(path, kind: str):
    """A store's zarr group opened read-only (a local folder or a URL, mvpdata.core.location), or a
    clear error naming the store and what is wrong."""
    import zarr

    from mvpdata.core import location as loc

    path = loc.location(path)
    if not loc.exists(path):
        raise FileNotFoundError(f"{path}: no such {kind}")
    if not loc.is_dir(path):
        raise StoreReadError(f"{path}: a file, not a {kind} (a folder)")
    try:
        return zarr.open_group(str(path), mode="r")
    except Exception as exc:  # a missing or damaged zarr.json
        raise StoreReadError(f"{path}: not a readable {kind} (zarr.json missing or damaged: {type(exc).__name__})") from None


def read_error(path: Path, what: str, exc: Exception) -> StoreReadError:
    """The error for a sample that cannot be read (a truncated chunk, a decompression failure)."""
    return StoreReadError(f"{path}: {what} cannot be read ({type(exc).__name__}: {exc}); the store is damaged: "
                          "rerun the command that made it")


def expand_stores(spec, kind: str = "store") -> list:
    """Store locations from a path or URL, a glob pattern ('data/views-*.zarr',
    's3://bucket/views-*.zarr') or a list of either, in the order given (a pattern's matches
    sorted): Paths for local stores, URL strings for the others (mvpdata.core.location). Many
    stores made in shards read as one data set."""
    from mvpdata.core import location as loc

    items = list(spec) if isinstance(spec, (list, tuple)) else [spec]
    out: list = []
    for it in items:
        s = str(it)
        pattern = s.split("://", 1)[-1] if loc.is_url(s) else s
        if any(c in pattern for c in "*?["):
            found = loc.glob(s)
            if not found:
                raise FileNotFoundError(f"{s}: no {kind} matches this pattern")
            out += found
        else:
            out.append(loc.location(s))
    seen = set()
    for p in out:
        key = loc.canonical(p)
        if key in seen:
            raise ValueError(f"{p}: given twice")
        seen.add(key)
    if not out:
        raise ValueError(f"no {kind} given")
    return out


class ConcatStores:
    """Several datasets of one kind read as one: items in the order of the stores, then of each
    store's items; `attrs` are the first store's, and `same` names attributes that must agree."""

    def __init__(self, parts: list, paths: list[Path], same: tuple[str, ...]):
        import bisect

        self.parts, self.paths = parts, paths
        first = parts[0].attrs
        for p, path in zip(parts[1:], paths[1:]):
            for key in same:
                if p.attrs.get(key) != first.get(key):
                    raise ValueError(f"{path}: {key} {p.attrs.get(key)!r} differs from {paths[0]}'s "
                                     f"{first.get(key)!r}; stores read as one must agree")
        seen: dict = {}
        for p, path in zip(parts, paths):
            for key in (p.item_keys() if hasattr(p, "item_keys") else ()):
                other = seen.setdefault(key, path)
                if other is not path:
                    raise ValueError(f"{path} and {other} both hold {key!r}: stores read as one must not repeat an "
                                     "item (does a pattern match a merged store and its own shards?)")
        self.attrs = dict(first)
        self._ends = []
        n = 0
        for p in parts:
            n += len(p)
            self._ends.append(n)
        self._bisect = bisect.bisect_right

    def __len__(self) -> int:
        return self._ends[-1] if self._ends else 0

    def _locate(self, i: int) -> tuple[int, int]:
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} items")
        k = self._bisect(self._ends, i)
        return k, i - (self._ends[k - 1] if k else 0)

    def __getitem__(self, i: int):
        k, j = self._locate(int(i))
        return self.parts[k][j]
