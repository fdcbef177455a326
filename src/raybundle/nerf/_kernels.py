"""numba kernels for the CPU hot loops of the grid field: the hash encoding (forward, and its scatter-add
backward) and ray marching through the occupancy grid.

torch's own ops would materialise (N, levels, 8, 3) index tensors for the encoding, several hundred MB for one
batch, and spend their time in memory traffic; one fused loop per point touches only the table rows it needs.
The backward runs its prange over levels, whose table rows are disjoint, so threads never add into the same row.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from raybundle._jit import threaded_kernel

_P1 = np.uint64(2654435761)
_P2 = np.uint64(805459861)


@nb.njit(cache=True, inline="always")
def _vertex(ix, iy, iz, res, dense, table_size):
    # Dense levels fit the table by construction; table_size is a power of two, so the hash's modulo is a mask.
    if dense:
        s = res + 1
        return ix + s * (iy + s * iz)
    h = np.uint64(ix) ^ (np.uint64(iy) * _P1) ^ (np.uint64(iz) * _P2)
    return np.int64(h & np.uint64(table_size - 1))


@threaded_kernel
def hash_encode_forward(x, table, resolutions, dense, table_size, out):
    """out (N, L·F) = trilinear blend of the table rows (L·T, F) at the 8 vertices around x (N, 3) in [0, 1]^3,
    level by level: one level's table at a time stays in cache (points outer would touch all L tables)."""
    n, levels, feats = x.shape[0], resolutions.shape[0], table.shape[1]
    for lv in range(levels):
        res = resolutions[lv]
        base = lv * table_size
        for i in nb.prange(n):
            px, py, pz = x[i, 0] * res, x[i, 1] * res, x[i, 2] * res
            fx, fy, fz = math.floor(px), math.floor(py), math.floor(pz)
            wx, wy, wz = px - fx, py - fy, pz - fz
            ix, iy, iz = int(fx), int(fy), int(fz)
            for f in range(feats):
                out[i, lv * feats + f] = 0.0
            for c in range(8):
                cx, cy, cz = c & 1, (c >> 1) & 1, (c >> 2) & 1
                w = (wx if cx else 1.0 - wx) * (wy if cy else 1.0 - wy) * (wz if cz else 1.0 - wz)
                row = base + _vertex(ix + cx, iy + cy, iz + cz, res, dense[lv], table_size)
                for f in range(feats):
                    out[i, lv * feats + f] += w * table[row, f]


@threaded_kernel
def hash_encode_backward(x, grad_out, resolutions, dense, table_size, grad_table):
    """grad_table (L·T, F) += the transpose of ``hash_encode_forward`` applied to grad_out (N, L·F)."""
    n, levels, feats = x.shape[0], resolutions.shape[0], grad_table.shape[1]
    for lv in nb.prange(levels):
        res = resolutions[lv]
        base = lv * table_size
        for i in range(n):
            px, py, pz = x[i, 0] * res, x[i, 1] * res, x[i, 2] * res
            fx, fy, fz = math.floor(px), math.floor(py), math.floor(pz)
            wx, wy, wz = px - fx, py - fy, pz - fz
            ix, iy, iz = int(fx), int(fy), int(fz)
            for c in range(8):
                cx, cy, cz = c & 1, (c >> 1) & 1, (c >> 2) & 1
                w = (wx if cx else 1.0 - wx) * (wy if cy else 1.0 - wy) * (wz if cz else 1.0 - wz)
                row = base + _vertex(ix + cx, iy + cy, iz + cz, res, dense[lv], table_size)
                for f in range(feats):
                    grad_table[row, f] += w * grad_out[i, lv * feats + f]


@nb.njit(cache=True, inline="always")
def _box_span(ox, oy, oz, dx, dy, dz, near):
    """Entry and exit depth of the ray in the box [-1, 1]^3 (t0 >= near); t1 <= t0 when it misses."""
    t0, t1 = near, 1e30
    for o, d in ((ox, dx), (oy, dy), (oz, dz)):
        if abs(d) < 1e-12:
            if abs(o) > 1.0:
                return 1.0, 0.0
            continue
        a, b = (-1.0 - o) / d, (1.0 - o) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
    return t0, t1


@threaded_kernel
def march_rays(origins, dirs, occupancy, grid_res, step, jitter, near, max_samples, counts, ray_idx, t_out):
    """Samples of each ray at depths t0 + (k + jitter) · step inside the box that fall in occupied cells of the
    (G, G, G) occupancy grid (indexed [x, y, z] over [-1, 1]^3). With ``ray_idx`` of length 0 only ``counts`` (R,)
    is filled (at most max_samples per ray); else ray_idx (S,), t_out (S,) are written, ray after ray, at the
    offsets cumsum(counts) - counts."""
    n = origins.shape[0]
    fill = ray_idx.shape[0] > 0
    offsets = np.zeros(n, np.int64)
    if fill:
        acc = 0
        for r in range(n):
            offsets[r] = acc
            acc += counts[r]
    for r in nb.prange(n):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        t0, t1 = _box_span(ox, oy, oz, dx, dy, dz, near)
        k_count = 0
        if t1 > t0:
            t = t0 + jitter[r] * step
            while t < t1 and k_count < max_samples:
                gx = int((ox + t * dx + 1.0) * 0.5 * grid_res)
                gy = int((oy + t * dy + 1.0) * 0.5 * grid_res)
                gz = int((oz + t * dz + 1.0) * 0.5 * grid_res)
                gx, gy, gz = min(max(gx, 0), grid_res - 1), min(max(gy, 0), grid_res - 1), min(max(gz, 0), grid_res - 1)
                if occupancy[gx, gy, gz]:
                    if fill:
                        ray_idx[offsets[r] + k_count] = r
                        t_out[offsets[r] + k_count] = t
                    k_count += 1
                t += step
        if not fill:
            counts[r] = k_count
