"""The point-cloud store: ragged, shard-aligned arrays of coloured points with normals.

Layout (zarr v3 group, see docs/points.md):
  xyz      float32 (G*B*N, 3)  world metres      \
  rgb      uint8   (G*B*N, 3)  sRGB               > one shard per group of B objects, one chunk
  normals  float32 (G*B*N, 3)  unit vectors      /  per N points (N = points per object)
  offsets  int64   (M, 2)      [start, stop) of object i's points
  status   uint8   (M,)        1 ok, 0 failed
  uids     str     (M,)
Object i belongs to group i // B, whose points are packed from row (i // B) * B * N; the rest of
the group's region stays zero-filled. Because a group's region is fixed in advance, every writer
writes whole shards and never waits for another.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.core.location import location
from mvpdata.core.manifest import block_digest
from mvpdata.store.common import (
    ConcatStores,
    check_schema,
    create_array,
    expand_stores,
    open_group_read,
    read_error,
    read_strings,
    write_strings,
)

POINT_ARRAYS = ("xyz", "rgb", "normals")
_DTYPES = {"xyz": np.float32, "rgb": np.uint8, "normals": np.float32}


def _chunk_objects(objects_per_shard: int) -> int:
    """Objects per inner chunk: 4 (fewer, larger chunks write faster; a reader fetches 4 at most)."""
    for k in (4, 2):
        if objects_per_shard % k == 0:
            return k
    return 1


def create_points_store(path: str | Path, *, n_objects: int, points_per_object: int, objects_per_shard: int,
                        attrs: dict | None = None):
    """Create an empty point store for n_objects objects of at most points_per_object points."""
    import zarr

    n_groups = max(1, -(-n_objects // objects_per_shard))
    region = objects_per_shard * points_per_object
    root = zarr.open_group(str(path), mode="w", zarr_format=3)
    for name in POINT_ARRAYS:
        create_array(root, name, shape=(n_groups * region, 3), dtype=_DTYPES[name],
                     chunks=(points_per_object * _chunk_objects(objects_per_shard), 3), shards=(region, 3))
    root.attrs.update({
        "schema": contract.POINTS_SCHEMA, "schema_version": contract.POINTS_SCHEMA_VERSION,
        "n_objects": n_objects, "points_per_object": points_per_object, "objects_per_shard": objects_per_shard,
        "n_groups": n_groups, "complete": False, **(attrs or {}),
    })
    return root


class PointsWriter:
    """A point store opened once for writing many groups (merge writes every group of a store:
    opening the group and its three arrays again for each cost milliseconds a group)."""

    def __init__(self, path: str | Path):
        import zarr

        root = zarr.open_group(str(path), mode="r+")
        self.points_per_object = int(root.attrs["points_per_object"])
        self.objects_per_shard = int(root.attrs["objects_per_shard"])
        self.arrays = {name: root[name] for name in POINT_ARRAYS}

    def write(self, group_index: int, clouds: list) -> tuple[list[tuple[int, int]], dict[str, bytes]]:
        """write_points_group through the arrays opened once."""
        return _write_group(self.arrays, self.points_per_object, self.objects_per_shard, group_index, clouds)


def write_points_group(path: str | Path, group_index: int, clouds: list) -> tuple[list[tuple[int, int]], dict[str, bytes]]:
    """Write one group's clouds (PointCloud or None for a failed object) as whole shards.

    Returns each object's [start, stop) rows and the block digest of each array's region."""
    w = PointsWriter(path)
    return w.write(group_index, clouds)


def _write_group(arrays: dict, n: int, b: int, group_index: int, clouds: list):
    region = n * b
    base = group_index * region
    bufs = {name: np.zeros((region, 3), _DTYPES[name]) for name in POINT_ARRAYS}
    offsets = []
    pos = 0
    for pc in clouds:
        k = 0 if pc is None else len(pc)
        if k > n:
            raise ValueError(f"cloud of {k} points exceeds the store's {n} points per object")
        if k:
            bufs["xyz"][pos:pos + k] = pc.xyz
            bufs["rgb"][pos:pos + k] = pc.rgb
            bufs["normals"][pos:pos + k] = pc.normals
        offsets.append((base + pos, base + pos + k))
        pos += k
    digests = {}
    for name in POINT_ARRAYS:
        arrays[name][base:base + region] = bufs[name]
        digests[name] = block_digest(bufs[name])
    return offsets, digests


def finalize_points_store(path: str | Path, *, uids: list[str], offsets: np.ndarray, status: np.ndarray) -> dict:
    """Write the per-object index arrays and mark the store complete; returns the index arrays."""
    import zarr

    root = zarr.open_group(str(path), mode="r+")
    m = len(uids)
    off = np.asarray(offsets, dtype=np.int64).reshape(m, 2)
    st = np.asarray(status, dtype=np.uint8).reshape(m)
    create_array(root, "offsets", shape=(m, 2), dtype=np.int64, chunks=(max(1, m), 2))[:] = off
    create_array(root, "status", shape=(m,), dtype=np.uint8, chunks=(max(1, m),))[:] = st
    write_strings(root, "uids", list(uids))
    root.attrs["complete"] = True
    return {"offsets": off, "status": st, "uids": np.array(uids, dtype=object)}


class PointsStore(Sequence):
    """A read-only sequence over a point store's objects.

    Item i is (uid, xyz (N, 3) float32 world metres, rgb (N, 3) uint8). By default only objects
    that were built successfully are listed (`include_failed=True` lists all, failed ones empty).
    `normals(i)` gives the (N, 3) float32 normals of item i."""

    def __init__(self, path: str | Path, *, include_failed: bool = False):

        self.path = location(path)
        self._root = open_group_read(self.path, "point store")
        check_schema(self._root, self.path, contract.POINTS_SCHEMA, contract.POINTS_SCHEMA_VERSION)
        if not self._root.attrs.get("complete"):
            raise ValueError(f"{self.path}: the build is not finished (run the same command again to resume it)")
        self.attrs = dict(self._root.attrs)
        self._offsets = self._root["offsets"][:]
        self._status = self._root["status"][:]
        self._uids = read_strings(self._root["uids"])
        self._index = np.arange(len(self._uids)) if include_failed else np.nonzero(self._status == 1)[0]
        self._arrays = {name: self._root[name] for name in POINT_ARRAYS}

    def __len__(self) -> int:
        return len(self._index)

    @property
    def uids(self) -> list[str]:
        return [self._uids[j] for j in self._index]

    def item_keys(self) -> list:
        """What names an object across stores: its uid."""
        return self.uids

    def _rows(self, i: int) -> tuple[int, int]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} objects")
        a, b = self._offsets[self._index[i]]
        return int(a), int(b)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        a, b = self._rows(i)
        uid = self._uids[self._index[i]]
        try:
            return uid, self._arrays["xyz"][a:b], self._arrays["rgb"][a:b]
        except Exception as exc:
            raise read_error(self.path, f"object {i} ({uid})", exc) from None

    def spans(self, indices) -> list[tuple[str, str, int, int]]:
        """(store, uid, start row, stop row) of each object i: all a reader needs to read it
        with read_spans, without this store's index (what render-views hands each work unit, so a
        unit's cost does not grow with the store)."""
        store = str(self.path)
        return [(store, self._uids[self._index[int(i)]], *self._rows(int(i))) for i in indices]

    def get_many(self, indices) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """self[i] for each i, reading each run of neighbouring objects in one slice per array
        (an object is a slice of a chunk of several: reading them one by one decompresses each
        chunk several times)."""
        return read_spans(self.spans(indices), arrays=self._arrays)

    def normals(self, i: int) -> np.ndarray:
        a, b = self._rows(i)
        return self._arrays["normals"][a:b]


class ManyPoints(ConcatStores):
    """Several point stores (e.g. built in shards) as one PointsStore: objects in store order."""

    def __init__(self, paths: list, *, include_failed: bool = False):
        parts = [PointsStore(p, include_failed=include_failed) for p in paths]
        super().__init__(parts, paths, same=())

    @property
    def uids(self) -> list[str]:
        return [u for p in self.parts for u in p.uids]

    def spans(self, indices) -> list[tuple[str, str, int, int]]:
        out: list = [None] * len(indices)
        by_part: dict[int, list[tuple[int, int]]] = {}
        for pos, i in enumerate(indices):
            k, j = self._locate(int(i))
            by_part.setdefault(k, []).append((pos, j))
        for k, rows in by_part.items():
            for (pos, _), span in zip(rows, self.parts[k].spans([j for _, j in rows])):
                out[pos] = span
        return out

    def get_many(self, indices) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return read_spans(self.spans(indices))

    def normals(self, i: int) -> np.ndarray:
        k, j = self._locate(int(i))
        return self.parts[k].normals(j)


def read_spans(spans: list[tuple[str, str, int, int]], *, arrays: dict | None = None) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(uid, xyz (n, 3) float32, rgb (n, 3) uint8) of each (store, uid, start, stop) span, as
    PointsStore.spans gives them. Reads each run of neighbouring objects of a store in one slice
    per array, and opens only the xyz and rgb arrays' metadata: O(1) files whatever the store's
    size (its uid and offset index is not read). arrays: the store's opened arrays, when there
    is one store and its caller has them."""
    by_store: dict[str, set[tuple[int, int]]] = {}
    for store, _, a, b in spans:
        by_store.setdefault(store, set()).add((int(a), int(b)))
    read: dict[tuple[str, int, int], tuple[np.ndarray, np.ndarray]] = {}
    for store, rows in by_store.items():
        arrs = arrays if arrays is not None and len(by_store) == 1 else _open_arrays(store, ("xyz", "rgb"))
        runs: list[list[tuple[int, int]]] = []
        for a, b in sorted(rows):
            # objects are packed in index order; a run goes on while the next starts where it ended
            if runs and runs[-1][-1][1] == a:
                runs[-1].append((a, b))
            else:
                runs.append([(a, b)])
        for run in runs:
            lo, hi = run[0][0], run[-1][1]
            try:
                xyz, rgb = arrs["xyz"][lo:hi], arrs["rgb"][lo:hi]
            except Exception as exc:
                raise read_error(store, f"rows {lo}..{hi}", exc) from None
            for a, b in run:
                read[(store, a, b)] = (xyz[a - lo:b - lo], rgb[a - lo:b - lo])
    return [(uid, *read[(store, int(a), int(b))]) for store, uid, a, b in spans]


def _open_arrays(store: str, names: tuple[str, ...]) -> dict:
    import zarr

    from mvpdata.core import location as loc

    try:
        return {name: zarr.open_array(str(loc.join(loc.location(store), name)), mode="r") for name in names}
    except Exception as exc:
        raise read_error(store, f"arrays {', '.join(names)}", exc) from None


def open_points(path, *, include_failed: bool = False) -> PointsStore | ManyPoints:
    """Open a point store written by build-objaverse, build-3dfront or build-scenes; a list of
    stores or a glob pattern ('points-*.zarr', as shards are named) opens them as one
    (ManyPoints), in order. Two stores holding one uid are refused, naming both."""
    paths = expand_stores(path, "point store")
    if len(paths) == 1:
        return PointsStore(paths[0], include_failed=include_failed)
    return ManyPoints(paths, include_failed=include_failed)
