"""Point clouds to RVT's ten-channel orthographic virtual views: pure tensors, CPU and CUDA.

`render_views(xyz, rgb)` follows docs/conventions.md (and mvpdata.contract) to the letter:

* world points (metres) are mapped to the cube [-1, 1]^3; points outside it or NaN are dropped;
* five orthographic cameras, in the order top, front, back, left, right; a point at cube (x, y, z)
  lands at column (1 + a) * S/2 - 0.5 and row (1 - b) * S/2 - 0.5 with (a, b, depth) per view as in
  contract.VIEW_AXES;
* each point is a disc of radius 0.012 NDC; for each pixel the K = 5 nearest points (smallest
  depth) whose projection lies within the radius of the pixel centre are composited as
  sum(w_k f_k) / sum(w_k), w_k = 1 - d_k^2 / r^2;
* channels: 0-2 cube xyz, 3-5 RGB in [0, 1], 6 depth (the nearest point's depth, minus its mean
  over the image's non-empty pixels; -1 where empty), 7-9 pixel location (view, row, column as
  linspace(-1, 1)). Empty pixels are 0 in channels 0-5.

On CPU tensors compiled numba kernels do the work (points sorted by depth per view, then splatted
nearest first), clouds of a batch or views of one cloud on parallel threads (one thread inside
a stage's workers and forked processes); on CUDA (or with backend="torch") a sort-based torch
implementation does the same, fragment for fragment (ties in depth go to the point that comes
first in the cloud in both).
"""

from __future__ import annotations

import functools
import math
import os
import threading
import weakref
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from mvpdata import contract
from mvpdata.ops import kernels

#: (V, 3, 2) int: per view, (axis, sign) of a, b and depth, as in contract.VIEW_AXES.
_AXES = {name: np.array(contract.VIEW_AXES[name], dtype=np.int64) for name in contract.VIEWS}


def view_axes(views: Sequence[str]) -> np.ndarray:
    """(V, 3, 2) int64 table of (axis, sign) for a, b and depth of each named view."""
    unknown = [v for v in views if v not in _AXES]
    if unknown:
        raise ValueError(f"unknown view(s) {unknown}; known: {contract.VIEWS}")
    return np.stack([_AXES[v] for v in views])


def location_channels(views: Sequence[str], image_size: int, device=None) -> torch.Tensor:
    """(V, 3, H, W) float32: the constant pixel-location channels 7-9 for these views (a cached
    tensor: do not write into it)."""
    return _location_channels(tuple(views), image_size, str(torch.device(device or "cpu")))


@functools.lru_cache(maxsize=16)
def _location_channels(views: tuple[str, ...], image_size: int, device: str) -> torch.Tensor:
    idx = torch.tensor([contract.VIEWS.index(v) for v in views], dtype=torch.float32, device=device)
    view_val = torch.linspace(-1, 1, len(contract.VIEWS), device=device)[idx.long()]
    lin = torch.linspace(-1, 1, image_size, device=device)
    s = image_size
    out = torch.empty(len(views), 3, s, s, device=device)
    out[:, 0] = view_val[:, None, None]
    out[:, 1] = lin[None, :, None]
    out[:, 2] = lin[None, None, :]
    return out


def _as_tensor(x, dtype=torch.float32, device=None) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(dtype=dtype, device=device if device is not None else x.device)
    return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)


def _rgb01(rgb, device) -> torch.Tensor:
    if isinstance(rgb, torch.Tensor):
        return (rgb.to(torch.float32) / 255.0 if not rgb.is_floating_point() else rgb.to(torch.float32)).to(device)
    rgb = np.asarray(rgb)
    t = torch.as_tensor(rgb, device=device)
    return t.to(torch.float32) / 255.0 if rgb.dtype.kind in "ui" else t.to(torch.float32)


def render_views(
    xyz,
    rgb,
    *,
    image_size: int = contract.IMAGE_SIZE,
    views: Sequence[str] = contract.VIEWS,
    radius: float = contract.POINT_RADIUS_NDC,
    points_per_pixel: int = contract.POINTS_PER_PIXEL,
    lengths=None,
    backend: str = "auto",
    xyz_mode: str = "composite",
) -> torch.Tensor:
    """Render world-frame clouds into (V, 10, H, W) float32 virtual images.

    xyz: (N, 3) or (B, N, 3) metres (numpy or torch; CPU or CUDA); rgb: the same shape, uint8 or
    float in [0, 1]. lengths: (B,) valid points per cloud of a padded batch. Returns (V, 10, S, S)
    or (B, V, 10, S, S) on xyz's device. backend: "auto" (numba on CPU, torch on CUDA), "numba",
    or "torch". xyz_mode: "composite" (RVT: channels 0-2 are the weighted mean of the K points'
    cube xyz) or "depth" (the pixel centre unprojected at the nearest point's depth: what a views
    store keeps, since it is recomputed from the stored depth)."""
    out, means, filled = render_views_and_means(xyz, rgb, image_size=image_size, views=views, radius=radius,
                                                points_per_pixel=points_per_pixel, lengths=lengths, backend=backend)
    if xyz_mode == "depth":
        absolute = out[..., contract.CH_DEPTH, :, :] + means[..., None, None]
        out[..., contract.CH_XYZ, :, :] = depth_to_xyz(absolute, filled, views)
    elif xyz_mode != "composite":
        raise ValueError(f"unknown xyz_mode {xyz_mode!r} (composite, depth)")
    return out


def depth_to_xyz(depth: torch.Tensor, filled: torch.Tensor, views: Sequence[str]) -> torch.Tensor:
    """Cube xyz (..., V, 3, H, W) of the pixel centres unprojected at depth (..., V, H, W) (absolute,
    in [0, 2]); 0 where not filled."""
    s = depth.shape[-1]
    centre = (2.0 * torch.arange(s, dtype=torch.float32, device=depth.device) + 1.0) / s - 1.0
    out = torch.zeros(*depth.shape[:-2], 3, s, s, dtype=torch.float32, device=depth.device)
    for vi, name in enumerate(views):
        (ax, asg), (bx, bsg), (dx, dsg) = contract.VIEW_AXES[name]
        out[..., vi, ax, :, :] = asg * centre[None, :]
        out[..., vi, bx, :, :] = -bsg * centre[:, None]
        out[..., vi, dx, :, :] = dsg * (1.0 - depth[..., vi, :, :])
    return torch.where(filled[..., None, :, :], out, torch.zeros((), device=depth.device))


def render_views_and_means(xyz, rgb, *, image_size: int = contract.IMAGE_SIZE, views: Sequence[str] = contract.VIEWS,
                           radius: float = contract.POINT_RADIUS_NDC, points_per_pixel: int = contract.POINTS_PER_PIXEL,
                           lengths=None, backend: str = "auto") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """render_views in RVT's composite mode, plus each image's mean depth (V,) or (B, V) (the value
    subtracted from channel 6: absolute depth = channel 6 + mean on filled pixels) and the filled
    mask (V, H, W) or (B, V, H, W). The mask cannot be read off channel 6: a filled pixel much nearer
    than its image's mean depth has a value below -1 there, like RVT's empty pixels."""
    device = xyz.device if isinstance(xyz, torch.Tensor) else torch.device("cpu")
    if backend == "auto":
        backend = "torch" if device.type != "cpu" else "numba"
    if backend not in ("numba", "torch"):
        raise ValueError(f"unknown backend {backend!r} (auto, numba, torch)")
    if backend == "numba" and device.type != "cpu":
        raise ValueError("the numba backend runs on CPU tensors only")
    axes = view_axes(views)
    if backend == "numba":
        return _render_numba(xyz, rgb, lengths, axes, views, image_size, radius, points_per_pixel)
    pts = _as_tensor(xyz, device=device)
    col = _rgb01(rgb, device)
    single = pts.dim() == 2
    if single:
        pts, col = pts[None], col[None]
    _check_shapes(pts.shape, col.shape)
    b, n, _ = pts.shape
    valid = torch.ones(b, n, dtype=torch.bool, device=device)
    if lengths is not None:
        valid = torch.arange(n, device=device)[None] < _as_tensor(lengths, torch.int64, device)[:, None]
    center = torch.as_tensor(contract.SCENE_CENTER, dtype=torch.float32, device=device)
    cube = (pts - center) * contract.CUBE_SCALE
    valid &= torch.isfinite(cube).all(-1) & (cube.abs() <= 1.0).all(-1)
    cube = torch.where(valid[..., None], cube, torch.zeros((), device=device))
    out, means, filled = _render_torch(cube, col, valid, axes, image_size, radius, points_per_pixel)
    out[:, :, contract.CH_LOC] = location_channels(views, image_size, device)[None]
    return (out[0], means[0], filled[0]) if single else (out, means, filled)


@functools.lru_cache(maxsize=16)
def location_values(views: tuple[str, ...], s: int) -> tuple[np.ndarray, np.ndarray]:
    loc = location_channels(views, s)
    return np.ascontiguousarray(loc[:, 0, 0, 0].numpy()), np.ascontiguousarray(loc[0, 1, :, 0].numpy())


def _check_shapes(xyz_shape, rgb_shape) -> None:
    if tuple(xyz_shape) != tuple(rgb_shape) or len(xyz_shape) not in (2, 3) or xyz_shape[-1] != 3:
        raise ValueError(f"xyz {tuple(xyz_shape)} and rgb {tuple(rgb_shape)} must both be (N, 3) or (B, N, 3)")


_IMPORT_PID = os.getpid()
_LOCAL = threading.local()
_POOL: ThreadPoolExecutor | None = None


def _threads() -> int:
    # a stage's worker says so (MVPDATA_THREADS); in a forked process (a DataLoader worker) the
    # processes share the cores too
    if os.environ.get("MVPDATA_THREADS"):
        return max(1, int(os.environ["MVPDATA_THREADS"]))
    return 1 if os.getpid() != _IMPORT_PID else max(1, min(torch.get_num_threads(), os.cpu_count() or 1))


_NP_DTYPES = {torch.float32: np.dtype(np.float32), torch.bool: np.dtype(np.bool_)}


class _OutputPool:
    """Recycles the memory of output tensors once nothing refers to them any more.

    A fresh 10 MB block costs a sixth of a render (the kernel maps and zeroes every page on first
    touch); a recycled one does not. The memory is handed out as a numpy array that only
    torch.from_numpy wraps, so it comes back when the tensor's storage, and with it every view of
    it, is gone. Thread-safe; keeps at most `max_bytes` idle."""

    def __init__(self, max_bytes: int = 256 << 20):
        self._idle: dict[int, list[np.ndarray]] = {}
        self._idle_bytes = 0
        self._max = max_bytes
        self._lock = threading.Lock()

    def tensor(self, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
        np_dtype = _NP_DTYPES[dtype]
        nbytes = int(np.prod(shape)) * np_dtype.itemsize
        with self._lock:
            idle = self._idle.get(nbytes)
            raw = idle.pop() if idle else None
            if raw is not None:
                self._idle_bytes -= nbytes
        if raw is None:
            raw = np.empty(nbytes, np.uint8)  # not zeroed: the kernels write every element
        arr = raw.view(np_dtype).reshape(shape)  # no other numpy view of raw may exist: see above
        weakref.finalize(arr, self._give_back, raw)
        return torch.from_numpy(arr)

    def _give_back(self, raw: np.ndarray) -> None:
        with self._lock:
            if self._idle_bytes + raw.nbytes <= self._max:
                self._idle.setdefault(raw.nbytes, []).append(raw)
                self._idle_bytes += raw.nbytes


_OUTPUTS = _OutputPool()


class _Scratch:
    """Buffers of the numba kernels for clouds of up to `n` points (one set per calling thread;
    allocating them per call costs more than the work)."""

    def __init__(self, v: int, s: int, w: int, n: int):
        self.key = (v, s, w)
        self.n = n
        p = s + 2 * w + 1
        self.feats = np.empty((n, 6), np.float32)
        self.prow = np.empty((v, n), np.float32)
        self.pcol = np.empty((v, n), np.float32)
        self.pdep = np.empty((v, n), np.float32)
        self.pidx = np.empty((v, n), np.int32)
        self.keys = (np.empty(n, np.uint32), np.empty(n, np.uint32), np.empty(n, np.int32), np.empty(n, np.int32))
        self.cnt = np.zeros((p, p), np.uint8)
        self.acc = np.zeros((p, p, 8), np.float32)
        self.full = np.zeros((p, p), np.uint16)
        self.full_init = kernels.window_full_init(s, w)


def _scratch(v: int, s: int, w: int, n: int) -> _Scratch:
    old = getattr(_LOCAL, "scratch", None)
    if old is None or old.key != (v, s, w) or old.n < n:
        _LOCAL.scratch = _Scratch(v, s, w, max(n, 1024, old.n if old is not None and old.key == (v, s, w) else 0))
    return _LOCAL.scratch


def _render_numba(xyz, rgb, lengths, axes, views, s, radius, k) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """numba kernels (they drop the GIL). A batch of clouds is shared out between threads a cloud at
    a time; a single cloud has its views shared between them (or, with fewer views than threads, its
    image rows)."""
    global _POOL

    pts = xyz.numpy() if isinstance(xyz, torch.Tensor) else np.asarray(xyz)
    col = rgb.numpy() if isinstance(rgb, torch.Tensor) else np.asarray(rgb)
    _check_shapes(pts.shape, col.shape)
    if k > 255:
        raise ValueError(f"points_per_pixel must be below 256, got {k}")
    single = pts.ndim == 2
    if single:
        pts, col = pts[None], col[None]
    b = pts.shape[0]
    nv = len(axes)
    out = _OUTPUTS.tensor((b, nv, contract.NUM_CHANNELS, s, s), torch.float32)
    means = torch.zeros(b, nv, dtype=torch.float32)
    filled = _OUTPUTS.tensor((b, nv, s, s), torch.bool)
    out_np, means_np, filled_np = out.numpy(), means.numpy(), filled.numpy()
    job = RenderJob(axes, views, s, radius, k, col.dtype.kind in "ui")
    n_threads = min(_threads(), max(nv, b))
    if n_threads > 1 and _POOL is None:
        _POOL = ThreadPoolExecutor(n_threads, thread_name_prefix="mvpdata-render")

    def cloud(i: int) -> None:
        n_in = pts.shape[1] if lengths is None else int(lengths[i])
        job.render(pts[i, :n_in], col[i, :n_in], out_np[i], filled_np[i], means_np[i])

    if n_threads == 1:
        for i in range(b):
            cloud(i)
    elif b >= n_threads:
        list(_POOL.map(cloud, range(b)))
    else:
        for i in range(b):
            n_in = pts.shape[1] if lengths is None else int(lengths[i])
            split = job.render_views_split if nv >= n_threads else job.render_shared
            split(pts[i, :n_in], col[i, :n_in], out_np[i], filled_np[i], means_np[i], n_threads)
    return (out[0], means[0], filled[0]) if single else (out, means, filled)


class RenderJob:
    """The settings of one render_views call, and the kernel calls for one cloud."""

    def __init__(self, axes, views, s, radius, k, integer_rgb: bool):
        self.axes, self.s, self.k = axes, s, k
        self.radius = np.float32(radius)
        self.w = window(s, radius)
        self.rgb_scale = np.float32(1 / 255) if integer_rgb else np.float32(1)
        self.loc_view, self.loc_lin = location_values(tuple(views), s)
        self.center = contract.SCENE_CENTER.astype(np.float32)
        self.cube_scale = np.float32(contract.CUBE_SCALE)

    def _prepare(self, xyz, rgb) -> tuple[_Scratch, int]:
        scr = _scratch(len(self.axes), self.s, self.w, xyz.shape[0])
        return scr, kernels.prepare_points(xyz, rgb, self.center, self.cube_scale, self.rgb_scale, scr.feats)

    def _sort(self, scr: _Scratch, n: int, v: int, keys) -> None:
        kernels.depth_order(scr.feats, n, self.axes, v, self.s, scr.prow, scr.pcol, scr.pdep, scr.pidx, *keys)

    def _raster(self, scr: _Scratch, n: int, lo: int, hi: int, out, filled, sums, counts, own: _Scratch) -> None:
        kernels.raster_sorted(scr.feats, n, scr.prow, scr.pcol, scr.pdep, scr.pidx, self.s, self.radius, self.k,
                              self.w, lo, hi, self.loc_view, self.loc_lin, out, filled, sums, counts,
                              own.cnt, own.acc, own.full, own.full_init)

    def render(self, xyz, rgb, out, filled, means) -> None:
        """One cloud on the calling thread, into out (V, 10, s, s), filled (V, s, s), means (V,)."""
        nv = len(self.axes)
        scr, n = self._prepare(xyz, rgb)
        for v in range(nv):
            self._sort(scr, n, v, scr.keys)
        sums, counts = np.zeros(nv, np.float64), np.zeros(nv, np.int64)
        self._raster(scr, n, 0, self.s, out, filled, sums, counts, scr)
        means[:] = _means(sums[None], counts[None])
        kernels.subtract_mean_depth(out, filled, 0, self.s, means)

    def render_views_split(self, xyz, rgb, out, filled, means, n_threads: int) -> None:
        """One cloud on n_threads threads, each rendering whole views (sort, raster, mean): no
        waiting between threads, no point scanned twice; the calling thread takes the first share."""
        nv = len(self.axes)
        scr, n = self._prepare(xyz, rgb)
        shares = [c for c in np.array_split(np.arange(nv), n_threads) if len(c)]

        def part(views: np.ndarray) -> None:
            own = _scratch(nv, self.s, self.w, n)  # this thread's sort keys and pixel state
            for v in views:
                self._sort(scr, n, int(v), own.keys)
            lo, hi = int(views[0]), int(views[-1]) + 1
            sums, counts = np.zeros(hi - lo, np.float64), np.zeros(hi - lo, np.int64)
            kernels.raster_sorted(scr.feats, n, scr.prow[lo:hi], scr.pcol[lo:hi], scr.pdep[lo:hi], scr.pidx[lo:hi],
                                  self.s, self.radius, self.k, self.w, 0, self.s, self.loc_view[lo:hi], self.loc_lin,
                                  out[lo:hi], filled[lo:hi], sums, counts, own.cnt, own.acc, own.full, own.full_init)
            means[lo:hi] = _means(sums[None], counts[None])
            kernels.subtract_mean_depth(out[lo:hi], filled[lo:hi], 0, self.s, means[lo:hi])

        futures = [_POOL.submit(part, share) for share in shares[1:]]
        err = None
        try:
            part(shares[0])
        except BaseException as e:
            err = e
        for fut in futures:
            e = fut.exception()
            if e is not None and err is None:
                err = e
        if err is not None:
            raise err

    def render_shared(self, xyz, rgb, out, filled, means, n_threads: int) -> None:
        """One cloud on n_threads threads: each sorts some views, waits for all sorts, rasters its
        block of rows of every view, waits for every block's depth sums, subtracts the means."""
        nv = len(self.axes)
        scr, n = self._prepare(xyz, rgb)
        bounds = np.linspace(0, self.s, n_threads + 1).astype(int)
        sums, counts = np.zeros((n_threads, nv), np.float64), np.zeros((n_threads, nv), np.int64)
        barrier = threading.Barrier(n_threads)

        def part(t: int) -> None:
            try:
                own = scr if t == 0 else _scratch(nv, self.s, self.w, n)  # its own sort keys and pixel state
                for v in range(t, nv, n_threads):
                    self._sort(scr, n, v, own.keys)
                barrier.wait()
                lo, hi = bounds[t], bounds[t + 1]
                self._raster(scr, n, lo, hi, out, filled, sums[t], counts[t], own)
                if barrier.wait() == 0:
                    means[:] = _means(sums, counts)
                barrier.wait()
                kernels.subtract_mean_depth(out, filled, lo, hi, means)
            except BaseException:
                barrier.abort()  # the other threads stop waiting
                raise

        # the calling thread takes part 0; pool threads take the rest
        futures = [_POOL.submit(part, t) for t in range(1, n_threads)]
        err = None
        try:
            part(0)
        except BaseException as e:
            err = e
        for fut in futures:
            e = fut.exception()
            if e is not None and (err is None or isinstance(err, threading.BrokenBarrierError)):
                err = e
        if err is not None:
            raise err


def _means(sums: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(V,) float32 mean depth of each image from the row blocks' sums and counts (T, V); 0 if empty."""
    total, n = sums.sum(0), counts.sum(0)
    return np.where(n > 0, total / np.maximum(n, 1), 0.0).astype(np.float32)


def _render_torch(cube, col, valid, axes, s, radius, k) -> torch.Tensor:
    """Sort-based rasteriser: every (point, nearby pixel) fragment, K nearest per pixel kept."""
    device = cube.device
    b, n, _ = cube.shape
    v = len(axes)
    ax = torch.as_tensor(axes, device=device)
    # (B, V, N) image-plane coordinates and depth
    a = cube[:, None, :, :].expand(b, v, n, 3).gather(3, ax[None, :, 0, 0, None, None].expand(b, v, n, 1))[..., 0]
    a = a * ax[None, :, 0, 1, None]
    bb = cube[:, None, :, :].expand(b, v, n, 3).gather(3, ax[None, :, 1, 0, None, None].expand(b, v, n, 1))[..., 0]
    bb = bb * ax[None, :, 1, 1, None]
    dd = cube[:, None, :, :].expand(b, v, n, 3).gather(3, ax[None, :, 2, 0, None, None].expand(b, v, n, 1))[..., 0]
    depth = 1.0 - dd * ax[None, :, 2, 1, None]
    half = s / 2.0
    colf = (1.0 + a) * half - 0.5
    rowf = (1.0 - bb) * half - 0.5
    r_px = radius * half
    r2 = r_px * r_px
    c0 = torch.floor(colf + 0.5)  # as the numba kernel: nearest pixel, halves up
    r0 = torch.floor(rowf + 0.5)
    w = window(s, radius)
    offs = torch.arange(-w, w + 1, device=device, dtype=torch.float32)
    cc = c0[..., None, None] + offs[None, None, None, None, :]  # (B, V, N, 1, 2w+1)
    rr = r0[..., None, None] + offs[None, None, None, :, None]  # (B, V, N, 2w+1, 1)
    d2 = (cc - colf[..., None, None]) ** 2 + (rr - rowf[..., None, None]) ** 2  # (B, V, N, 2w+1, 2w+1)
    inside = (d2 < r2) & (cc >= 0) & (cc < s) & (rr >= 0) & (rr < s) & valid[:, None, :, None, None]
    bi, vi, pi, ri, ci = torch.nonzero(inside, as_tuple=True)
    row = rr.expand_as(d2)[bi, vi, pi, ri, ci].long()
    colm = cc.expand_as(d2)[bi, vi, pi, ri, ci].long()
    frag_d = depth[bi, vi, pi]
    frag_w = 1.0 - d2[bi, vi, pi, ri, ci] / r2
    key = ((bi * v + vi) * s + row) * s + colm
    # order fragments by (pixel, depth, point index): the K nearest of each pixel come first.
    # nonzero() lists fragments by point index within an image, and both sorts are stable.
    order = torch.argsort(frag_d, stable=True)
    order = order[torch.argsort(key[order], stable=True)]
    ks = key[order]
    first = torch.searchsorted(ks, ks)
    rank = torch.arange(len(ks), device=device) - first
    keep = order[rank < k]
    near = order[rank == 0]
    npix = b * v * s * s
    wsum = torch.zeros(npix, device=device).index_add_(0, key[keep], frag_w[keep])
    feats = torch.cat([cube[bi[keep], pi[keep]], col[bi[keep], pi[keep]]], dim=1) * frag_w[keep, None]
    acc = torch.zeros(npix, 6, device=device).index_add_(0, key[keep], feats)
    zbuf = torch.full((npix,), -1.0, device=device)
    zbuf[key[near]] = frag_d[near]
    filled = wsum > 0
    acc = torch.where(filled[:, None], acc / wsum.clamp_min(1e-12)[:, None], torch.zeros((), device=device))
    zimg = zbuf.view(b, v, s * s)
    has = zimg >= 0
    mean = (zimg * has).sum(-1) / has.sum(-1).clamp_min(1)
    dch = torch.where(has, zimg - mean[..., None], torch.full_like(zimg, contract.EMPTY_DEPTH))
    out = torch.empty(b, v, contract.NUM_CHANNELS, s, s, device=device)
    out[:, :, :6] = acc.view(b, v, s, s, 6).permute(0, 1, 4, 2, 3)
    out[:, :, contract.CH_DEPTH] = dch.view(b, v, s, s)
    return out, mean, has.view(b, v, s, s)


def radius_pixels(image_size: int = contract.IMAGE_SIZE, radius: float = contract.POINT_RADIUS_NDC) -> float:
    """The disc radius in pixels (about 1.32 at 220 px)."""
    return radius * image_size / 2.0


def window(image_size: int, radius: float) -> int:
    """Half-width w of the pixel window around a point's nearest pixel that holds its whole disc.

    Pixel centres within r of a projection lie within r + 0.5 of its nearest pixel centre."""
    return int(math.floor(radius_pixels(image_size, radius) + 0.5))
