"""Numba kernels of PatchMatch stereo: the plane-induced cost of a depth/normal hypothesis, and the red–black
sweeps that propagate and refine hypotheses, parallel over the rows of one colour.

Conventions (float32 images in [0, 1], float64 geometry): the reference camera sits at the origin of its frame;
source s maps it by X_s = R[s]·X + t[s]. A hypothesis at pixel p is a depth d (z of the point X = d·K⁻¹·p) and a
unit normal n in the reference frame, facing the camera (n·X < 0). Its plane n·Y = n·X induces the homography
H_s = K_s·(R_s + t_s·nᵀ / (n·X))·K⁻¹ into source s.

Random numbers come from a hash of (pixel, iteration, draw), not from a generator's state, so that the result does
not depend on how the rows are split between threads (both flavours of ``threaded_kernel`` give the same maps).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from raybundle._jit import threaded_kernel

MAX_COST = 2.0  # 1 − NCC lies in [0, 2]; a source that does not see the pixel costs this much


@nb.njit(cache=True, inline="always")
def _hash01(a, b, c):
    """A uniform value in [0, 1) from three non-negative integers (a 32-bit integer hash)."""
    h = ((a * 73856093) ^ (b * 19349663) ^ (c * 83492791)) & 0xFFFFFFFF
    h = (((h >> 16) ^ h) * 0x45D9F3B) & 0xFFFFFFFF
    h = (((h >> 16) ^ h) * 0x45D9F3B) & 0xFFFFFFFF
    h = (h >> 16) ^ h
    return h / 4294967296.0


@nb.njit(cache=True, inline="always")
def _bilinear(img, s, h, w, u, v):
    """Bilinear sample of img[s] (img (S, H, W)) at (u, v), clamped to the border."""
    if u < 0.0:
        u = 0.0
    elif u > w - 1.001:
        u = w - 1.001
    if v < 0.0:
        v = 0.0
    elif v > h - 1.001:
        v = h - 1.001
    x0 = int(u)
    y0 = int(v)
    fx = u - x0
    fy = v - y0
    a = img[s, y0, x0] + fx * (img[s, y0, x0 + 1] - img[s, y0, x0])
    b = img[s, y0 + 1, x0] + fx * (img[s, y0 + 1, x0 + 1] - img[s, y0 + 1, x0])
    return a + fy * (b - a)


@nb.njit(cache=True)
def _source_costs(x, y, d, n0, n1, n2, offs, wts, rvals, mr, vr, kinv, srcs, src_hw, hs, rs, ts, kinv_s, geom,
                  src_depths, kref, photo, fb):
    """Per source the photometric cost 1 − NCC (photo (S,)) and, when ``geom``, the forward–backward reprojection
    error in pixels (fb (S,), inf where the source has no depth there) of hypothesis (d, n) at pixel (x, y).

    offs (M, 2) window offsets; wts (M,) bilateral weights summing to 1; rvals (M,) reference values; mr, vr their
    weighted mean and variance; hs (S, 3, 3) source intrinsics K_s.
    """
    num_src = srcs.shape[0]
    m = offs.shape[0]
    # The point and its plane, in the reference frame.
    rx = kinv[0, 0] * x + kinv[0, 1] * y + kinv[0, 2]
    ry = kinv[1, 0] * x + kinv[1, 1] * y + kinv[1, 2]
    rz = kinv[2, 0] * x + kinv[2, 1] * y + kinv[2, 2]
    px, py, pz = d * rx / rz, d * ry / rz, d
    c = n0 * px + n1 * py + n2 * pz
    # The window is the row-major square grid of _window_offsets: offsets lo, lo + step, ..., hi on each side.
    lo = offs[0, 0]
    step = offs[1, 0] - lo if m > 1 else 1
    side = (-2 * lo) // step + 1 if m > 1 else 1
    hi = lo + (side - 1) * step
    for s in range(num_src):
        photo[s] = MAX_COST
        fb[s] = np.inf
        if c > -1e-12:
            continue
        # Index the stacks directly: a view per source would cost numba an atomic reference count each time.
        # M = R + t nᵀ / c, then H = K_s M K⁻¹.
        m00 = rs[s, 0, 0] + ts[s, 0] * n0 / c
        m01 = rs[s, 0, 1] + ts[s, 0] * n1 / c
        m02 = rs[s, 0, 2] + ts[s, 0] * n2 / c
        m10 = rs[s, 1, 0] + ts[s, 1] * n0 / c
        m11 = rs[s, 1, 1] + ts[s, 1] * n1 / c
        m12 = rs[s, 1, 2] + ts[s, 1] * n2 / c
        m20 = rs[s, 2, 0] + ts[s, 2] * n0 / c
        m21 = rs[s, 2, 1] + ts[s, 2] * n1 / c
        m22 = rs[s, 2, 2] + ts[s, 2] * n2 / c
        a00 = hs[s, 0, 0] * m00 + hs[s, 0, 1] * m10 + hs[s, 0, 2] * m20
        a01 = hs[s, 0, 0] * m01 + hs[s, 0, 1] * m11 + hs[s, 0, 2] * m21
        a02 = hs[s, 0, 0] * m02 + hs[s, 0, 1] * m12 + hs[s, 0, 2] * m22
        a10 = hs[s, 1, 0] * m00 + hs[s, 1, 1] * m10 + hs[s, 1, 2] * m20
        a11 = hs[s, 1, 0] * m01 + hs[s, 1, 1] * m11 + hs[s, 1, 2] * m21
        a12 = hs[s, 1, 0] * m02 + hs[s, 1, 1] * m12 + hs[s, 1, 2] * m22
        a20 = hs[s, 2, 0] * m00 + hs[s, 2, 1] * m10 + hs[s, 2, 2] * m20
        a21 = hs[s, 2, 0] * m01 + hs[s, 2, 1] * m11 + hs[s, 2, 2] * m21
        a22 = hs[s, 2, 0] * m02 + hs[s, 2, 1] * m12 + hs[s, 2, 2] * m22
        h00 = a00 * kinv[0, 0] + a01 * kinv[1, 0] + a02 * kinv[2, 0]
        h01 = a00 * kinv[0, 1] + a01 * kinv[1, 1] + a02 * kinv[2, 1]
        h02 = a00 * kinv[0, 2] + a01 * kinv[1, 2] + a02 * kinv[2, 2]
        h10 = a10 * kinv[0, 0] + a11 * kinv[1, 0] + a12 * kinv[2, 0]
        h11 = a10 * kinv[0, 1] + a11 * kinv[1, 1] + a12 * kinv[2, 1]
        h12 = a10 * kinv[0, 2] + a11 * kinv[1, 2] + a12 * kinv[2, 2]
        h20 = a20 * kinv[0, 0] + a21 * kinv[1, 0] + a22 * kinv[2, 0]
        h21 = a20 * kinv[0, 1] + a21 * kinv[1, 1] + a22 * kinv[2, 1]
        h22 = a20 * kinv[0, 2] + a21 * kinv[1, 2] + a22 * kinv[2, 2]
        hh = src_hw[s, 0]
        ww = src_hw[s, 1]
        zc = h20 * x + h21 * y + h22
        if zc <= 0:
            continue
        uc = (h00 * x + h01 * y + h02) / zc
        vc = (h10 * x + h11 * y + h12) / zc
        if uc < 0 or vc < 0 or uc > ww - 1 or vc > hh - 1:
            continue
        sw = 0.0
        sww = 0.0
        srw = 0.0
        # Walk the window row by row, adding the homography's columns instead of multiplying per sample. When its
        # four corners land inside the image (a homography keeps the window's convex image between them), no
        # sample needs the border clamps.
        inside = True
        for corner in range(4):
            cx_ = x + (lo if corner % 2 == 0 else hi)
            cy_ = y + (lo if corner < 2 else hi)
            zq = h20 * cx_ + h21 * cy_ + h22
            if zq <= 0:
                inside = False
                break
            uq = (h00 * cx_ + h01 * cy_ + h02) / zq
            vq = (h10 * cx_ + h11 * cy_ + h12) / zq
            if uq < 0.0 or vq < 0.0 or uq > ww - 1.001 or vq > hh - 1.001:
                inside = False
                break
        du, dv, dz = h00 * step, h10 * step, h20 * step
        j = 0
        for row in range(side):
            qy = y + lo + row * step
            qx = x + lo
            nu = h00 * qx + h01 * qy + h02
            nv = h10 * qx + h11 * qy + h12
            z = h20 * qx + h21 * qy + h22
            for _col in range(side):
                if inside:
                    iz = 1.0 / z
                    u = nu * iz
                    v = nv * iz
                    x0 = int(u)
                    y0 = int(v)
                    fx = u - x0
                    fy = v - y0
                    p00 = srcs[s, y0, x0]
                    p01 = srcs[s, y0, x0 + 1]
                    p10 = srcs[s, y0 + 1, x0]
                    p11 = srcs[s, y0 + 1, x0 + 1]
                    a = p00 + fx * (p01 - p00)
                    b = p10 + fx * (p11 - p10)
                    val = a + fy * (b - a)
                else:
                    val = _bilinear(srcs, s, hh, ww, nu / max(z, 1e-9), nv / max(z, 1e-9))
                wv = wts[j] * val
                sw += wv
                sww += wv * val
                srw += wv * rvals[j]
                j += 1
                nu += du
                nv += dv
                z += dz
        vs = sww - sw * sw
        if vs < 1e-8:
            continue
        ncc = (srw - mr * sw) / math.sqrt(vr * vs)
        cost = 1.0 - ncc
        photo[s] = min(max(cost, 0.0), MAX_COST)
        if geom:
            # Forward: X into the source; look up the source's depth there; backward: that point into the reference.
            sx = rs[s, 0, 0] * px + rs[s, 0, 1] * py + rs[s, 0, 2] * pz + ts[s, 0]
            sy = rs[s, 1, 0] * px + rs[s, 1, 1] * py + rs[s, 1, 2] * pz + ts[s, 1]
            sz = rs[s, 2, 0] * px + rs[s, 2, 1] * py + rs[s, 2, 2] * pz + ts[s, 2]
            if sz <= 0:
                continue
            us = (hs[s, 0, 0] * sx + hs[s, 0, 1] * sy + hs[s, 0, 2] * sz) / sz
            vs_ = (hs[s, 1, 0] * sx + hs[s, 1, 1] * sy + hs[s, 1, 2] * sz) / sz
            iu = int(us + 0.5)
            iv = int(vs_ + 0.5)
            if iu < 0 or iv < 0 or iu >= ww or iv >= hh:
                continue
            ds = src_depths[s, iv, iu]
            if ds <= 0:
                continue
            bx = ds * (kinv_s[s, 0, 0] * us + kinv_s[s, 0, 1] * vs_ + kinv_s[s, 0, 2])
            by = ds * (kinv_s[s, 1, 0] * us + kinv_s[s, 1, 1] * vs_ + kinv_s[s, 1, 2])
            bz = ds
            # Back into the reference frame: Rᵀ (B − t).
            bx -= ts[s, 0]
            by -= ts[s, 1]
            bz -= ts[s, 2]
            qx = rs[s, 0, 0] * bx + rs[s, 1, 0] * by + rs[s, 2, 0] * bz
            qy = rs[s, 0, 1] * bx + rs[s, 1, 1] * by + rs[s, 2, 1] * bz
            qz = rs[s, 0, 2] * bx + rs[s, 1, 2] * by + rs[s, 2, 2] * bz
            if qz <= 0:
                continue
            ux = (kref[0, 0] * qx + kref[0, 1] * qy + kref[0, 2] * qz) / qz - x
            uy = (kref[1, 0] * qx + kref[1, 1] * qy + kref[1, 2] * qz) / qz - y
            fb[s] = math.sqrt(ux * ux + uy * uy)


@nb.njit(cache=True)
def _combined(photo, fb, geom, geom_weight, geom_max, best_k, scratch):
    """The mean of the ``best_k`` lowest per-source costs (photometric, plus geom_weight·min(fb, geom_max))."""
    s_n = photo.shape[0]
    for s in range(s_n):
        c = photo[s]
        if geom:
            c += geom_weight * min(fb[s], geom_max)
        scratch[s] = c
    k = min(best_k, s_n)
    total = 0.0
    # Partial selection: k passes that take the smallest remaining value (k and S are small).
    for i in range(k):
        best = i
        for j in range(i + 1, s_n):
            if scratch[j] < scratch[best]:
                best = j
        tmp = scratch[i]
        scratch[i] = scratch[best]
        scratch[best] = tmp
        total += scratch[i]
    return total / k


@nb.njit(cache=True)
def _window(ref, x, y, offs, sigma_color, sigma_spatial, wts, rvals):
    """Fill the bilateral weights (normalised) and reference values of the window at (x, y); return (mean,
    variance) of the reference values."""
    h, w = ref.shape
    centre = float(ref[y, x])
    total = 0.0
    for j in range(offs.shape[0]):
        qx = min(max(x + offs[j, 0], 0), w - 1)
        qy = min(max(y + offs[j, 1], 0), h - 1)
        val = float(ref[qy, qx])
        dc = val - centre
        ds2 = offs[j, 0] * offs[j, 0] + offs[j, 1] * offs[j, 1]
        wt = math.exp(-dc * dc / (2 * sigma_color * sigma_color) - ds2 / (2 * sigma_spatial * sigma_spatial))
        wts[j] = wt
        rvals[j] = val
        total += wt
    mean = 0.0
    sq = 0.0
    for j in range(offs.shape[0]):
        wts[j] /= total
        mean += wts[j] * rvals[j]
        sq += wts[j] * rvals[j] * rvals[j]
    return mean, sq - mean * mean


@nb.njit(cache=True, inline="always")
def _random_normal(u1, u2, rx, ry, rz):
    """A unit normal from two uniforms, turned to face the viewing ray (rx, ry, rz)."""
    z = 1.0 - 2.0 * u1
    rad = math.sqrt(max(1.0 - z * z, 0.0))
    phi = 2.0 * math.pi * u2
    nx, ny, nz = rad * math.cos(phi), rad * math.sin(phi), z
    if nx * rx + ny * ry + nz * rz > 0:
        return -nx, -ny, -nz
    return nx, ny, nz


@threaded_kernel
def patch_match_sweeps(ref, active, srcs, src_hw, kref, kinv, hs, rs, ts, kinv_s, src_depths, geom, depth, normal,
                       cost, neighbours, offs, fparams, iparams):
    """Run ``iparams[0]`` red–black iterations in place on depth (H, W) float32, normal (H, W, 3) float32 and
    cost (H, W) float32 of the active pixels (H, W) bool.

    fparams: sigma_color, sigma_spatial, depth_min, depth_max, perturbation, geom_weight, geom_max, min_cos.
    iparams: iterations, best_k, seed, initialise (1: draw random hypotheses first, keeping depths > 0 as seeds).
    """
    h, w = ref.shape
    sigma_color, sigma_spatial = fparams[0], fparams[1]
    dmin, dmax, perturbation = fparams[2], fparams[3], fparams[4]
    geom_weight, geom_max, min_cos = fparams[5], fparams[6], fparams[7]
    iterations, best_k, seed, initialise = iparams[0], iparams[1], iparams[2], iparams[3]
    num_src = srcs.shape[0]
    m = offs.shape[0]
    inv_lo, inv_hi = 1.0 / dmax, 1.0 / dmin
    if initialise:
        for yp in nb.prange(h):
            y = np.int64(yp)  # prange may type its index unsigned: one signature for the helpers
            wts = np.empty(m)
            rvals = np.empty(m)
            photo = np.empty(num_src)
            fb = np.empty(num_src)
            scratch = np.empty(num_src)
            for x in range(w):
                if not active[y, x]:
                    continue
                rx = kinv[0, 0] * x + kinv[0, 1] * y + kinv[0, 2]
                ry = kinv[1, 0] * x + kinv[1, 1] * y + kinv[1, 2]
                rz = kinv[2, 0] * x + kinv[2, 1] * y + kinv[2, 2]
                pix = y * w + x
                if depth[y, x] <= 0:
                    depth[y, x] = 1.0 / (inv_lo + (inv_hi - inv_lo) * _hash01(pix, 1, seed))
                    n0, n1, n2 = _random_normal(_hash01(pix, 2, seed), _hash01(pix, 3, seed), rx, ry, rz)
                    if -(n0 * rx + n1 * ry + n2 * rz) / math.sqrt(rx * rx + ry * ry + rz * rz) < min_cos:
                        nr = math.sqrt(rx * rx + ry * ry + rz * rz)
                        n0, n1, n2 = -rx / nr, -ry / nr, -rz / nr
                    normal[y, x, 0], normal[y, x, 1], normal[y, x, 2] = n0, n1, n2
                mr, vr = _window(ref, x, y, offs, sigma_color, sigma_spatial, wts, rvals)
                _source_costs(x, y, float(depth[y, x]), float(normal[y, x, 0]), float(normal[y, x, 1]),
                              float(normal[y, x, 2]), offs, wts, rvals, mr, vr, kinv, srcs, src_hw, hs, rs, ts, kinv_s,
                              geom, src_depths, kref, photo, fb)
                cost[y, x] = _combined(photo, fb, geom, geom_weight, geom_max, best_k, scratch)
    for it in range(iterations):
        scale = perturbation * 0.5 ** it
        for colour in range(2):
            for yp in nb.prange(h):
                y = np.int64(yp)
                wts = np.empty(m)
                rvals = np.empty(m)
                photo = np.empty(num_src)
                fb = np.empty(num_src)
                scratch = np.empty(num_src)
                for x in range((y + colour) % 2, w, 2):
                    if not active[y, x]:
                        continue
                    rx = kinv[0, 0] * x + kinv[0, 1] * y + kinv[0, 2]
                    ry = kinv[1, 0] * x + kinv[1, 1] * y + kinv[1, 2]
                    rz = kinv[2, 0] * x + kinv[2, 1] * y + kinv[2, 2]
                    nr = math.sqrt(rx * rx + ry * ry + rz * rz)
                    mr, vr = _window(ref, x, y, offs, sigma_color, sigma_spatial, wts, rvals)
                    best_d = float(depth[y, x])
                    b0, b1, b2 = float(normal[y, x, 0]), float(normal[y, x, 1]), float(normal[y, x, 2])
                    best_c = float(cost[y, x])
                    # Propagation: the hypotheses of neighbours of the other colour (fixed during this half sweep).
                    for q in range(neighbours.shape[0]):
                        nx_ = x + neighbours[q, 0]
                        ny_ = y + neighbours[q, 1]
                        if nx_ < 0 or ny_ < 0 or nx_ >= w or ny_ >= h or not active[ny_, nx_]:
                            continue
                        d = float(depth[ny_, nx_])
                        if d <= 0:
                            continue
                        n0 = float(normal[ny_, nx_, 0])
                        n1 = float(normal[ny_, nx_, 1])
                        n2 = float(normal[ny_, nx_, 2])
                        if -(n0 * rx + n1 * ry + n2 * rz) / nr < min_cos:
                            continue
                        # The neighbour's plane, intersected with this pixel's ray, gives the depth here.
                        qx = (kinv[0, 0] * nx_ + kinv[0, 1] * ny_ + kinv[0, 2]) * d / (
                            kinv[2, 0] * nx_ + kinv[2, 1] * ny_ + kinv[2, 2])
                        qy = (kinv[1, 0] * nx_ + kinv[1, 1] * ny_ + kinv[1, 2]) * d / (
                            kinv[2, 0] * nx_ + kinv[2, 1] * ny_ + kinv[2, 2])
                        den = n0 * rx + n1 * ry + n2 * rz
                        if den > -1e-12:
                            continue
                        d = (n0 * qx + n1 * qy + n2 * d) / den * rz
                        if d < dmin or d > dmax:
                            continue
                        _source_costs(x, y, d, n0, n1, n2, offs, wts, rvals, mr, vr, kinv, srcs, src_hw, hs, rs, ts,
                                      kinv_s, geom, src_depths, kref, photo, fb)
                        c = _combined(photo, fb, geom, geom_weight, geom_max, best_k, scratch)
                        if c < best_c:
                            best_c, best_d, b0, b1, b2 = c, d, n0, n1, n2
                    # Refinement: a fresh random hypothesis, then perturbations of the best, shrinking each iteration.
                    pix = y * w + x
                    base = (it * 2 + colour) * 16
                    for trial in range(4):
                        u0 = _hash01(pix, base + 4 * trial, seed)
                        u1 = _hash01(pix, base + 4 * trial + 1, seed)
                        u2 = _hash01(pix, base + 4 * trial + 2, seed)
                        if trial == 0:
                            d = 1.0 / (inv_lo + (inv_hi - inv_lo) * u0)
                            n0, n1, n2 = _random_normal(u1, u2, rx, ry, rz)
                        else:
                            d = best_d
                            if trial != 2:
                                d = best_d * (1.0 + scale * (2.0 * u0 - 1.0))
                            n0, n1, n2 = b0, b1, b2
                            if trial != 3:
                                p0, p1, p2 = _random_normal(u1, u2, rx, ry, rz)
                                n0, n1, n2 = b0 + scale * p0, b1 + scale * p1, b2 + scale * p2
                                nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                                n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
                        if d < dmin or d > dmax or -(n0 * rx + n1 * ry + n2 * rz) / nr < min_cos:
                            continue
                        _source_costs(x, y, d, n0, n1, n2, offs, wts, rvals, mr, vr, kinv, srcs, src_hw, hs, rs, ts,
                                      kinv_s, geom, src_depths, kref, photo, fb)
                        c = _combined(photo, fb, geom, geom_weight, geom_max, best_k, scratch)
                        if c < best_c:
                            best_c, best_d, b0, b1, b2 = c, d, n0, n1, n2
                    depth[y, x] = best_d
                    normal[y, x, 0], normal[y, x, 1], normal[y, x, 2] = b0, b1, b2
                    cost[y, x] = best_c


@threaded_kernel
def consistent_sources(ref, active, srcs, src_hw, kref, kinv, hs, rs, ts, kinv_s, src_depths, geom, depth, normal,
                       offs, centres, fparams, counts):
    """Per active pixel, the number of sources (counts (H, W) int32, filled) that agree with its hypothesis: a
    photometric cost at most fparams[2], a triangulation angle of at least acos(fparams[3]) and, when ``geom``, a
    forward–backward error of at most fparams[4] px. fparams[0:2]: sigma_color, sigma_spatial; centres (S, 3):
    the source centres in the reference frame."""
    h, w = ref.shape
    num_src = srcs.shape[0]
    m = offs.shape[0]
    max_cost, max_cos, max_fb = fparams[2], fparams[3], fparams[4]
    for yp in nb.prange(h):
        y = np.int64(yp)
        wts = np.empty(m)
        rvals = np.empty(m)
        photo = np.empty(num_src)
        fb = np.empty(num_src)
        for x in range(w):
            counts[y, x] = 0
            d = float(depth[y, x])
            if not active[y, x] or d <= 0:
                continue
            mr, vr = _window(ref, x, y, offs, fparams[0], fparams[1], wts, rvals)
            _source_costs(x, y, d, float(normal[y, x, 0]), float(normal[y, x, 1]), float(normal[y, x, 2]), offs, wts,
                          rvals, mr, vr, kinv, srcs, src_hw, hs, rs, ts, kinv_s, geom, src_depths, kref, photo, fb)
            rx = (kinv[0, 0] * x + kinv[0, 1] * y + kinv[0, 2]) * d / (kinv[2, 0] * x + kinv[2, 1] * y + kinv[2, 2])
            ry = (kinv[1, 0] * x + kinv[1, 1] * y + kinv[1, 2]) * d / (kinv[2, 0] * x + kinv[2, 1] * y + kinv[2, 2])
            rz = d
            nr = math.sqrt(rx * rx + ry * ry + rz * rz)
            n = 0
            for s in range(num_src):
                if photo[s] > max_cost or (geom and not fb[s] <= max_fb):
                    continue
                ax, ay, az = rx - centres[s, 0], ry - centres[s, 1], rz - centres[s, 2]
                cos = (ax * rx + ay * ry + az * rz) / (nr * math.sqrt(ax * ax + ay * ay + az * az))
                if cos <= max_cos:
                    n += 1
            counts[y, x] = n
