"""The views store: RVT ten-channel virtual views, kept as only what cannot be recomputed.

Layout (zarr v3 group, see docs/views.md), for S samples of V views of H x W pixels:
  rgb     uint8   (S, V, 3, H, W)  composited RGB x 255, rounded
  depth   uint16  (S, V, H, W)     nearest point's depth d in [0, 2] as round(d * 32767) + 1; 0 empty
  xyz     float16 (S, V, 3, H, W)  only in xyz_mode "composite": RVT's composited cube xyz
  uid     str (S,), object uid ('+'-joined for a scene); render int32 (S,); status uint8 (S,)
  members int64 (S, M) point-store indices of the sample's objects; aug float32 (S, M, 5) yaw (rad),
          scale, translation xyz (m) of each
rgb, depth, xyz: one chunk per sample, `samples_per_shard` samples per shard, each shard written
whole by the worker that rendered it. members, aug, render: written once when the render
finishes, one shard each. Chunk keys are flat ("c.0.0.0.0.0").
What the reader recomputes: the pixel-location channels (constants), the depth channel (depth
minus its mean over filled pixels, -1 where empty) and, in xyz_mode "depth", channels 0-2 as
the pixel centres unprojected at the stored depth (`mvpdata.ops.render.depth_to_xyz`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mvpdata import contract
from mvpdata.core.location import location
from mvpdata.core.manifest import block_digest
from mvpdata.core.seeds import item_rng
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

DEPTH_SCALE = 32767.0


def encode_sample(views: np.ndarray, means: np.ndarray, filled: np.ndarray, xyz_mode: str) -> dict[str, np.ndarray]:
    """(V, 10, H, W) float32 views, their (V,) mean depths and (V, H, W) filled mask (as
    render_views_and_means gives them) -> the stored arrays of one sample: rgb uint8
    rint(clip(rgb, 0, 1) * 255); depth uint16 rint(clip(absolute depth, 0, 2) * DEPTH_SCALE) + 1,
    0 where empty; in composite mode xyz float16. One compiled pass (kernels.encode_views)."""
    from mvpdata.ops import kernels

    v, _, h, w = views.shape
    out = {"rgb": np.empty((v, 3, h, w), np.uint8), "depth": np.empty((v, h, w), np.uint16)}
    kernels.encode_views(np.ascontiguousarray(views, np.float32), np.ascontiguousarray(means, np.float32),
                         np.ascontiguousarray(filled, np.bool_), np.float32(DEPTH_SCALE), out["rgb"], out["depth"])
    if xyz_mode == "composite":
        out["xyz"] = views[:, contract.CH_XYZ].astype(np.float16)
    return out


def encode_sample_numpy(views: np.ndarray, means: np.ndarray, filled: np.ndarray) -> dict[str, np.ndarray]:
    """The NumPy statement of encode_sample's rgb and depth (the tests hold the kernel to it)."""
    absolute = views[:, contract.CH_DEPTH] + means[:, None, None]
    depth = np.where(filled, np.rint(np.clip(absolute, 0, 2) * DEPTH_SCALE) + 1, 0).astype(np.uint16)
    return {"rgb": np.rint(np.clip(views[:, contract.CH_RGB], 0, 1) * 255).astype(np.uint8), "depth": depth}


def decode_stored(rgb: np.ndarray, depth: np.ndarray, views: tuple[str, ...]) -> torch.Tensor:
    """One stored sample in depth mode, (V, 3, H, W) uint8 and (V, H, W) uint16 as read from the
    store -> (V, 10, H, W) float32, by a compiled one-pass kernel (what the reader uses)."""
    from mvpdata.ops import kernels
    from mvpdata.ops.render import location_values, view_axes

    s = depth.shape[-1]
    out = torch.empty(len(views), contract.NUM_CHANNELS, s, s, dtype=torch.float32)
    loc_view, loc_lin = location_values(tuple(views), s)
    kernels.decode_views(np.ascontiguousarray(rgb), np.ascontiguousarray(depth), view_axes(views),
                         np.float32(DEPTH_SCALE), loc_view, loc_lin, out.numpy())
    return out


def decode_sample(rgb: torch.Tensor, depth: torch.Tensor, xyz: torch.Tensor | None, views: tuple[str, ...]) -> torch.Tensor:
    """Stored arrays of one or more samples (..., V, 3, H, W) uint8, (..., V, H, W) uint16 (as int32)
    -> (..., V, 10, H, W) float32 views, as render_views gives them (torch, any batch shape)."""
    from mvpdata.ops.render import depth_to_xyz, location_channels

    filled = depth > 0
    absolute = (depth.to(torch.float32) - 1.0) / DEPTH_SCALE
    s = depth.shape[-1]
    dev = depth.device
    out = torch.empty(*depth.shape[:-2], contract.NUM_CHANNELS, s, s, dtype=torch.float32, device=dev)
    out[..., contract.CH_RGB, :, :] = rgb.to(torch.float32) / 255.0
    n = filled.sum((-1, -2)).clamp_min(1)
    mean = torch.where(filled, absolute, torch.zeros((), device=dev)).sum((-1, -2)) / n
    out[..., contract.CH_DEPTH, :, :] = torch.where(filled, absolute - mean[..., None, None],
                                                   torch.full((), contract.EMPTY_DEPTH, device=dev))
    if xyz is None:
        out[..., contract.CH_XYZ, :, :] = depth_to_xyz(absolute, filled, views)
    else:
        out[..., contract.CH_XYZ, :, :] = xyz.to(torch.float32)
    out[..., contract.CH_LOC, :, :] = location_channels(views, s, dev)
    return out


def plan_samples(n_objects: int, *, renders: int, objects_per_scene: int, seed: int,
                 scenes: int | None = None) -> list[tuple[list[int], int]]:
    """(member object indices, render index) of every sample of a views store, in store order:
    each object's renders in turn, or (objects_per_scene M > 1) `scenes` scenes (default
    objects / M) of M objects drawn by (seed, "scene", j). render-views renders this plan and merge
    puts shards back into it."""
    if objects_per_scene <= 1:
        return [([i], k) for i in range(n_objects) for k in range(renders)]
    n_scenes = scenes if scenes is not None else -(-n_objects // objects_per_scene)
    out = []
    for j in range(n_scenes):
        rng = item_rng(seed, "scene", j)
        members = sorted(rng.choice(n_objects, size=objects_per_scene, replace=n_objects < objects_per_scene).tolist())
        out += [(members, k) for k in range(renders)]
    return out


def sample_key(members: list[int], k: int) -> str:
    """What --shard slices render-views' samples by: member object indices and render index."""
    return f"{','.join(str(i) for i in members)}/{k}"


def create_views_store(path: str | Path, *, n_samples: int, views: tuple[str, ...], image_size: int, members: int,
                       samples_per_shard: int, xyz_mode: str, attrs: dict | None = None):
    import zarr

    v, s, b = len(views), image_size, samples_per_shard
    n_groups = max(1, -(-n_samples // b))
    rows = n_groups * b
    root = zarr.open_group(str(path), mode="w", zarr_format=3)
    # zstd level 3: level 5 took 7.8 ms a sample to compress, as long as rendering it, for 7% less
    level = 3
    create_array(root, "rgb", shape=(rows, v, 3, s, s), dtype=np.uint8, chunks=(1, v, 3, s, s), shards=(b, v, 3, s, s),
                 level=level, cname="zstd")
    create_array(root, "depth", shape=(rows, v, s, s), dtype=np.uint16, chunks=(1, v, s, s), shards=(b, v, s, s),
                 level=level, cname="zstd")
    if xyz_mode == "composite":
        create_array(root, "xyz", shape=(rows, v, 3, s, s), dtype=np.float16, chunks=(1, v, 3, s, s),
                     shards=(b, v, 3, s, s), level=level, cname="zstd")
    # members, aug and render are written once, whole, by finalize_views_store (SAMPLE_ARRAYS)
    root.attrs.update({
        "schema": contract.VIEWS_SCHEMA, "schema_version": contract.VIEWS_SCHEMA_VERSION, "n_samples": n_samples,
        "views": list(views), "image_size": image_size, "channels": list(contract.CHANNELS),
        "samples_per_shard": b, "members": members, "xyz_mode": xyz_mode, "complete": False,
        "scene_bounds": list(contract.SCENE_BOUNDS), **(attrs or {}),
    })
    return root


GROUP_ARRAYS = ("rgb", "depth", "xyz", "members", "aug", "render")
#: the small per-sample arrays: a unit returns its rows, and finalize_views_store writes each
#: array once, as one shard (one file: 20 bytes a sample for aug, 200 MB at 10M samples) of
#: unit-sized chunks, instead of a file of 16 rows a unit; opening the store reads one file each
SAMPLE_ARRAYS = ("members", "aug", "render")


def sample_rows(samples_per_shard: int, members: int) -> dict[str, np.ndarray]:
    """One unit's empty per-sample arrays (padded rows: members -1, aug and render 0)."""
    b, m = samples_per_shard, members
    return {"members": np.full((b, m), -1, np.int64), "aug": np.zeros((b, m, 5), np.float32),
            "render": np.zeros(b, np.int32)}


def write_views_group(path: str | Path, group_index: int, arrays: dict[str, np.ndarray]) -> dict[str, bytes]:
    """Write one group's padded arrays (each with samples_per_shard rows) as whole shards; the
    per-sample arrays (SAMPLE_ARRAYS) are only hashed here: finalize_views_store writes them."""
    import zarr

    root = zarr.open_group(str(path), mode="r+")
    b = int(root.attrs["samples_per_shard"])
    digests = {}
    # every chunk is written as it is: zarr's check for chunks that are all fill value (to leave
    # them out) cost 6% of the stage, for chunks that are almost never empty
    with zarr.config.set({"array.write_empty_chunks": True}):
        for name, arr in arrays.items():
            if name in SAMPLE_ARRAYS:
                digests[name] = block_digest(arr)
            elif name in root:
                root[name][group_index * b:(group_index + 1) * b] = arr
                digests[name] = block_digest(arr)
    return digests


def finalize_views_store(path: str | Path, *, uids: list[str], status: np.ndarray,
                         samples: dict[str, np.ndarray] | None = None) -> dict:
    """Write the index (uid, status) and the per-sample arrays (samples: members (R, M) int64,
    aug (R, M, 5) float32, render (R,) int32, R the padded row count), and mark the store complete."""
    import zarr

    root = zarr.open_group(str(path), mode="r+")
    b = int(root.attrs["samples_per_shard"])
    for name, arr in (samples or {}).items():
        a = create_array(root, name, shape=arr.shape, dtype=arr.dtype, chunks=(b, *arr.shape[1:]),
                         shards=arr.shape, fill_value=-1 if name == "members" else 0)
        with zarr.config.set({"array.write_empty_chunks": True}):
            a[:] = arr
    st = np.asarray(status, np.uint8)
    create_array(root, "status", shape=st.shape, dtype=np.uint8, chunks=(max(1, len(st)),))[:] = st
    write_strings(root, "uid", list(uids))
    root.attrs["complete"] = True
    return {"status": st, "uid": np.array(uids, dtype=object)}


class ViewsDataset(torch.utils.data.Dataset):
    """A torch Dataset over a views store. Item i is a dict:

    views (V, 10, H, W) float32 (as render_views gives them), uid (str), index (int: the sample's
    row in the store), render (int). Only successful samples are listed. Works with DataLoader
    workers: each worker opens the store itself and reads only sample i's chunks.

    decode=False gives the stored form instead of views: rgb (V, 3, H, W) uint8 and depth (V, H, W)
    uint16 (and xyz (V, 3, H, W) float16 in composite mode), 13x smaller, for a loader that
    batches them and decodes on the training device with decode_batch (a DataLoader moving 10 MB
    float32 samples between processes spends more on that than on reading them)."""

    def __init__(self, path: str | Path, *, decode: bool = True):

        self.decode = decode
        self.path = location(path)
        root = open_group_read(self.path, "views store")
        check_schema(root, self.path, contract.VIEWS_SCHEMA, contract.VIEWS_SCHEMA_VERSION)
        if not root.attrs.get("complete"):
            raise ValueError(f"{self.path}: the render is not finished (run the same command again to resume it)")
        self.attrs = dict(root.attrs)
        self.views = tuple(self.attrs["views"])
        self.xyz_mode = self.attrs["xyz_mode"]
        self._uids = read_strings(root["uid"])
        self._render = root["render"][:]
        self._index = np.nonzero(root["status"][:] == 1)[0]
        self._root = None  # opened lazily in each process

    def __len__(self) -> int:
        return len(self._index)

    @property
    def uids(self) -> list[str]:
        """The uid of each item, in item order (without reading any sample)."""
        return [self._uids[int(j)] for j in self._index]

    def item_keys(self) -> list:
        """What names a sample across stores: (uid, render)."""
        return [(self._uids[int(j)], int(self._render[j])) for j in self._index]

    def _arrays(self):
        if self._root is None:
            import zarr

            self._root = zarr.open_group(str(self.path), mode="r")
        return self._root

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_root"] = None
        return state

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} samples")
        j = int(self._index[i])
        try:
            return self._read(j)
        except (IndexError, KeyError):
            raise
        except Exception as exc:
            raise read_error(self.path, f"sample {i} ({self._uids[j]})", exc) from None

    def _read(self, j: int) -> dict:
        root = self._arrays()
        meta = {"uid": self._uids[j], "index": j, "render": int(self._render[j])}
        if not self.decode:
            raw = {"rgb": torch.from_numpy(root["rgb"][j]), "depth": torch.from_numpy(root["depth"][j])}
            if self.xyz_mode == "composite":
                raw["xyz"] = torch.from_numpy(root["xyz"][j])
            return raw | meta
        if self.xyz_mode == "composite":
            rgb = torch.from_numpy(root["rgb"][j])
            depth = torch.from_numpy(root["depth"][j].astype(np.int32))  # torch has no uint16 arithmetic
            views = decode_sample(rgb, depth, torch.from_numpy(root["xyz"][j]), self.views)
        else:
            views = decode_stored(root["rgb"][j], root["depth"][j], self.views)
        return {"views": views} | meta


class ManyViews(ConcatStores, torch.utils.data.Dataset):
    """Several views stores (e.g. rendered in shards) as one ViewsDataset."""

    def __init__(self, paths: list[Path], *, decode: bool = True):
        parts = [ViewsDataset(p, decode=decode) for p in paths]
        super().__init__(parts, paths, same=("image_size", "views", "xyz_mode"))
        self.views, self.xyz_mode, self.decode = parts[0].views, parts[0].xyz_mode, decode

    @property
    def uids(self) -> list[str]:
        return [u for p in self.parts for u in p.uids]


def open_views(path, *, decode: bool = True):
    """Open a views store written by render-views as a torch Dataset (see ViewsDataset); a list of
    stores or a glob pattern opens them as one (ManyViews), in order."""
    paths = expand_stores(path, "views store")
    if len(paths) == 1:
        return ViewsDataset(paths[0], decode=decode)
    return ManyViews(paths, decode=decode)


def collate_stored(items: list[dict]) -> dict:
    """A DataLoader collate_fn for decode=False items: the arrays stacked, uid, index and render as lists."""
    out = {k: torch.stack([it[k] for it in items]) for k in ("rgb", "depth", "xyz") if k in items[0]}
    for k in ("uid", "index", "render"):
        out[k] = [it[k] for it in items]
    return out


def decode_batch(batch: dict, views: tuple[str, ...], device=None) -> torch.Tensor:
    """(B, V, 10, H, W) float32 views on device from a collated batch of decode=False items."""
    rgb = batch["rgb"].to(device)
    depth = batch["depth"].to(device).to(torch.int32)
    xyz = batch["xyz"].to(device) if "xyz" in batch else None
    return decode_sample(rgb, depth, xyz, views)
