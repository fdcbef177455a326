"""numba kernels for the Schur complement of the point blocks (Triggs et al. 2000, §6.1; Ceres's SchurEliminator).

With V_p = L_p·L_pᵀ the damped 3×3 point block, each observation e of point p stores Y_e = Jc_eᵀ·Jp_e·L_p⁻ᵀ.
The reduced camera matrix is S = U + μD_c − Σ_p Σ_{e,f ∈ p} Y_e·Y_fᵀ and its right-hand side is
−g_c + Σ_e Y_e·z_p with z_p = L_p⁻¹·g_p. Y is kept transposed, (3, NC), so inner loops run over contiguous
camera columns, and in point order (row k of y belongs to observation pt_obs[k]), so a point's rows are adjacent.
S is stored as dense blocks over the upper block pattern (a ≤ b); a thread owns a block row, so no two threads
write the same block.
"""

import math

import numba as nb
import numpy as np

from raybundle._jit import threaded_kernel


@nb.njit(cache=True)
def observation_pairs(obs_blocks, pt_ptr, pt_obs, point_var, num_blocks):
    """Every pair of observations of one point that couples two blocks a ≤ b: together they make S's pattern.

    Returns (key a·num_blocks + b, position of e and of f in pt_obs, side code 2·side_e + side_f). An
    observation paired with itself (e = f) also carries the Jcᵀ·Jc term; constant points pair only so.
    """
    count = 0
    for p in range(pt_ptr.shape[0] - 1):
        n = pt_ptr[p + 1] - pt_ptr[p]
        count += 4 * (n * n if point_var[p] else n)
    key = np.empty(count, dtype=np.int64)
    pos_e = np.empty(count, dtype=np.int32)
    pos_f = np.empty(count, dtype=np.int32)
    side = np.empty(count, dtype=np.int8)
    k = 0
    for p in range(pt_ptr.shape[0] - 1):
        for i in range(pt_ptr[p], pt_ptr[p + 1]):
            e = pt_obs[i]
            for sa in range(2):
                a = obs_blocks[e, sa]
                if a < 0:
                    continue
                for j in range(pt_ptr[p], pt_ptr[p + 1]):
                    if j != i and not point_var[p]:
                        continue
                    f = pt_obs[j]
                    for sb in range(2):
                        b = obs_blocks[f, sb]
                        if b < a:
                            continue
                        key[k] = a * num_blocks + b
                        pos_e[k] = i
                        pos_f[k] = j
                        side[k] = 2 * sa + sb
                        k += 1
    return key[:k], pos_e[:k], pos_f[:k], side[:k]


@threaded_kernel
def diagonals_and_gradients(jc, jp, r, bo_ptr, bo_obs, bo_side, bsize, boff, n, pt_ptr, pt_obs, point_var):
    """diag(Jcᵀ·Jc) (n,) and the gradient Jcᵀ·r (n,) of the reduced camera system, then diag(Jpᵀ·Jp) (P, 3) and
    Jpᵀ·r (P, 3) per point (zero for constant points). One kernel for both: each kernel costs a cache load
    (~10 ms) in a fresh process."""
    diag = np.zeros(n)
    grad = np.zeros(n)
    for a in nb.prange(bsize.shape[0]):
        for idx in range(bo_ptr[a], bo_ptr[a + 1]):
            e = bo_obs[idx]
            c0 = 0 if bo_side[idx] == 0 else 6
            for i in range(bsize[a]):
                diag[boff[a] + i] += jc[e, 0, c0 + i] ** 2 + jc[e, 1, c0 + i] ** 2
                grad[boff[a] + i] += jc[e, 0, c0 + i] * r[e, 0] + jc[e, 1, c0 + i] * r[e, 1]
    point_diag = np.zeros((pt_ptr.shape[0] - 1, 3))
    point_grad = np.zeros((pt_ptr.shape[0] - 1, 3))
    for p in nb.prange(pt_ptr.shape[0] - 1):
        if not point_var[p]:
            continue
        for i in range(pt_ptr[p], pt_ptr[p + 1]):
            e = pt_obs[i]
            for a in range(3):
                point_diag[p, a] += jp[e, 0, a] ** 2 + jp[e, 1, a] ** 2
                point_grad[p, a] += jp[e, 0, a] * r[e, 0] + jp[e, 1, a] * r[e, 1]
    return diag, grad, point_diag, point_grad


@threaded_kernel
def eliminate_and_reduce(jc, jp, r, pt_ptr, pt_obs, point_var, point_damp, q, z, linv, obs_pt, obs_pos, bo_ptr,
                         bo_obs, bo_side, bsize, boff, row_ptr, col, slot, row_order, pair_ptr, pair_e, pair_f,
                         pair_side, self_ptr, self_pos, self_side, data, rhs, gc):
    """Eliminate the points, then build the reduced camera system; False (and S unset) if some damped point block
    is not positive definite.

    First, per point: damped V_p = Σ Jpᵀ·Jp + diag(point_damp_p), its inverse Cholesky factor L⁻¹ (linv (P, 6):
    the lower triangle, rows i00, i10, i11, i20, i21, i22), z_p = L⁻¹·g_p, and q (M, 2, 3) holding
    Q_e = Jp_e·L⁻ᵀ, so that Y_e = Jc_eᵀ·Q_e. Then the reduced camera matrix S (block storage ``data``), its
    right-hand side and the camera gradient: each block S_ab is accumulated in a local array,
    −Y_e·Y_fᵀ = −Jc_eᵀ·(Q_e·Q_fᵀ)·Jc_f over the observation pairs that couple a and b and Jc_eᵀ·Jc_e over the
    observations that touch both, then stored once. Q (6 numbers an observation) rather than Y (3 × NC, 27 for
    BAL cameras) is kept: Y would be most of the solver's memory, and the 2 × 2 product Q_e·Q_fᵀ makes each pair
    cheaper too. Rows are visited in ``row_order``, which interleaves heavy (early) and light (late) block rows
    so that the upper-triangular work splits evenly between threads.
    """
    num_points = pt_ptr.shape[0] - 1
    ok = np.ones(num_points, dtype=np.bool_)
    for p in nb.prange(num_points):
        # V_p's lower triangle and g_p as scalars: no scratch arrays per point.
        v00 = v10 = v11 = v20 = v21 = v22 = 0.0
        g0 = g1 = g2 = 0.0
        for i in range(pt_ptr[p], pt_ptr[p + 1]):
            e = pt_obs[i]
            a0, a1, a2 = jp[e, 0, 0], jp[e, 0, 1], jp[e, 0, 2]
            b0, b1, b2 = jp[e, 1, 0], jp[e, 1, 1], jp[e, 1, 2]
            g0 += a0 * r[e, 0] + b0 * r[e, 1]
            v00 += a0 * a0 + b0 * b0
            g1 += a1 * r[e, 0] + b1 * r[e, 1]
            v10 += a1 * a0 + b1 * b0
            v11 += a1 * a1 + b1 * b1
            g2 += a2 * r[e, 0] + b2 * r[e, 1]
            v20 += a2 * a0 + b2 * b0
            v21 += a2 * a1 + b2 * b1
            v22 += a2 * a2 + b2 * b2
        if not point_var[p]:
            linv[p] = 0.0
            z[p] = 0.0
            for i in range(pt_ptr[p], pt_ptr[p + 1]):
                q[i] = 0.0
            continue
        v00 += point_damp[p, 0]
        v11 += point_damp[p, 1]
        v22 += point_damp[p, 2]
        # 3×3 Cholesky V = L·Lᵀ, then Li = L⁻¹ (lower triangular).
        l00 = v00
        if not l00 > 0.0:
            ok[p] = False
            continue
        l00 = math.sqrt(l00)
        l10 = v10 / l00
        l20 = v20 / l00
        l11 = v11 - l10 * l10
        if not l11 > 0.0:
            ok[p] = False
            continue
        l11 = math.sqrt(l11)
        l21 = (v21 - l20 * l10) / l11
        l22 = v22 - l20 * l20 - l21 * l21
        if not l22 > 0.0:
            ok[p] = False
            continue
        l22 = math.sqrt(l22)
        # L⁻¹, lower triangular: 6 numbers a point.
        i00 = 1.0 / l00
        i11 = 1.0 / l11
        i22 = 1.0 / l22
        i10 = -l10 * i00 / l11
        i21 = -l21 * i11 / l22
        i20 = -(l20 * i00 + l21 * i10) / l22
        linv[p, 0] = i00
        linv[p, 1] = i10
        linv[p, 2] = i11
        linv[p, 3] = i20
        linv[p, 4] = i21
        linv[p, 5] = i22
        z[p, 0] = i00 * g0
        z[p, 1] = i10 * g0 + i11 * g1
        z[p, 2] = i20 * g0 + i21 * g1 + i22 * g2
        for i in range(pt_ptr[p], pt_ptr[p + 1]):
            e = pt_obs[i]
            # Q = Jp·L⁻ᵀ (2, 3); Y_eᵀ = Qᵀ·Jc is formed where it is used.
            for row in range(2):
                j0, j1, j2 = jp[e, row, 0], jp[e, row, 1], jp[e, row, 2]
                q[i, row, 0] = j0 * i00
                q[i, row, 1] = j0 * i10 + j1 * i11
                q[i, row, 2] = j0 * i20 + j1 * i21 + j2 * i22
    for p in range(num_points):
        if not ok[p]:
            return False
    max_size = 0
    for a in range(bsize.shape[0]):
        max_size = max(max_size, bsize[a])
    for ri in nb.prange(row_order.shape[0]):
        a = row_order[ri]
        na = bsize[a]
        oa = boff[a]
        for i in range(na):
            rhs[oa + i] = 0.0
            gc[oa + i] = 0.0
        for idx in range(bo_ptr[a], bo_ptr[a + 1]):
            e = bo_obs[idx]
            ca = 0 if bo_side[idx] == 0 else 6
            p = obs_pt[e]
            pe = obs_pos[e]
            # Y_e·z_p = Jc_eᵀ·(Q_e·z_p)
            w0 = q[pe, 0, 0] * z[p, 0] + q[pe, 0, 1] * z[p, 1] + q[pe, 0, 2] * z[p, 2]
            w1 = q[pe, 1, 0] * z[p, 0] + q[pe, 1, 1] * z[p, 1] + q[pe, 1, 2] * z[p, 2]
            for i in range(na):
                g = jc[e, 0, ca + i] * r[e, 0] + jc[e, 1, ca + i] * r[e, 1]
                gc[oa + i] += g
                rhs[oa + i] += jc[e, 0, ca + i] * w0 + jc[e, 1, ca + i] * w1 - g
        acc = np.empty(na * max_size)
        for k in range(row_ptr[a], row_ptr[a + 1]):
            nbk = bsize[col[k]]
            acc[: na * nbk] = 0.0
            for t in range(pair_ptr[k], pair_ptr[k + 1]):
                pe = pair_e[t]
                pf = pair_f[t]
                e = pt_obs[pe]
                f = pt_obs[pf]
                ca = 0 if pair_side[t] < 2 else 6
                cb = 0 if pair_side[t] % 2 == 0 else 6
                # M = Q_e·Q_fᵀ (2, 2); then −Jc_eᵀ·M·Jc_f, row by row.
                m00 = q[pe, 0, 0] * q[pf, 0, 0] + q[pe, 0, 1] * q[pf, 0, 1] + q[pe, 0, 2] * q[pf, 0, 2]
                m01 = q[pe, 0, 0] * q[pf, 1, 0] + q[pe, 0, 1] * q[pf, 1, 1] + q[pe, 0, 2] * q[pf, 1, 2]
                m10 = q[pe, 1, 0] * q[pf, 0, 0] + q[pe, 1, 1] * q[pf, 0, 1] + q[pe, 1, 2] * q[pf, 0, 2]
                m11 = q[pe, 1, 0] * q[pf, 1, 0] + q[pe, 1, 1] * q[pf, 1, 1] + q[pe, 1, 2] * q[pf, 1, 2]
                for i in range(na):
                    u0 = jc[e, 0, ca + i] * m00 + jc[e, 1, ca + i] * m10
                    u1 = jc[e, 0, ca + i] * m01 + jc[e, 1, ca + i] * m11
                    base = i * nbk
                    for j in range(nbk):
                        acc[base + j] -= u0 * jc[f, 0, cb + j] + u1 * jc[f, 1, cb + j]
            for t in range(self_ptr[k], self_ptr[k + 1]):
                e = pt_obs[self_pos[t]]
                ca = 0 if self_side[t] < 2 else 6
                cb = 0 if self_side[t] % 2 == 0 else 6
                for i in range(na):
                    j0 = jc[e, 0, ca + i]
                    j1 = jc[e, 1, ca + i]
                    base = i * nbk
                    for j in range(nbk):
                        acc[base + j] += j0 * jc[e, 0, cb + j] + j1 * jc[e, 1, cb + j]
            s0 = slot[k]
            for i in range(na * nbk):
                data[s0 + i] = acc[i]
    return True


@threaded_kernel
def back_substitute(dc, q, z, linv, obs_blocks, pt_ptr, pt_obs, point_var, boff, bsize, dp, jc, jp, r, obs_pt):
    """Point steps dp (P, 3) = −L⁻ᵀ·(z_p + Σ_e Y_eᵀ·dc_e) from the camera step dc, with Y_eᵀ·dc_e =
    Q_eᵀ·(Jc_e·dc_e) (q from ``eliminate_and_reduce``); returns 0.5·Σ‖r + J·δ‖², the cost predicted by the linear
    model for the step (dc, dp)."""
    for p in nb.prange(pt_ptr.shape[0] - 1):
        if not point_var[p]:
            dp[p] = 0.0
            continue
        t0, t1, t2 = z[p, 0], z[p, 1], z[p, 2]
        for i in range(pt_ptr[p], pt_ptr[p + 1]):
            e = pt_obs[i]
            v0 = v1 = 0.0
            for s in range(2):
                b = obs_blocks[e, s]
                if b < 0:
                    continue
                c0 = 0 if s == 0 else 6
                for k in range(bsize[b]):
                    d = dc[boff[b] + k]
                    v0 += jc[e, 0, c0 + k] * d
                    v1 += jc[e, 1, c0 + k] * d
            t0 += q[i, 0, 0] * v0 + q[i, 1, 0] * v1
            t1 += q[i, 0, 1] * v0 + q[i, 1, 1] * v1
            t2 += q[i, 0, 2] * v0 + q[i, 1, 2] * v1
        # −L⁻ᵀ·t with L⁻¹'s lower triangle (i00, i10, i11, i20, i21, i22)
        dp[p, 0] = -(linv[p, 0] * t0 + linv[p, 1] * t1 + linv[p, 3] * t2)
        dp[p, 1] = -(linv[p, 2] * t1 + linv[p, 4] * t2)
        dp[p, 2] = -(linv[p, 5] * t2)
    m = r.shape[0]
    terms = np.empty(m)
    for e in nb.prange(m):
        p = obs_pt[e]
        v0 = r[e, 0]
        v1 = r[e, 1]
        for k in range(3):
            v0 += jp[e, 0, k] * dp[p, k]
            v1 += jp[e, 1, k] * dp[p, k]
        for s in range(2):
            b = obs_blocks[e, s]
            if b < 0:
                continue
            c0 = 0 if s == 0 else 6
            for k in range(bsize[b]):
                d = dc[boff[b] + k]
                v0 += jc[e, 0, c0 + k] * d
                v1 += jc[e, 1, c0 + k] * d
        terms[e] = 0.5 * (v0 * v0 + v1 * v1)
    # Summed in order, after the loop: the result does not depend on the thread count.
    cost = 0.0
    for e in range(m):
        cost += terms[e]
    return cost


@nb.njit(cache=True)
def scatter_dense_upper(row_ptr, col, slot, bsize, boff, data, out):
    """Write the block storage into the upper triangle (and diagonal blocks in full) of a dense matrix."""
    for a in range(bsize.shape[0]):
        for k in range(row_ptr[a], row_ptr[a + 1]):
            b = col[k]
            s0 = slot[k]
            nbk = bsize[b]
            for i in range(bsize[a]):
                for j in range(nbk):
                    out[boff[a] + i, boff[b] + j] = data[s0 + i * nbk + j]
