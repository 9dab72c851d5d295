"""Where the renderer's splatting time goes, and how far it is from the 3x goal.

On real clouds (20K points, 5 views at 220 x 220), one thread, per sample of 5 views:
  * the kernel's splatting loop as render_views runs it (points in depth order, discs, K = 5);
  * the same loop without any accumulation (window tests, disc tests, per-pixel counts and the
    "window full" skip only): a lower bound for any variant that keeps this algorithm;
  * a table-driven variant (the disc test of the 9 cells as a bit mask, then a loop over the set
    bits with branch-free accumulation), held to the same bits as the kernel;
  * a branch-free variant: all 9 cells of every point are updated, with weight 0 (and the old
    values kept) where a cell is outside the disc or full; held to the same bits. It removes the
    disc test's branch mispredictions (that branch alone costs about 2.7 ms: a loop that reads the
    per-pixel count behind it takes 3.0 ms, 1.3 ms with the test folded into a select) and pays
    about as much for the unconditional work. LLVM's SLP vectoriser is on for this probe (it packs
    the 8 accumulators of a cell; NUMBA_SLP_VECTORIZE=0 makes this variant about 20% slower).
Prints ms per sample. The depth sorts, the output pass and Python come on top (docs/benchmarks.md).

    python benchmarks/probe_splat.py [--objects 50]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_SLP_VECTORIZE", "1")  # read when numba is first imported
import numba as nb  # noqa: E402
import numpy as np

from mvpdata import contract
from mvpdata.configs.stages import PointParams
from mvpdata.ops import kernels
from mvpdata.ops.kernels import splat
from mvpdata.ops.render import RenderJob, view_axes
from mvpdata.stages.build_points import build_points
from mvpdata.store import open_points

CELLS = np.zeros((512, 9), np.int8)  # per 9-bit mask of cells inside the disc: those cells, ascending
NCELL = np.zeros(512, np.int8)
for _m in range(512):
    _c = [i for i in range(9) if _m >> i & 1]
    NCELL[_m] = len(_c)
    CELLS[_m, :len(_c)] = _c


@nb.njit(nogil=True)
def splat_kernel(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    splat(1, n, s, r2, k, 0, s, pr, pc, pd, pi, featf, cntf, accf, fullf)


@nb.njit(nogil=True)
def splat_no_accumulation(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    h = np.float32(0.5)
    sp = s + 3
    ku = np.uint8(k)
    total = 0
    for j in range(n):
        rowf, colf = pr[j], pc[j]
        r0, c0 = int(rowf + h), int(colf + h)
        centre = (r0 + 1) * sp + c0 + 1
        if fullf[np.uint64(centre)] == 9:
            continue
        for dr in range(-1, 2):
            rr = r0 + dr
            dy = np.float32(rr) - rowf
            dy2 = dy * dy
            for dc in range(-1, 2):
                cc = c0 + dc
                dx = np.float32(cc) - colf
                if dx * dx + dy2 >= r2 or rr < 0 or rr >= s or cc < 0 or cc >= s:
                    continue
                pix = np.uint64(centre + dr * sp + dc)
                m = cntf[pix]
                if m == ku:
                    continue
                cntf[pix] = m + np.uint8(1)
                total += 1
                if m + 1 == k:
                    for er in range(-1, 2):
                        for ec in range(-1, 2):
                            fullf[np.uint64(np.int64(pix) + er * sp + ec)] += np.uint16(1)
    return total


@nb.njit(nogil=True)
def splat_table(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    # accumulators must start at zero: every fragment adds (weight 0 where the pixel is full)
    one, h, zero = np.float32(1.0), np.float32(0.5), np.float32(0.0)
    sp = s + 3
    ku = np.uint8(k)
    d2s = np.empty(9, np.float32)
    offs = np.empty(9, np.int64)
    for cell in range(9):
        offs[cell] = (cell // 3 - 1) * sp + (cell % 3 - 1)
    fv = np.empty(7, np.float32)
    for j in range(n):
        rowf, colf = pr[j], pc[j]
        r0, c0 = int(rowf + h), int(colf + h)
        centre = (r0 + 1) * sp + c0 + 1
        if fullf[np.uint64(centre)] == 9:
            continue
        mask = 0
        for a in range(3):
            rr = r0 + a - 1
            dy = np.float32(rr) - rowf
            dy2 = dy * dy
            rok = (rr >= 0) & (rr < s)
            for b in range(3):
                cc = c0 + b - 1
                dx = np.float32(cc) - colf
                d2 = dx * dx + dy2
                d2s[a * 3 + b] = d2
                mask |= int((d2 < r2) & rok & (cc >= 0) & (cc < s)) << (a * 3 + b)
        nc = NCELL[mask]
        p = np.uint64(pi[j]) * np.uint64(6)
        fv[0] = one
        for t in range(6):
            fv[t + 1] = featf[p + np.uint64(t)]
        d = pd[j]
        for t in range(nc):
            cell = CELLS[mask, t]
            pix = np.uint64(centre + offs[cell])
            m = cntf[pix]
            take = m != ku
            ww = (one - d2s[cell] / r2) if take else zero
            q = pix * np.uint64(8)
            for u in range(7):
                accf[q + np.uint64(u)] += ww * fv[u]
            accf[q + np.uint64(7)] += d if m == 0 else zero
            cntf[pix] = m + np.uint8(take)
            if take and m + 1 == k:
                for er in range(-1, 2):
                    for ec in range(-1, 2):
                        fullf[np.uint64(np.int64(pix) + er * sp + ec)] += np.uint16(1)


@nb.njit(inline="always", nogil=True, error_model="numpy")
def _cell_branch_free(pix, d2, inside, r2, ku, k, d, f0, f1, f2, f3, f4, f5, cntf, accf, fullf, sp):
    one = np.float32(1.0)
    m = cntf[pix]
    ok = inside & (m != ku)
    first = ok & (m == 0)
    ww = (one - d2 / r2) * np.float32(ok)  # error_model numpy: no zero-division branch
    keep = np.float32(m != 0)  # the first fragment overwrites, later ones add (bit for bit the kernel)
    w7 = np.float32(first)
    q = pix * np.uint64(8)
    a0, a1, a2, a3 = accf[q], accf[q + np.uint64(1)], accf[q + np.uint64(2)], accf[q + np.uint64(3)]
    a4, a5, a6, a7 = accf[q + np.uint64(4)], accf[q + np.uint64(5)], accf[q + np.uint64(6)], accf[q + np.uint64(7)]
    accf[q] = a0 * keep + ww
    accf[q + np.uint64(1)] = a1 * keep + ww * f0
    accf[q + np.uint64(2)] = a2 * keep + ww * f1
    accf[q + np.uint64(3)] = a3 * keep + ww * f2
    accf[q + np.uint64(4)] = a4 * keep + ww * f3
    accf[q + np.uint64(5)] = a5 * keep + ww * f4
    accf[q + np.uint64(6)] = a6 * keep + ww * f5
    accf[q + np.uint64(7)] = a7 * (one - w7) + w7 * d
    cntf[pix] = m + np.uint8(ok)
    if ok & (m + 1 == k):
        for er in range(-1, 2):
            for ec in range(-1, 2):
                fullf[np.uint64(np.int64(pix) + er * sp + ec)] += np.uint16(1)


@nb.njit(nogil=True, error_model="numpy")
def splat_branch_free(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    # accumulators must start finite (0 * NaN would leak): the probe zeroes them once
    h = np.float32(0.5)
    sp = s + 3
    ku = np.uint8(k)
    for j in range(n):
        rowf, colf = pr[j], pc[j]
        r0, c0 = int(rowf + h), int(colf + h)
        centre = (r0 + 1) * sp + c0 + 1
        if fullf[np.uint64(centre)] == 9:
            continue
        p = np.uint64(pi[j]) * np.uint64(6)
        f0, f1, f2 = featf[p], featf[p + np.uint64(1)], featf[p + np.uint64(2)]
        f3, f4, f5 = featf[p + np.uint64(3)], featf[p + np.uint64(4)], featf[p + np.uint64(5)]
        d = pd[j]
        for a in range(3):
            rr = r0 + a - 1
            dy = np.float32(rr) - rowf
            dy2 = dy * dy
            rok = (rr >= 0) & (rr < s)
            for b in range(3):
                cc = c0 + b - 1
                dx = np.float32(cc) - colf
                d2 = dx * dx + dy2
                inside = (d2 < r2) & rok & (cc >= 0) & (cc < s)
                _cell_branch_free(np.uint64(centre + (a - 1) * sp + (b - 1)), d2, inside, r2, ku, k, d,
                                  f0, f1, f2, f3, f4, f5, cntf, accf, fullf, sp)


@nb.njit(nogil=True, error_model="numpy")
def count_reads(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf, select=False):
    # the disc test and a read of the per-pixel count behind it, nothing else: as a branch
    # (select=False, as the kernel has it) or folded into a select
    h = np.float32(0.5)
    sp = s + 3
    ku = np.uint8(k)
    t = 0
    for j in range(n):
        rowf, colf = pr[j], pc[j]
        r0, c0 = int(rowf + h), int(colf + h)
        centre = (r0 + 1) * sp + c0 + 1
        if fullf[np.uint64(centre)] == 9:
            continue
        for dr in range(-1, 2):
            dy = np.float32(r0 + dr) - rowf
            dy2 = dy * dy
            for dc in range(-1, 2):
                dx = np.float32(c0 + dc) - colf
                pix = np.uint64(centre + dr * sp + dc)
                if select:
                    t += (dx * dx + dy2 < r2) & (cntf[pix] != ku)
                elif dx * dx + dy2 < r2:
                    t += cntf[pix] != ku
    return t


@nb.njit(nogil=True, error_model="numpy")
def count_reads_branch(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    return count_reads(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf, False)


@nb.njit(nogil=True, error_model="numpy")
def count_reads_select(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    return count_reads(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf, True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=50)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        uids = [f"random_urdfs/{i:03d}" for i in range(args.objects - 4)] + ["duck", "teddy", "mug", "lego"]
        build_points("builtin:pybullet", tmp / "p.zarr", params=PointParams(points=20000), uids=uids, progress=False)
        s = contract.IMAGE_SIZE
        job = RenderJob(view_axes(contract.VIEWS), contract.VIEWS, s, contract.POINT_RADIUS_NDC, 5, True)
        r2 = (np.float32(contract.POINT_RADIUS_NDC) * np.float32(s / 2)) ** 2
        prepared = []
        for _, x, c in open_points(tmp / "p.zarr"):
            scr, n = job._prepare(x, c)
            for v in range(5):
                job._sort(scr, n, v, scr.keys)
            prepared.append((scr.feats[:n].ravel().copy(), n, scr.prow[:, :n].copy(), scr.pcol[:, :n].copy(),
                             scr.pdep[:, :n].copy(), scr.pidx[:, :n].copy()))
        p = s + 3
        cnt, acc, full = np.zeros((p, p), np.uint8), np.zeros((p, p, 8), np.float32), np.zeros((p, p), np.uint16)
        init = kernels.window_full_init(s, 1)

        def run(fn, zero_acc=False):
            for feats, n, prow, pcol, pdep, pidx in prepared:
                for v in range(5):
                    cnt[:] = 0
                    full[:] = init
                    if zero_acc:
                        acc[:] = 0
                    fn(n, s, r2, 5, prow[v], pcol[v], pdep[v], pidx[v], feats, cnt.ravel(), acc.ravel(), full.ravel())
                    yield

        # the table variant gives the kernel's bits: compare every filled pixel of every view
        ref = list(_snap(run(splat_kernel, True), cnt, acc))
        for name, fn in (("table", splat_table), ("branch-free", splat_branch_free)):
            alt = list(_snap(run(fn, True), cnt, acc))
            same = sum(np.array_equal(c, c2) and np.array_equal(a[c > 0].view(np.uint32), a2[c > 0].view(np.uint32))
                       for (c, a), (c2, a2) in zip(ref, alt))
            print(f"{name} variant: {same} of {len(ref)} views bit-identical to the kernel")
        for fn in (splat_no_accumulation, count_reads_branch, count_reads_select):  # compile
            for _ in run(fn):
                pass
        for _ in range(3):
            times = {}
            for name, fn in (("kernel's splat", splat_kernel), ("no accumulation (lower bound)", splat_no_accumulation),
                             ("table-driven variant", splat_table), ("branch-free variant", splat_branch_free),
                             ("disc test + count read, branch", count_reads_branch),
                             ("the same, select", count_reads_select)):
                t = time.perf_counter()
                for _ in run(fn):
                    pass
                times[name] = (time.perf_counter() - t) / len(prepared) * 1e3
            print("  ".join(f"{k} {v:.2f} ms/sample" for k, v in times.items()))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _snap(gen, cnt, acc):
    for _ in gen:
        yield cnt.copy(), acc.copy()


if __name__ == "__main__":
    main()
