"""numba kernel: the general projection (COLMAP's OPENCV model) of a camera-frame point, with Jacobians."""

import numba as nb
import numpy as np


@nb.njit(cache=True, fastmath=False, inline="always")
def _distort(g, x, y):
    """Radial and tangential distortion of normalised (x, y) with general parameters g (8,): (r², d, xd, yd)."""
    k1, k2, p1, p2 = g[4], g[5], g[6], g[7]
    r2 = x * x + y * y
    d = 1.0 + r2 * (k1 + k2 * r2)
    xd = x * d + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * d + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return r2, d, xd, yd


@nb.njit(cache=True, fastmath=False, inline="always")
def project_uv(g, pc, uv):
    """``project_general`` without the Jacobians: uv (2,) of pc (3,); False when z == 0."""
    z = pc[2]
    if z == 0.0:
        return False
    _, _, xd, yd = _distort(g, pc[0] / z, pc[1] / z)
    uv[0] = g[0] * xd + g[2]
    uv[1] = g[1] * yd + g[3]
    return True


@nb.njit(cache=True, fastmath=False, inline="always")
def project_general(g, pc, uv, j_pc, j_g):
    """Project pc (3,) with general parameters g (8,) = fx, fy, cx, cy, k1, k2, p1, p2.

    Writes uv (2,), j_pc (2, 3) = d uv / d pc and j_g (2, 8) = d uv / d g. Returns False when the point
    lies on the camera plane (z == 0), where the projection is undefined.
    """
    z = pc[2]
    if z == 0.0:
        return False
    iz = 1.0 / z
    x = pc[0] * iz
    y = pc[1] * iz
    fx, fy, k1, k2, p1, p2 = g[0], g[1], g[4], g[5], g[6], g[7]
    r2, d, xd, yd = _distort(g, x, y)
    uv[0] = fx * xd + g[2]
    uv[1] = fy * yd + g[3]
    # d distortion / d (x, y)
    dd_dr2 = k1 + 2.0 * k2 * r2
    dxd_dx = d + 2.0 * x * x * dd_dr2 + 2.0 * p1 * y + 6.0 * p2 * x
    dxd_dy = 2.0 * x * y * dd_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    dyd_dx = 2.0 * x * y * dd_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    dyd_dy = d + 2.0 * y * y * dd_dr2 + 6.0 * p1 * y + 2.0 * p2 * x
    # d (x, y) / d pc = [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    a00 = fx * dxd_dx
    a01 = fx * dxd_dy
    a10 = fy * dyd_dx
    a11 = fy * dyd_dy
    j_pc[0, 0] = a00 * iz
    j_pc[0, 1] = a01 * iz
    j_pc[0, 2] = -(a00 * x + a01 * y) * iz
    j_pc[1, 0] = a10 * iz
    j_pc[1, 1] = a11 * iz
    j_pc[1, 2] = -(a10 * x + a11 * y) * iz
    j_g[0, 0] = xd
    j_g[0, 1] = 0.0
    j_g[0, 2] = 1.0
    j_g[0, 3] = 0.0
    j_g[0, 4] = fx * x * r2
    j_g[0, 5] = fx * x * r2 * r2
    j_g[0, 6] = fx * 2.0 * x * y
    j_g[0, 7] = fx * (r2 + 2.0 * x * x)
    j_g[1, 0] = 0.0
    j_g[1, 1] = yd
    j_g[1, 2] = 0.0
    j_g[1, 3] = 1.0
    j_g[1, 4] = fy * y * r2
    j_g[1, 5] = fy * y * r2 * r2
    j_g[1, 6] = fy * (r2 + 2.0 * y * y)
    j_g[1, 7] = fy * 2.0 * x * y
    return True


@nb.njit(cache=True)
def project_points(g, expand, points_cam, uv, j_pc, j_params):
    """Project N camera-frame points (N, 3) with one camera; fill uv (N, 2), j_pc (N, 2, 3), j_params (N, 2, K)."""
    j_g = np.empty((2, 8))
    for n in range(points_cam.shape[0]):
        ok = project_general(g, points_cam[n], uv[n], j_pc[n], j_g)
        if not ok:
            uv[n, :] = np.nan
            j_pc[n, :, :] = np.nan
            j_g[:, :] = np.nan
        for r in range(2):
            for k in range(expand.shape[1]):
                s = 0.0
                for q in range(8):
                    s += j_g[r, q] * expand[q, k]
                j_params[n, r, k] = s


# Serial: its callers (unprojection, reprojection errors of a model) pass at most a few thousand points, where
# numba's parallel start-up costs more than it saves, and a parallel kernel compiles several times slower.
@nb.njit(cache=True)
def project_batch(general, points_cam, uv, j_xy):
    """Project N points (N, 3), each with its own general parameters (N, 8); fill uv (N, 2) and j_xy (N, 2, 2).

    j_xy is d uv / d (x, y) at z = 1 (the normalised-coordinate Jacobian that unprojection needs).
    """
    j_pc = np.empty((2, 3))
    j_g = np.empty((2, 8))
    for n in range(points_cam.shape[0]):
        if not project_general(general[n], points_cam[n], uv[n], j_pc, j_g):
            uv[n, :] = np.nan
            j_xy[n, :, :] = np.nan
            continue
        z = points_cam[n, 2]
        for r in range(2):
            j_xy[n, r, 0] = j_pc[r, 0] * z
            j_xy[n, r, 1] = j_pc[r, 1] * z
