"""Compiled CPU kernels (numba) for the hot loops of geometry and rendering.

Plain arrays in, arrays out; each has a NumPy or torch reference elsewhere that tests compare it to.
Compiled on first use and cached on disk next to this file.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def sample_triangles(vertices, faces, fidx, r, xyz, normals, bary):
    """Points on faces[fidx[i]] at folded barycentric draws r[i] (2 uniforms).

    vertices (n, 3) float64, faces (f, 3) int64, fidx (m,) int64, r (m, 2) float32; writes xyz
    (m, 3) float32, unit face normals (m, 3) float32 and barycentric weights (m, 3) float32."""
    for i in range(fidx.shape[0]):
        f = fidx[i]
        u = r[i, 0]
        v = r[i, 1]
        if u + v > 1.0:
            u = 1.0 - u
            v = 1.0 - v
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x = vertices[i1, 0] - vertices[i0, 0]
        e1y = vertices[i1, 1] - vertices[i0, 1]
        e1z = vertices[i1, 2] - vertices[i0, 2]
        e2x = vertices[i2, 0] - vertices[i0, 0]
        e2y = vertices[i2, 1] - vertices[i0, 1]
        e2z = vertices[i2, 2] - vertices[i0, 2]
        xyz[i, 0] = vertices[i0, 0] + u * e1x + v * e2x
        xyz[i, 1] = vertices[i0, 1] + u * e1y + v * e2y
        xyz[i, 2] = vertices[i0, 2] + u * e1z + v * e2z
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-30:
            norm = 1e-30
        normals[i, 0] = nx / norm
        normals[i, 1] = ny / norm
        normals[i, 2] = nz / norm
        bary[i, 0] = 1.0 - u - v
        bary[i, 1] = u
        bary[i, 2] = v


@nb.njit(cache=True, nogil=True)
def interpolate(values, faces, fidx, bary, out):
    """out[i] = sum_k bary[i, k] * values[faces[fidx[i], k]] for per-vertex values (n, c)."""
    for i in range(fidx.shape[0]):
        f = fidx[i]
        for c in range(values.shape[1]):
            out[i, c] = (bary[i, 0] * values[faces[f, 0], c] + bary[i, 1] * values[faces[f, 1], c]
                         + bary[i, 2] * values[faces[f, 2], c])


# The rasteriser behind mvpdata.ops.render.render_views on CPU, in three steps per cloud:
#   prepare_points: world points to cube coordinates and colours in [0, 1], out-of-bounds dropped;
#   depth_order: per view, the points in order of depth (a stable radix sort on the float bits);
#   raster_sorted: per view and block of image rows, the points' discs in that order.
# Because points arrive nearest first, each pixel's K nearest are simply the first K to arrive:
# no per-pixel insertion, and the features are accumulated on arrival. A stable sort keeps equal
# depths in cloud order, so ties go to the point that comes first, as in the torch path.


@nb.njit(cache=True, nogil=True)
def prepare_points(xyz, rgb, center, scale, rgb_scale, feats):
    """Cube coordinates and colours of the points inside the scene cube, in cloud order.

    xyz (N, 3) metres, rgb (N, 3) any numeric type, center (3,) float32, scale and rgb_scale
    float32 (cube units per metre; 1/255 for uint8 colours). Writes feats[:m] = (cube x, y, z,
    r, g, b) float32 and returns m; NaN and points outside [-1, 1]^3 are dropped."""
    m = 0
    one = np.float32(1.0)
    for i in range(xyz.shape[0]):
        x = (np.float32(xyz[i, 0]) - center[0]) * scale
        y = (np.float32(xyz[i, 1]) - center[1]) * scale
        z = (np.float32(xyz[i, 2]) - center[2]) * scale
        if not (abs(x) <= one and abs(y) <= one and abs(z) <= one):  # False for NaN too
            continue
        feats[m, 0] = x
        feats[m, 1] = y
        feats[m, 2] = z
        feats[m, 3] = np.float32(rgb[i, 0]) * rgb_scale
        feats[m, 4] = np.float32(rgb[i, 1]) * rgb_scale
        feats[m, 5] = np.float32(rgb[i, 2]) * rgb_scale
        m += 1
    return m


@nb.njit(cache=True, nogil=True)
def depth_order(feats, n, axes, v, s, prow, pcol, pdep, pidx, keys_a, keys_b, idx_a, idx_b):
    """Sort the first n points of feats by their depth in view v (nearest first, stable).

    axes (V, 3, 2) of (axis, sign) for a, b and depth. Writes row v of prow, pcol (fractional
    pixel row and column), pdep (depth in [0, 2]) and pidx (index into feats), all (V, N).
    keys_a, keys_b (N,) uint32 and idx_a, idx_b (N,) int32 are scratch. Depths are >= 0, so their
    float32 bit patterns sort as the numbers do; an LSD radix sort on (bits - min) takes as few
    passes of up to 13 bits as the spread of the bits needs (two for a typical scene)."""
    half = np.float32(s / 2.0)
    one = np.float32(1.0)
    h = np.float32(0.5)
    a_ax, a_sg = axes[v, 0, 0], np.float32(axes[v, 0, 1])
    b_ax, b_sg = axes[v, 1, 0], np.float32(axes[v, 1, 1])
    d_ax, d_sg = axes[v, 2, 0], np.float32(axes[v, 2, 1])
    fa = keys_a.view(np.float32)
    for i in range(n):
        fa[i] = one - d_sg * feats[i, d_ax]
    lo = np.uint32(0xFFFFFFFF)
    hi = np.uint32(0)
    for i in range(n):
        lo = min(lo, keys_a[i])
        hi = max(hi, keys_a[i])
    span = np.uint32(hi - lo) if n > 0 else np.uint32(0)
    bits = 0
    while bits < 32 and (span >> np.uint32(bits)) > 0:
        bits += 1
    passes = (bits + 12) // 13
    digit = (bits + passes - 1) // passes if passes > 0 else 1
    mask = np.uint32((1 << digit) - 1)
    for i in range(n):
        keys_a[i] = keys_a[i] - lo
        idx_a[i] = i
    hist = np.empty(1 << digit, np.int32)
    src_k, src_i, dst_k, dst_i = keys_a, idx_a, keys_b, idx_b
    for p in range(passes):
        shift = np.uint32(digit * p)
        hist[:] = 0
        for i in range(n):
            hist[(src_k[i] >> shift) & mask] += 1
        total = 0
        for b in range(hist.shape[0]):
            c = hist[b]
            hist[b] = total
            total += c
        for i in range(n):
            key = src_k[i]
            b = (key >> shift) & mask
            j = hist[b]
            hist[b] = j + 1
            dst_k[j] = key
            dst_i[j] = src_i[i]
        src_k, src_i, dst_k, dst_i = dst_k, dst_i, src_k, src_i
    pr, pc, pd, pi = prow[v], pcol[v], pdep[v], pidx[v]
    for j in range(n):
        i = src_i[j]
        pi[j] = i
        pr[j] = (one - b_sg * feats[i, b_ax]) * half - h
        pc[j] = (one + a_sg * feats[i, a_ax]) * half - h
        pd[j] = one - d_sg * feats[i, d_ax]


@nb.njit(inline="always", nogil=True)
def splat(w, n, s, r2, k, row_lo, row_hi, pr, pc, pd, pi, featf, cntf, accf, fullf):
    # Inlined twice by raster_sorted: once with w = 1 (the window at RVT's sizes), a constant that
    # lets LLVM unroll the 3 x 3 loop, and once for any w.
    one = np.float32(1.0)
    h = np.float32(0.5)
    sp = s + 2 * w + 1
    ku = np.uint8(k)
    cells = np.uint16((2 * w + 1) * (2 * w + 1))
    for j in range(n):
        rowf = pr[j]
        r0 = int(rowf + h)  # nearest pixel; rowf, colf >= -0.5, so truncation is floor
        if r0 + w < row_lo or r0 - w >= row_hi:
            continue
        colf = pc[j]
        c0 = int(colf + h)
        centre = np.uint64((r0 + w) * sp + c0 + w)
        if fullf[centre] == cells:
            continue  # every pixel of its window already holds K nearer points (half the points)
        d = pd[j]
        p = np.uint64(pi[j]) * np.uint64(6)
        f0 = featf[p]
        f1 = featf[p + np.uint64(1)]
        f2 = featf[p + np.uint64(2)]
        f3 = featf[p + np.uint64(3)]
        f4 = featf[p + np.uint64(4)]
        f5 = featf[p + np.uint64(5)]
        for dr in range(-w, w + 1):
            rr = r0 + dr
            dy = np.float32(rr) - rowf
            dy2 = dy * dy
            row_ok = rr >= row_lo and rr < row_hi
            base = (rr + w) * sp + c0 + w
            for dc in range(-w, w + 1):
                cc = c0 + dc
                dx = np.float32(cc) - colf
                d2 = dx * dx + dy2
                if d2 >= r2 or not row_ok or cc < 0 or cc >= s:
                    continue
                pix = np.uint64(base + dc)  # unsigned: no negative-index wraparound checks
                m = cntf[pix]
                if m == ku:
                    continue  # K nearer points already hold this pixel
                ww = one - d2 / r2
                q = pix * np.uint64(8)
                if m == 0:
                    accf[q] = ww
                    accf[q + np.uint64(1)] = ww * f0
                    accf[q + np.uint64(2)] = ww * f1
                    accf[q + np.uint64(3)] = ww * f2
                    accf[q + np.uint64(4)] = ww * f3
                    accf[q + np.uint64(5)] = ww * f4
                    accf[q + np.uint64(6)] = ww * f5
                    accf[q + np.uint64(7)] = d
                else:
                    accf[q] += ww
                    accf[q + np.uint64(1)] += ww * f0
                    accf[q + np.uint64(2)] += ww * f1
                    accf[q + np.uint64(3)] += ww * f2
                    accf[q + np.uint64(4)] += ww * f3
                    accf[q + np.uint64(5)] += ww * f4
                    accf[q + np.uint64(6)] += ww * f5
                cntf[pix] = m + np.uint8(1)
                if m + 1 == k:  # this pixel is now full: tell the windows that contain it
                    for er in range(-w, w + 1):
                        for ec in range(-w, w + 1):
                            fullf[np.uint64(base + dc + er * sp + ec)] += np.uint16(1)


@nb.njit(cache=True, nogil=True)
def raster_sorted(feats, n, prow, pcol, pdep, pidx, s, radius, k, w, row_lo, row_hi, loc_view, loc_lin,
                  out, filled, sums, counts, cnt, acc, full, full_init):
    """Rows [row_lo, row_hi) of every view, from points in depth order (see depth_order).

    feats (N, 6) as from prepare_points; radius in NDC; k points per pixel (< 256); w the pixel
    window's half-width (mvpdata.ops.render.window). Writes out (V, 10, s, s) channels 0-5 and 7-9 and
    channel 6 as the absolute nearest depth (-1 where empty), filled (V, s, s) bool, and each view's
    depth sum and filled count over these rows into sums, counts (V,): the caller subtracts the
    image mean once all rows are done (subtract_mean_depth), so threads can share an image's rows.
    cnt (P, P) uint8, acc (P, P, 8) float32 and full (P, P) uint16 with P = s + 2w + 1 are scratch
    (per thread); full_init (P, P) uint16 is window_full_init(s, w): per pixel, how many pixels of
    its window lie outside the image (those count as full)."""
    half = np.float32(s / 2.0)
    r_px = np.float32(radius) * half
    r2 = r_px * r_px
    cntf = cnt.ravel()
    accf = acc.ravel()
    featf = feats.ravel()
    fullf = full.ravel()
    for v in range(prow.shape[0]):
        cnt[row_lo:row_hi + 2 * w + 1] = 0
        # the rows of other threads never fill here: their windows are never skipped (safe)
        full[row_lo:row_hi + 2 * w + 1] = full_init[row_lo:row_hi + 2 * w + 1]
        if w == 1:
            splat(1, n, s, r2, k, row_lo, row_hi, prow[v], pcol[v], pdep[v], pidx[v], featf, cntf, accf, fullf)
        else:
            splat(w, n, s, r2, k, row_lo, row_hi, prow[v], pcol[v], pdep[v], pidx[v], featf, cntf, accf, fullf)
        dsum = 0.0
        dcount = 0
        lv = loc_view[v]
        for rr in range(row_lo, row_hi):
            lr = loc_lin[rr]
            o7, o8, o9 = out[v, 7, rr], out[v, 8, rr], out[v, 9, rr]
            for cc in range(s):
                o7[cc] = lv
                o8[cc] = lr
                o9[cc] = loc_lin[cc]
            for cc in range(s):
                if cnt[rr + w, cc + w] == 0:
                    for c in range(6):
                        out[v, c, rr, cc] = 0.0
                    out[v, 6, rr, cc] = -1.0
                    filled[v, rr, cc] = False
                    continue
                q = np.uint64(((rr + w) * (s + 2 * w + 1) + cc + w) * 8)  # no array views here: they cost refcounts
                wsum = accf[q]
                for c in range(6):
                    out[v, c, rr, cc] = accf[q + np.uint64(c + 1)] / wsum
                depth = accf[q + np.uint64(7)]
                out[v, 6, rr, cc] = depth
                filled[v, rr, cc] = True
                dsum += depth
                dcount += 1
        sums[v] = dsum
        counts[v] = dcount


def window_full_init(s: int, w: int) -> np.ndarray:
    """(P, P) uint16, P = s + 2w + 1, for raster_sorted: per padded pixel, the number of pixels of
    its (2w + 1)^2 window that lie outside the s x s image."""
    p = s + 2 * w + 1
    inside = np.zeros((p + 2 * w, p + 2 * w), np.int32)
    inside[2 * w:2 * w + s, 2 * w:2 * w + s] = 1
    win = np.lib.stride_tricks.sliding_window_view(inside, (2 * w + 1, 2 * w + 1)).sum(axis=(2, 3))
    return ((2 * w + 1) ** 2 - win).astype(np.uint16)


@nb.njit(cache=True, nogil=True)
def subtract_mean_depth(out, filled, row_lo, row_hi, means):
    """Channel 6 of out (V, 10, s, s) in rows [row_lo, row_hi): absolute depth -> depth minus its
    image's mean, means (V,), on filled pixels (empty ones stay -1)."""
    for v in range(out.shape[0]):
        mean = means[v]
        for rr in range(row_lo, row_hi):
            for cc in range(out.shape[3]):
                if filled[v, rr, cc]:
                    out[v, 6, rr, cc] = out[v, 6, rr, cc] - mean


@nb.njit(cache=True, nogil=True)
def decode_views(rgb, depth, axes, depth_scale, loc_view, loc_lin, out):
    """A stored views sample back to (V, 10, s, s) float32 in one pass per view.

    rgb (V, 3, s, s) uint8, depth (V, s, s) uint16 (0 empty, else round(d * depth_scale) + 1 with d
    the absolute depth in [0, 2]); axes (V, 3, 2) as for raster_sorted. Channels 0-2 are the pixel
    centre unprojected at its depth (0 where empty), 3-5 rgb / 255, 6 depth minus the image's mean
    over filled pixels (-1 where empty), 7-9 the location values."""
    s = depth.shape[2]
    inv = np.float32(1.0) / np.float32(255.0)
    one = np.float32(1.0)
    for v in range(depth.shape[0]):
        total = 0.0
        n = 0
        for r in range(s):
            for c in range(s):
                q = depth[v, r, c]
                if q > 0:
                    total += (np.float32(q) - one) / depth_scale
                    n += 1
        mean = np.float32(total / n) if n > 0 else np.float32(0.0)
        a_ax, a_sg = axes[v, 0, 0], np.float32(axes[v, 0, 1])
        b_ax, b_sg = axes[v, 1, 0], np.float32(axes[v, 1, 1])
        d_ax, d_sg = axes[v, 2, 0], np.float32(axes[v, 2, 1])
        lv = loc_view[v]
        for r in range(s):
            centre_r = (np.float32(2 * r + 1)) / np.float32(s) - one
            for c in range(s):
                out[v, 3, r, c] = np.float32(rgb[v, 0, r, c]) * inv
                out[v, 4, r, c] = np.float32(rgb[v, 1, r, c]) * inv
                out[v, 5, r, c] = np.float32(rgb[v, 2, r, c]) * inv
                out[v, 7, r, c] = lv
                out[v, 8, r, c] = loc_lin[r]
                out[v, 9, r, c] = loc_lin[c]
                q = depth[v, r, c]
                if q == 0:
                    out[v, 0, r, c] = 0.0
                    out[v, 1, r, c] = 0.0
                    out[v, 2, r, c] = 0.0
                    out[v, 6, r, c] = -1.0
                    continue
                d = (np.float32(q) - one) / depth_scale
                out[v, 6, r, c] = d - mean
                out[v, a_ax, r, c] = a_sg * ((np.float32(2 * c + 1)) / np.float32(s) - one)
                out[v, b_ax, r, c] = -b_sg * centre_r
                out[v, d_ax, r, c] = d_sg * (one - d)


@nb.njit(cache=True, nogil=True)
def encode_views(views, means, filled, depth_scale, rgb_out, depth_out):
    """The stored form of one sample, in one pass: rgb_out (V, 3, s, s) uint8 = rint(clip(rgb, 0, 1)
    * 255), depth_out (V, s, s) uint16 = rint(clip(depth + mean, 0, 2) * depth_scale) + 1 where
    filled, else 0. views (V, 10, s, s) float32, means (V,) float32, filled (V, s, s) bool.
    The same float32 arithmetic as the NumPy expression it replaces (mvpdata.store.views)."""
    zero = np.float32(0.0)
    one = np.float32(1.0)
    two = np.float32(2.0)
    k255 = np.float32(255.0)
    for v in range(views.shape[0]):
        mean = means[v]
        for r in range(views.shape[2]):
            for c in range(views.shape[3]):
                for ch in range(3):
                    x = min(max(views[v, 3 + ch, r, c], zero), one)
                    rgb_out[v, ch, r, c] = np.uint8(np.rint(x * k255))
                if filled[v, r, c]:
                    d = min(max(views[v, 6, r, c] + mean, zero), two)
                    depth_out[v, r, c] = np.uint16(np.rint(d * depth_scale) + one)
                else:
                    depth_out[v, r, c] = 0


@nb.njit(inline="always")
def _np_min(a, b):
    # NumPy's min: a NaN wins (min() of Python and LLVM would drop it)
    return a if a != a or (b == b and a <= b) else b


@nb.njit(inline="always")
def _np_max(a, b):
    return a if a != a or (b == b and a >= b) else b


@nb.njit(cache=True, nogil=True)
def turn_and_scale(xyz, c, s, scale, moved, lo, hi):
    """The first half of render-views' object augmentation, in one pass (float64, the same
    operations in the same order as its NumPy statement, mvpdata.stages.render_views.augment_numpy):
    turn xyz (N, 3) by the angle with cosine c and sine s about the vertical through its bounding
    box centre, then scale about that centre. Writes moved (N, 3) float64 and its bounds lo, hi (3,)."""
    n = xyz.shape[0]
    cmin = np.empty(3, np.float32)
    cmax = np.empty(3, np.float32)
    for k in range(3):
        cmin[k] = xyz[0, k]
        cmax[k] = xyz[0, k]
    for i in range(1, n):
        for k in range(3):
            cmin[k] = _np_min(cmin[k], xyz[i, k])
            cmax[k] = _np_max(cmax[k], xyz[i, k])
    centre = np.empty(3, np.float64)
    for k in range(3):
        centre[k] = np.float64((cmin[k] + cmax[k]) / np.float32(2.0))
    for k in range(3):
        lo[k] = np.inf
        hi[k] = -np.inf
    for i in range(n):
        r0 = np.float64(xyz[i, 0]) - centre[0]
        r1 = np.float64(xyz[i, 1]) - centre[1]
        r2 = np.float64(xyz[i, 2]) - centre[2]
        m0 = ((c * r0 - s * r1) + centre[0] - centre[0]) * scale
        m1 = ((s * r0 + c * r1) + centre[1] - centre[1]) * scale
        m2 = ((r2 + centre[2]) - centre[2]) * scale
        moved[i, 0] = m0
        moved[i, 1] = m1
        moved[i, 2] = m2
        lo[0] = _np_min(lo[0], m0)
        lo[1] = _np_min(lo[1], m1)
        lo[2] = _np_min(lo[2], m2)
        hi[0] = _np_max(hi[0], m0)
        hi[1] = _np_max(hi[1], m1)
        hi[2] = _np_max(hi[2], m2)
