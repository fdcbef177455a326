"""numba kernels of the 5-point essential matrix (Stewénius, Engels & Nistér 2006): the Gröbner-basis
elimination template, the action matrix's real eigenvectors, and ``_batch`` / ``_samples`` variants that solve
many RANSAC samples per call (see ``raybundle.robust.ransac.BatchEstimator``).

Inputs are validated by the Python wrappers in ``essential.py``; the kernels report degenerate configurations by
status code.
"""

import math

import numba as nb
import numpy as np

from raybundle.geometry._dlt_kernels import epipolar_design
from raybundle.geometry._linalg_kernels import (
    hessenberg_eigenvalues,
    hessenberg_in_place,
    null_vector,
    right_singular_vectors,
    solve_in_place,
)
from raybundle.geometry._point_set_kernels import collinear, gather_rows

# Status codes returned by essential_5point.
OK = 0
RANK_DEFICIENT = 1  # the design matrix has rank < 5
SINGULAR_TEMPLATE = 2  # the 10 × 10 elimination block is singular

# An action-matrix eigenvalue whose imaginary part is below this fraction of 1 + |λ| is real.
_REAL_EIG_TOL = 1e-8
# An action-matrix eigenvector whose entry for the monomial 1 is below this fraction of its largest is at infinity.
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
def essential_5point(y1, y2, rank_tol, ll, lq, reduced, unit, out):
    """The 5-point solver on validated normalised coordinates y1, y2 (N ≥ 5, 2).

    The design matrix has rank < 5 when σ5 ≤ rank_tol·σ1. ll, lq: monomial product tables of
    ``_constraint_matrix``; reduced (6, 2): (action row, leading cubic) pairs; unit (4, 2): (action row, basis
    column) pairs. Writes each real solution E, scaled to ‖E‖_F = √2 with its largest-magnitude entry positive,
    to out (≥ 10, 3, 3). Returns (status, σ5/σ1, number of solutions).
    """
    A = epipolar_design(y1, y2)
    s, V = right_singular_vectors(A)
    ratio = s[4] / s[0]
    if not s[4] > rank_tol * s[0]:
        return RANK_DEFICIENT, ratio, 0
    L = np.empty((3, 3, 4))  # E = x·X + y·Y + z·Z + W from the 4 smallest right singular vectors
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
            lead[i, j] = M[i, j]
            B[i, j] = M[i, 10 + j]
    if not solve_in_place(lead, B):
        return SINGULAR_TEMPLATE, ratio, 0
    for i in range(10):
        for j in range(10):
            if not math.isfinite(B[i, j]):
                return SINGULAR_TEMPLATE, ratio, 0
    # Row i of the action matrix expresses x·b_i in the quotient-ring basis b: a basis monomial, or a leading cubic
    # m reduced by its eliminated row, m = −B[m]·b. Then action·b(p) = x(p)·b(p) at each solution p.
    action = np.zeros((10, 10))
    for r in range(reduced.shape[0]):
        for j in range(10):
            action[reduced[r, 0], j] = -B[reduced[r, 1], j]
    for r in range(unit.shape[0]):
        action[unit[r, 0], unit[r, 1]] = 1.0
    H = np.empty((10, 10))
    for i in range(10):
        for j in range(10):
            H[i, j] = action[i, j]
    hessenberg_in_place(H)
    wr = np.empty(10)
    wi = np.empty(10)
    if not hessenberg_eigenvalues(H, wr, wi):
        return OK, ratio, 0
    v = np.empty(10)
    count = 0
    for e in range(10):
        if abs(wi[e]) > _REAL_EIG_TOL * (1.0 + abs(wr[e])):
            continue
        null_vector(action, wr[e], v)
        largest = 0.0
        finite = True
        for i in range(10):
            finite = finite and math.isfinite(v[i])
            largest = max(largest, abs(v[i]))
        if not (finite and abs(v[9]) > _INFINITY_TOL * largest):
            continue  # a solution at infinity
        xyz1 = (v[6] / v[9], v[7] / v[9], v[8] / v[9], 1.0)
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
        scale = math.sqrt(2.0 / norm) if big > 0.0 else -math.sqrt(2.0 / norm)
        for i in range(3):
            for j in range(3):
                E[i, j] *= scale
        count += 1
    return OK, ratio, count


@nb.njit(cache=True)
def essential_5point_batch(y1, y2, rank_tol, ll, lq, reduced, unit, out, counts):
    """``essential_5point`` on each sample s of y1, y2 (S, N, 2) into out[s] (10, 3, 3) and counts[s] (0 when the
    sample is degenerate)."""
    for s in range(y1.shape[0]):
        _, _, counts[s] = essential_5point(y1[s], y2[s], rank_tol, ll, lq, reduced, unit, out[s])


@nb.njit(cache=True)
def essential_5point_samples(y1, y2, samples, collinear_tol, rank_tol, ll, lq, reduced, unit, out, counts):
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
            _, _, counts[s] = essential_5point(a, b, rank_tol, ll, lq, reduced, unit, out[s])

