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


@nb.njit(cache=True, nogil=True)
def raster_rows(cube, rgb, axes, s, radius, k, w, row_lo, row_hi, loc_view, loc_lin, out, sums, counts,
                cnt_buf, zb_buf, idx_buf, wt_buf):
    """The numba rasteriser behind mvpdata.render.render_views, for image rows [row_lo, row_hi).

    cube (N, 3) float32 in [-1, 1], rgb (N, 3) float32 in [0, 1], axes (V, 3, 2) int64 of
    (axis, sign) for a, b and depth; loc_view (V,) and loc_lin (s,) the pixel-location values.
    Writes channels 0-5 and 7-9 of out (V, 10, s, s) in those rows, channel 6 as the absolute
    nearest depth (-1 where empty), and each view's depth sum and filled-pixel count into sums
    and counts (V,): the caller subtracts the mean once all rows are done, so that threads can
    share the rows of an image. cnt_buf (V, s, s) int32, zb_buf / wt_buf (V, s, s, k) float32 and
    idx_buf (V, s, s, k) int32 are scratch space, passed in because allocating them per call costs
    more than the work. Arithmetic is in float32, as in the torch path, so both keep the same
    fragments; ties in depth go to the point that comes first."""
    n_views = axes.shape[0]
    half = np.float32(s / 2.0)
    r_px = np.float32(radius) * half
    r2 = r_px * r_px
    one = np.float32(1.0)
    for v in range(n_views):
        cnt = cnt_buf[v]
        cnt[row_lo:row_hi] = 0
        zb = zb_buf[v]
        idx = idx_buf[v]
        wt = wt_buf[v]
        a_ax, a_sg = axes[v, 0, 0], np.float32(axes[v, 0, 1])
        b_ax, b_sg = axes[v, 1, 0], np.float32(axes[v, 1, 1])
        d_ax, d_sg = axes[v, 2, 0], np.float32(axes[v, 2, 1])
        for i in range(cube.shape[0]):
            rowf = (one - b_sg * cube[i, b_ax]) * half - np.float32(0.5)
            r0 = int(np.floor(rowf + np.float32(0.5)))
            if r0 + w < row_lo or r0 - w >= row_hi:
                continue
            d = one - d_sg * cube[i, d_ax]
            colf = (one + a_sg * cube[i, a_ax]) * half - np.float32(0.5)
            c0 = int(np.floor(colf + np.float32(0.5)))
            for rr in range(max(r0 - w, row_lo), min(r0 + w + 1, row_hi)):
                dy = np.float32(rr) - rowf
                for cc in range(max(c0 - w, 0), min(c0 + w + 1, s)):
                    dx = np.float32(cc) - colf
                    d2 = dx * dx + dy * dy
                    if d2 >= r2:
                        continue
                    m = cnt[rr, cc]
                    if m == k and d >= zb[rr, cc, k - 1]:
                        continue
                    j = m if m < k else k - 1
                    while j > 0 and zb[rr, cc, j - 1] > d:
                        zb[rr, cc, j] = zb[rr, cc, j - 1]
                        idx[rr, cc, j] = idx[rr, cc, j - 1]
                        wt[rr, cc, j] = wt[rr, cc, j - 1]
                        j -= 1
                    zb[rr, cc, j] = d
                    idx[rr, cc, j] = i
                    wt[rr, cc, j] = one - d2 / r2
                    if m < k:
                        cnt[rr, cc] = m + 1
        dsum = 0.0
        dcount = 0
        for rr in range(row_lo, row_hi):
            for cc in range(s):
                out[v, 7, rr, cc] = loc_view[v]
                out[v, 8, rr, cc] = loc_lin[rr]
                out[v, 9, rr, cc] = loc_lin[cc]
                m = cnt[rr, cc]
                if m == 0:
                    for c in range(6):
                        out[v, c, rr, cc] = 0.0
                    out[v, 6, rr, cc] = -1.0
                    continue
                wsum = np.float32(0.0)
                acc0 = np.float32(0.0)
                acc1 = np.float32(0.0)
                acc2 = np.float32(0.0)
                acc3 = np.float32(0.0)
                acc4 = np.float32(0.0)
                acc5 = np.float32(0.0)
                for j in range(m):
                    p = idx[rr, cc, j]
                    ww = wt[rr, cc, j]
                    wsum += ww
                    acc0 += ww * cube[p, 0]
                    acc1 += ww * cube[p, 1]
                    acc2 += ww * cube[p, 2]
                    acc3 += ww * rgb[p, 0]
                    acc4 += ww * rgb[p, 1]
                    acc5 += ww * rgb[p, 2]
                out[v, 0, rr, cc] = acc0 / wsum
                out[v, 1, rr, cc] = acc1 / wsum
                out[v, 2, rr, cc] = acc2 / wsum
                out[v, 3, rr, cc] = acc3 / wsum
                out[v, 4, rr, cc] = acc4 / wsum
                out[v, 5, rr, cc] = acc5 / wsum
                out[v, 6, rr, cc] = zb[rr, cc, 0]
                dsum += zb[rr, cc, 0]
                dcount += 1
        sums[v] = dsum
        counts[v] = dcount


@nb.njit(cache=True, nogil=True)
def subtract_mean_depth(out, sums, counts, means):
    """Channel 6 of out (V, 10, s, s): absolute depth -> depth minus its image's mean (empty stays
    -1). sums, counts (T, V) are the row blocks' partial sums; writes means (V,)."""
    for v in range(out.shape[0]):
        total = 0.0
        n = 0
        for t in range(sums.shape[0]):
            total += sums[t, v]
            n += counts[t, v]
        mean = np.float32(total / n) if n > 0 else np.float32(0.0)
        means[v] = mean
        for rr in range(out.shape[2]):
            for cc in range(out.shape[3]):
                if out[v, 6, rr, cc] >= 0:  # filled (absolute depth >= 0); empty pixels hold -1
                    out[v, 6, rr, cc] = out[v, 6, rr, cc] - mean
