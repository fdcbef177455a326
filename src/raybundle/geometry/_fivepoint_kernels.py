"""numba kernels of the 5-point essential matrix: the 10 cubic constraints (Stewénius, Engels & Nistér 2006),
eliminated in Nistér's order down to a degree-10 polynomial whose real roots a Sturm chain finds (Nistér 2004), and
``_batch`` / ``_samples`` variants that solve many RANSAC samples per call (see
``raybundle.robust.ransac.BatchEstimator``).

The polynomial and its Sturm chain replaced the eigenvectors of the 10 × 10 action matrix (Hessenberg reduction,
QR iteration and a null vector per real eigenvalue): the same solutions (to 1e-8 in 99.7 % of random minimal
problems, the rest near double roots), at 7.6 µs a RANSAC sample instead of 21 µs, which was three quarters of a
hopeless pair's verification.

Inputs are validated by the Python wrappers in ``essential.py``; the kernels report degenerate configurations by
status code.
"""

import math

import numba as nb
import numpy as np

from raybundle.geometry._dlt_kernels import epipolar_design
from raybundle.geometry._linalg_kernels import (
    householder_qr,
    right_singular_vectors,
    solve_in_place,
    sturm_real_roots,
    transpose,
)
from raybundle.geometry._point_set_kernels import collinear, gather_rows

# Status codes returned by essential_5point.
OK = 0
RANK_DEFICIENT = 1  # the design matrix has rank < 5
SINGULAR_TEMPLATE = 2  # the 10 × 10 elimination block is singular

# A null vector (x, y, 1)·w whose last entry is below this fraction of its norm is a solution at infinity.
_INFINITY_TOL = 1e-12


@nb.njit(cache=True)
def _constraint_matrix(L, ll, lq):
    """Coefficients (10, 20) of det E and 2·E·Eᵀ·E − tr(E·Eᵀ)·E for E = Σ_a L[:, :, a]·(x, y, z, 1)_a.

    ll[a, b]: the quadratic monomial of linear monomials a·b; lq[a, q]: the cubic monomial of linear a times
    quadratic q (the orders of ``essential._QUOTIENT_BASIS`` and ``essential._ALL_CUBIC``).
    """
    EEt = np.zeros((3, 3, 10))
    for i in range(3):
        for k in range(i, 3):
            for j in range(3):
                for a in range(4):
                    la = L[i, j, a]
                    for b in range(4):
                        EEt[i, k, ll[a, b]] += la * L[k, j, b]
            if k != i:
                for q in range(10):
                    EEt[k, i, q] = EEt[i, k, q]
    trace = np.empty(10)
    for q in range(10):
        trace[q] = EEt[0, 0, q] + EEt[1, 1, q] + EEt[2, 2, q]
    M = np.zeros((10, 20))
    for i in range(3):
        for col in range(3):
            row = 1 + 3 * i + col
            for a in range(4):
                for q in range(10):
                    acc = -trace[q] * L[i, col, a]
                    for k in range(3):
                        acc += 2.0 * EEt[i, k, q] * L[k, col, a]
                    M[row, lq[a, q]] += acc
    P = np.zeros((3, 3, 10))  # products E1j·E2k
    for j in range(3):
        for k in range(3):
            for a in range(4):
                for b in range(4):
                    P[j, k, ll[a, b]] += L[1, j, a] * L[2, k, b]
    for q in range(10):
        c0 = P[1, 2, q] - P[2, 1, q]
        c1 = P[2, 0, q] - P[0, 2, q]
        c2 = P[0, 1, q] - P[1, 0, q]
        for a in range(4):
            M[0, lq[a, q]] += L[0, 0, a] * c0 + L[0, 1, a] * c1 + L[0, 2, a] * c2
    return M


@nb.njit(cache=True)
def _poly_mul(a, da, b, db, out):
    """out[: da + db + 1] = a · b for coefficient arrays in ascending powers of degrees da, db."""
    for i in range(da + db + 1):
        out[i] = 0.0
    for i in range(da + 1):
        for j in range(db + 1):
            out[i + j] += a[i] * b[j]


@nb.njit(cache=True)
def essential_5point(y1, y2, rank_tol, ll, lq, order, out, exact_rank):
    """The 5-point solver on validated normalised coordinates y1, y2 (N ≥ 5, 2).

    The design matrix has rank < 5 when σ5 ≤ rank_tol·σ1 (exact_rank), or, for RANSAC's samples, when the
    smallest diagonal entry of its QR factor is (a weaker test, at a third of the cost). ll, lq: monomial
    product tables of ``_constraint_matrix``; order (20,): the columns of its cubics in Nistér's order (x³, y³,
    x²y, xy², x²z, x², y²z, y², xyz, xy | xz², xz, x, yz², yz, y, z³, z², z, 1). Gauss–Jordan elimination of the
    first ten leaves rows e … j, whose differences ⟨e⟩ − z⟨f⟩, ⟨g⟩ − z⟨h⟩, ⟨i⟩ − z⟨j⟩ are linear in x and y
    with coefficients in z (Nistér 2004, §3.2): their 3 × 3 determinant is a degree-10 polynomial in z, whose
    real roots (a Sturm chain) are the solutions, and x, y follow from the null vector of that matrix at each
    root. Writes each real solution E, scaled to ‖E‖_F = √2 with its largest-magnitude entry positive, to out
    (≥ 10, 3, 3). Returns (status, the rank test's ratio, number of solutions).
    """
    A = epipolar_design(y1, y2)
    if exact_rank:
        s, V = right_singular_vectors(A)
        ratio = s[4] / s[0]
    else:
        # Aᵀ = Q·R: the last 4 columns of Q are the null space that ``right_singular_vectors`` returns too; the
        # diagonal of R bounds σ5/σ1 from above (σ5 ≤ |R_kk| ≤ σ1), which rejects every exactly degenerate sample
        # at a third of the cost of the singular values.
        V, R = householder_qr(transpose(A))
        low, high = np.inf, 0.0
        for k in range(5):
            low = min(low, abs(R[k, k]))
            high = max(high, abs(R[k, k]))
        ratio = low / high if high > 0.0 else 0.0
    if not ratio > rank_tol:
        return RANK_DEFICIENT, ratio, 0
    L = np.empty((3, 3, 4))  # E = x·X + y·Y + z·Z + W from the null space of the design matrix
    for a in range(4):
        for i in range(3):
            for j in range(3):
                L[i, j, a] = V[3 * i + j, 5 + a]
    M = _constraint_matrix(L, ll, lq)
    # Loops rather than slices and np.all / np.max: they compile several times faster in numba.
    lead = np.empty((10, 10))
    B = np.empty((10, 10))
    for i in range(10):
        for j in range(10):
            lead[i, j] = M[i, order[j]]
            B[i, j] = M[i, order[10 + j]]
    if not solve_in_place(lead, B):
        return SINGULAR_TEMPLATE, ratio, 0
    for i in range(10):
        for j in range(10):
            if not math.isfinite(B[i, j]):
                return SINGULAR_TEMPLATE, ratio, 0
    # Row r of B: monomial r + Σ_c B[r, c]·tail_c = 0. P[row, (x, y, 1), power of z], ascending.
    P = np.zeros((3, 3, 5))
    for r in range(3):
        e = B[4 + 2 * r]
        f = B[5 + 2 * r]
        P[r, 0, 0], P[r, 0, 1], P[r, 0, 2], P[r, 0, 3] = e[2], e[1] - f[2], e[0] - f[1], -f[0]
        P[r, 1, 0], P[r, 1, 1], P[r, 1, 2], P[r, 1, 3] = e[5], e[4] - f[5], e[3] - f[4], -f[3]
        P[r, 2, 0], P[r, 2, 1], P[r, 2, 2], P[r, 2, 3], P[r, 2, 4] = e[9], e[8] - f[9], e[7] - f[8], e[6] - f[7], -f[6]
    deg = (3, 3, 4)
    minor = np.empty(8)
    term = np.empty(11)
    det = np.zeros(11)
    for c in range(3):  # cofactor expansion along the first row
        c1, c2 = (1, 2) if c == 0 else ((0, 2) if c == 1 else (0, 1))
        _poly_mul(P[1, c1], deg[c1], P[2, c2], deg[c2], minor)
        prod = np.empty(8)
        _poly_mul(P[1, c2], deg[c2], P[2, c1], deg[c1], prod)
        dm = deg[c1] + deg[c2]
        for i in range(dm + 1):
            minor[i] -= prod[i]
        _poly_mul(P[0, c], deg[c], minor, dm, term)
        sign = 1.0 if c != 1 else -1.0
        for i in range(deg[c] + dm + 1):
            det[i] += sign * term[i]
    highest_first = np.empty(11)
    for i in range(11):
        highest_first[i] = det[10 - i]
    roots = np.empty(10)
    count = 0
    Bz = np.empty((3, 3))
    for k in range(sturm_real_roots(highest_first, roots)):
        z = roots[k]
        for r in range(3):
            for c in range(3):
                value = 0.0
                for i in range(deg[c], -1, -1):
                    value = value * z + P[r, c, i]
                Bz[r, c] = value
        # The null vector of the rank-2 matrix: the largest cross product of two of its rows.
        best = -1.0
        v0 = v1 = v2 = 0.0
        for r1, r2 in ((0, 1), (0, 2), (1, 2)):
            c0 = Bz[r1, 1] * Bz[r2, 2] - Bz[r1, 2] * Bz[r2, 1]
            c1 = Bz[r1, 2] * Bz[r2, 0] - Bz[r1, 0] * Bz[r2, 2]
            c2 = Bz[r1, 0] * Bz[r2, 1] - Bz[r1, 1] * Bz[r2, 0]
            size = c0 * c0 + c1 * c1 + c2 * c2
            if size > best:
                best, v0, v1, v2 = size, c0, c1, c2
        if not (best > 0.0 and abs(v2) > _INFINITY_TOL * math.sqrt(best)):
            continue  # a solution at infinity
        xyz1 = (v0 / v2, v1 / v2, z, 1.0)
        E = out[count]
        norm = 0.0
        big = 0.0
        for i in range(3):
            for j in range(3):
                val = 0.0
                for a in range(4):
                    val += L[i, j, a] * xyz1[a]
                E[i, j] = val
                norm += val * val
                if abs(val) > abs(big):
                    big = val
        if not (norm > 0.0 and math.isfinite(norm)):
            continue
        scale = math.sqrt(2.0 / norm) if big > 0.0 else -math.sqrt(2.0 / norm)
        for i in range(3):
            for j in range(3):
                E[i, j] *= scale
        count += 1
    return OK, ratio, count


@nb.njit(cache=True)
def essential_5point_batch(y1, y2, rank_tol, ll, lq, order, out, counts):
    """``essential_5point`` on each sample s of y1, y2 (S, N, 2) into out[s] (10, 3, 3) and counts[s] (0 when the
    sample is degenerate)."""
    for s in range(y1.shape[0]):
        _, _, counts[s] = essential_5point(y1[s], y2[s], rank_tol, ll, lq, order, out[s], True)


@nb.njit(cache=True)
def essential_5point_samples(y1, y2, samples, collinear_tol, rank_tol, ll, lq, order, out, counts):
    """``essential_5point`` on each minimal sample s of indices samples (S, 5) into y1, y2 (N, 2): out[s]
    (10, 3, 3) and counts[s]; 0 when the sample is degenerate, including points on one line in either image
    (``collinear`` with collinear_tol), which the solver would not reject itself."""
    a = np.empty((5, 2))
    b = np.empty((5, 2))
    for s in range(samples.shape[0]):
        gather_rows(y1, y2, samples[s], a, b)
        if collinear(a, collinear_tol) or collinear(b, collinear_tol):
            counts[s] = 0
        else:
            _, _, counts[s] = essential_5point(a, b, rank_tol, ll, lq, order, out[s], False)

