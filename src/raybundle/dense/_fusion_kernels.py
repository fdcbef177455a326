"""Numba kernel of depth-map fusion: one reference image's pixels, each merged with the consistent pixels of the
other images (serial: every merge marks pixels as used, which the next pixels must see)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def fuse_reference(ref, depths, normals, colours, ks, kinvs, rs, ts, sizes, used, fparams, min_num_pixels, points,
                   point_normals, point_colours, visible):
    """Fuse the unused pixels of image ``ref``; returns the number of points written.

    depths (N, H, W) float32 (0: none), normals (N, H, W, 3) float32 camera frame, colours (N, H, W, 3) uint8;
    ks, kinvs, rs (N, 3, 3), ts (N, 3) cam_from_world; sizes (N, 2) (height, width); used (N, H, W) bool, updated.
    fparams: max relative depth error, max reprojection error (px), min cosine between normals.
    Outputs (up to H·W rows): points, point_normals (·, 3) float64, point_colours (·, 3) float64, visible
    (·, N) bool.
    """
    num = depths.shape[0]
    h, w = sizes[ref, 0], sizes[ref, 1]
    max_depth_err, max_reproj, min_cos = fparams[0], fparams[1], fparams[2]
    kr, kir, rr, tr = ks[ref], kinvs[ref], rs[ref], ts[ref]
    count = 0
    # The pixel each other image contributes to the current cluster (−1: none); marked used only if it is kept.
    member_u = np.full(num, -1, dtype=np.int64)
    member_v = np.full(num, -1, dtype=np.int64)
    for y in range(h):
        for x in range(w):
            d = depths[ref, y, x]
            if d <= 0 or used[ref, y, x]:
                continue
            used[ref, y, x] = True
            # The pixel's point and normal in the world: Rᵀ(X_cam − t).
            cx = d * (kir[0, 0] * x + kir[0, 1] * y + kir[0, 2])
            cy = d * (kir[1, 0] * x + kir[1, 1] * y + kir[1, 2])
            cz = d
            wx = rr[0, 0] * (cx - tr[0]) + rr[1, 0] * (cy - tr[1]) + rr[2, 0] * (cz - tr[2])
            wy = rr[0, 1] * (cx - tr[0]) + rr[1, 1] * (cy - tr[1]) + rr[2, 1] * (cz - tr[2])
            wz = rr[0, 2] * (cx - tr[0]) + rr[1, 2] * (cy - tr[1]) + rr[2, 2] * (cz - tr[2])
            n0, n1, n2 = normals[ref, y, x, 0], normals[ref, y, x, 1], normals[ref, y, x, 2]
            nx = rr[0, 0] * n0 + rr[1, 0] * n1 + rr[2, 0] * n2
            ny = rr[0, 1] * n0 + rr[1, 1] * n1 + rr[2, 1] * n2
            nz = rr[0, 2] * n0 + rr[1, 2] * n1 + rr[2, 2] * n2
            sx, sy, sz = wx, wy, wz
            snx, sny, snz = nx, ny, nz
            c0 = float(colours[ref, y, x, 0])
            c1 = float(colours[ref, y, x, 1])
            c2 = float(colours[ref, y, x, 2])
            for j in range(num):
                member_u[j] = -1
            n_pix = 1
            for j in range(num):
                if j == ref:
                    continue
                r, t, k = rs[j], ts[j], ks[j]
                px = r[0, 0] * wx + r[0, 1] * wy + r[0, 2] * wz + t[0]
                py = r[1, 0] * wx + r[1, 1] * wy + r[1, 2] * wz + t[1]
                pz = r[2, 0] * wx + r[2, 1] * wy + r[2, 2] * wz + t[2]
                if pz <= 0:
                    continue
                u = (k[0, 0] * px + k[0, 1] * py + k[0, 2] * pz) / pz
                v = (k[1, 0] * px + k[1, 1] * py + k[1, 2] * pz) / pz
                iu = math.floor(u + 0.5)
                iv = math.floor(v + 0.5)
                if iu < 0 or iv < 0 or iu >= sizes[j, 1] or iv >= sizes[j, 0] or used[j, iv, iu]:
                    continue
                dj = depths[j, iv, iu]
                if dj <= 0 or abs(dj - pz) > max_depth_err * pz:
                    continue
                # That pixel's own point, back into the reference image.
                ki = kinvs[j]
                qx = dj * (ki[0, 0] * iu + ki[0, 1] * iv + ki[0, 2])
                qy = dj * (ki[1, 0] * iu + ki[1, 1] * iv + ki[1, 2])
                qz = dj
                ox = r[0, 0] * (qx - t[0]) + r[1, 0] * (qy - t[1]) + r[2, 0] * (qz - t[2])
                oy = r[0, 1] * (qx - t[0]) + r[1, 1] * (qy - t[1]) + r[2, 1] * (qz - t[2])
                oz = r[0, 2] * (qx - t[0]) + r[1, 2] * (qy - t[1]) + r[2, 2] * (qz - t[2])
                ex = rr[0, 0] * ox + rr[0, 1] * oy + rr[0, 2] * oz + tr[0]
                ey = rr[1, 0] * ox + rr[1, 1] * oy + rr[1, 2] * oz + tr[1]
                ez = rr[2, 0] * ox + rr[2, 1] * oy + rr[2, 2] * oz + tr[2]
                if ez <= 0:
                    continue
                du = (kr[0, 0] * ex + kr[0, 1] * ey + kr[0, 2] * ez) / ez - x
                dv = (kr[1, 0] * ex + kr[1, 1] * ey + kr[1, 2] * ez) / ez - y
                if du * du + dv * dv > max_reproj * max_reproj:
                    continue
                m0, m1, m2 = normals[j, iv, iu, 0], normals[j, iv, iu, 1], normals[j, iv, iu, 2]
                mx = r[0, 0] * m0 + r[1, 0] * m1 + r[2, 0] * m2
                my = r[0, 1] * m0 + r[1, 1] * m1 + r[2, 1] * m2
                mz = r[0, 2] * m0 + r[1, 2] * m1 + r[2, 2] * m2
                if mx * nx + my * ny + mz * nz < min_cos:
                    continue
                member_u[j] = iu
                member_v[j] = iv
                n_pix += 1
                sx += ox
                sy += oy
                sz += oz
                snx += mx
                sny += my
                snz += mz
                c0 += colours[j, iv, iu, 0]
                c1 += colours[j, iv, iu, 1]
                c2 += colours[j, iv, iu, 2]
            if n_pix < min_num_pixels:
                continue
            for j in range(num):
                visible[count, j] = member_u[j] >= 0
                if member_u[j] >= 0:
                    used[j, member_v[j], member_u[j]] = True
            visible[count, ref] = True
            points[count, 0], points[count, 1], points[count, 2] = sx / n_pix, sy / n_pix, sz / n_pix
            nn = math.sqrt(snx * snx + sny * sny + snz * snz)
            point_normals[count, 0], point_normals[count, 1], point_normals[count, 2] = snx / nn, sny / nn, snz / nn
            point_colours[count, 0] = c0 / n_pix
            point_colours[count, 1] = c1 / n_pix
            point_colours[count, 2] = c2 / n_pix
            count += 1
    return count
