"""Where the renderer's splatting time goes, and how far it is from the 3x goal.

On real clouds (20K points, 5 views at 220 x 220), one thread, per sample of 5 views:
  * the kernel's splatting loop as render_views runs it (points in depth order, discs, K = 5);
  * the same loop without any accumulation (window tests, disc tests, per-pixel counts and the
    "window full" skip only): a lower bound for any variant that keeps this algorithm;
  * a table-driven variant (the disc test of the 9 cells as a bit mask, then a loop over the set
    bits with branch-free accumulation), held to the same bits as the kernel.
Prints ms per sample. The depth sorts, the output pass and Python come on top (docs/benchmarks.md).

    python benchmarks/probe_splat.py [--objects 50]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numba as nb
import numpy as np

from mvpdata import contract, kernels
from mvpdata.kernels import _splat
from mvpdata.render import _Job, view_axes
from mvpdata.stages.build_points import PointParams, build_points
from mvpdata.store import open_points

CELLS = np.zeros((512, 9), np.int8)  # per 9-bit mask of cells inside the disc: those cells, ascending
NCELL = np.zeros(512, np.int8)
for _m in range(512):
    _c = [i for i in range(9) if _m >> i & 1]
    NCELL[_m] = len(_c)
    CELLS[_m, :len(_c)] = _c


@nb.njit(nogil=True)
def splat_kernel(n, s, r2, k, pr, pc, pd, pi, featf, cntf, accf, fullf):
    _splat(1, n, s, r2, k, 0, s, pr, pc, pd, pi, featf, cntf, accf, fullf)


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=50)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        uids = [f"random_urdfs/{i:03d}" for i in range(args.objects - 4)] + ["duck", "teddy", "mug", "lego"]
        build_points("builtin:pybullet", tmp / "p.zarr", params=PointParams(points=20000), uids=uids, progress=False)
        s = contract.IMAGE_SIZE
        job = _Job(view_axes(contract.VIEWS), contract.VIEWS, s, contract.POINT_RADIUS_NDC, 5, True)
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
        alt = list(_snap(run(splat_table, True), cnt, acc))
        same = sum(np.array_equal(c, c2) and np.array_equal(a[c > 0].view(np.uint32), a2[c > 0].view(np.uint32))
                   for (c, a), (c2, a2) in zip(ref, alt))
        print(f"table variant: {same} of {len(ref)} views bit-identical to the kernel")
        for _ in run(splat_no_accumulation):  # compile
            pass
        for _ in range(3):
            times = {}
            for name, fn in (("kernel's splat", splat_kernel), ("no accumulation (lower bound)", splat_no_accumulation),
                             ("table-driven variant", splat_table)):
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
