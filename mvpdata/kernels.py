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
