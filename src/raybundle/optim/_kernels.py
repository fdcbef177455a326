"""numba kernels: reprojection residuals and their Jacobians, robustified by Triggs' correction.

Pose Jacobians are taken w.r.t. the left perturbation R ← exp([δθ]×)·R, t ← t + δt, so
∂(R·X + t)/∂δθ = −[R·X]×. Camera-side columns of an observation are laid out as
[δθ (3), δt (3), variable intrinsics (KV)].
"""

import math

import numba as nb
import numpy as np

from raybundle._jit import threaded_kernel
from raybundle.camera._kernels import project_general
from raybundle.robust._kernels import loss_rho

# Observations per iteration of the parallel loops; each chunk allocates its scratch arrays once.
CHUNK = 256


@threaded_kernel
def residuals(general, rot, trans, points, obs_img, obs_pt, obs_cam, xy, inv_sigma, loss_id, loss_a, r):
    """Fill r (M, 2) with whitened residuals and return the cost 0.5·Σ ρ(‖r‖²) (NaN if a point has z = 0)."""
    m = obs_img.shape[0]
    cost_terms = np.empty(m)
    for chunk in nb.prange((m + CHUNK - 1) // CHUNK):
        pc = np.empty(3)
        uv = np.empty(2)
        j_pc = np.empty((2, 3))
        j_g = np.empty((2, 8))
        for e in range(chunk * CHUNK, min(m, (chunk + 1) * CHUNK)):
            i = obs_img[e]
            p = obs_pt[e]
            for a in range(3):
                pc[a] = (rot[i, a, 0] * points[p, 0] + rot[i, a, 1] * points[p, 1] + rot[i, a, 2] * points[p, 2]
                         + trans[i, a])
            if not project_general(general[obs_cam[e]], pc, uv, j_pc, j_g):
                cost_terms[e] = np.nan
                r[e, 0] = np.nan
                r[e, 1] = np.nan
                continue
            r0 = (uv[0] - xy[e, 0]) * inv_sigma[e]
            r1 = (uv[1] - xy[e, 1]) * inv_sigma[e]
            r[e, 0] = r0
            r[e, 1] = r1
            rho, _, _ = loss_rho(loss_id, loss_a, r0 * r0 + r1 * r1)
            cost_terms[e] = 0.5 * rho
    # Summed in order, after the loop: the cost does not depend on the thread count.
    cost = 0.0
    for e in range(m):
        cost += cost_terms[e]
    return cost


@threaded_kernel
def jacobians(general, expand_var, rot, trans, points, obs_img, obs_pt, obs_cam, xy, inv_sigma,
              loss_id, loss_a, r, jc, jp):
    """Robustified residuals r (M, 2), camera-side Jacobians jc (M, 2, 6 + KV) and point Jacobians jp (M, 2, 3).

    expand_var (C, 8, KV) maps each camera's variable intrinsics to the general parameters (zero-padded).
    """
    m = obs_img.shape[0]
    kv = expand_var.shape[2]
    for chunk in nb.prange((m + CHUNK - 1) // CHUNK):
        rx = np.empty(3)
        pc = np.empty(3)
        uv = np.empty(2)
        j_pc = np.empty((2, 3))
        j_g = np.empty((2, 8))
        for e in range(chunk * CHUNK, min(m, (chunk + 1) * CHUNK)):
            i = obs_img[e]
            c = obs_cam[e]
            pw = points[obs_pt[e]]
            for a in range(3):
                rx[a] = rot[i, a, 0] * pw[0] + rot[i, a, 1] * pw[1] + rot[i, a, 2] * pw[2]
                pc[a] = rx[a] + trans[i, a]
            if not project_general(general[c], pc, uv, j_pc, j_g):
                r[e, :] = 0.0
                jc[e] = 0.0
                jp[e] = 0.0
                continue
            w = inv_sigma[e]
            r0 = (uv[0] - xy[e, 0]) * w
            r1 = (uv[1] - xy[e, 1]) * w
            for q in range(2):
                a0, a1, a2 = j_pc[q, 0] * w, j_pc[q, 1] * w, j_pc[q, 2] * w
                # d pc / d δθ = -[R X]x, and row · (-[rx]x) = rx × row.
                jc[e, q, 0] = rx[1] * a2 - rx[2] * a1
                jc[e, q, 1] = rx[2] * a0 - rx[0] * a2
                jc[e, q, 2] = rx[0] * a1 - rx[1] * a0
                jc[e, q, 3] = a0
                jc[e, q, 4] = a1
                jc[e, q, 5] = a2
                for k in range(kv):
                    s = 0.0
                    for g in range(8):
                        s += j_g[q, g] * expand_var[c, g, k]
                    jc[e, q, 6 + k] = s * w
                for b in range(3):
                    jp[e, q, b] = a0 * rot[i, 0, b] + a1 * rot[i, 1, b] + a2 * rot[i, 2, b]
            # Triggs' correction, as Ceres's Corrector: full correction where ρ'' > 0, plain IRLS otherwise.
            s2 = r0 * r0 + r1 * r1
            _, rho1, rho2 = loss_rho(loss_id, loss_a, s2)
            if loss_id != 0:
                sqrt_rho1 = math.sqrt(rho1)
                if s2 == 0.0 or rho2 <= 0.0:
                    scale_r = sqrt_rho1
                    alpha_sq = 0.0
                else:
                    alpha = 1.0 - math.sqrt(1.0 + 2.0 * s2 * rho2 / rho1)
                    scale_r = sqrt_rho1 / (1.0 - alpha)
                    alpha_sq = alpha / s2
                ncol = 6 + kv
                for col in range(ncol + 3):
                    if col < ncol:
                        v0, v1 = jc[e, 0, col], jc[e, 1, col]
                    else:
                        v0, v1 = jp[e, 0, col - ncol], jp[e, 1, col - ncol]
                    dot = r0 * v0 + r1 * v1
                    n0 = sqrt_rho1 * (v0 - alpha_sq * r0 * dot)
                    n1 = sqrt_rho1 * (v1 - alpha_sq * r1 * dot)
                    if col < ncol:
                        jc[e, 0, col], jc[e, 1, col] = n0, n1
                    else:
                        jp[e, 0, col - ncol], jp[e, 1, col - ncol] = n0, n1
                r0 *= scale_r
                r1 *= scale_r
            r[e, 0] = r0
            r[e, 1] = r1
