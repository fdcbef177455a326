"""numba kernels of the 7-point fundamental matrix (H&Z §11.1.2): Hartley normalisation, the 2-dimensional
null space of the 7 × 9 design matrix, the real roots of the pencil's cubic, and ``fundamental_7point_batch``,
which solves many RANSAC samples per call (see ``raybundle.robust.ransac.BatchEstimator``).

Inputs are validated by the Python wrappers in ``epipolar.py``; the kernels report degenerate configurations by
status code.
"""

import math

import numba as nb
import numpy as np

from raybundle.geometry._linalg_kernels import det3, polynomial_real_roots, solve_in_place
from raybundle.geometry._point_set_kernels import COINCIDENT, COLLINEAR, gather_rows, hartley

# Status codes returned by fundamental_7point.
OK = 0
F7_COINCIDENT = COINCIDENT  # the points of one image coincide (from hartley)
F7_COLLINEAR = COLLINEAR  # the points of one image lie on a line (from hartley)
F7_RANK_DEFICIENT = 3  # the 7 × 9 design matrix has rank < 7
F7_ALL_SINGULAR = 4  # every matrix of the pencil is singular


@nb.njit(cache=True)
def _null_space_7x9(A, rank_tol, F1, F2, cols, x):
    """Two vectors spanning the null space of A (7, 9), written as 3 × 3 matrices F1, F2 (row-major); cols (9,)
    int and x (9,) are scratch.

    Gaussian elimination with complete pivoting (A is overwritten) instead of an SVD: a Jacobi SVD of the 7 × 9
    matrix was most of the 7-point solver's cost, and any basis of the null space gives the same pencil of F.
    Returns False when the 7th pivot is below rank_tol times the first (rank < 7).
    """
    for j in range(9):
        cols[j] = j
    first = 0.0
    for k in range(7):
        best, bi, bj = -1.0, k, k
        for i in range(k, 7):
            for j in range(k, 9):
                v = abs(A[i, cols[j]])
                if v > best:
                    best, bi, bj = v, i, j
        if k == 0:
            first = best
        if not best > rank_tol * first or best == 0.0:
            return False
        if bi != k:
            for j in range(9):
                A[k, j], A[bi, j] = A[bi, j], A[k, j]
        cols[k], cols[bj] = cols[bj], cols[k]
        pivot = A[k, cols[k]]
        for i in range(7):
            if i != k:
                f = A[i, cols[k]] / pivot
                if f != 0.0:
                    for j in range(9):
                        A[i, j] -= f * A[k, j]
    # Reduced echelon form: pivot column cols[k] of row k alone is non-zero, so x[cols[k]] = −A[k, free] / pivot.
    for out, free in ((F1, cols[7]), (F2, cols[8])):
        for q in range(9):
            x[q] = 0.0
        x[free] = 1.0
        for k in range(7):
            x[cols[k]] = -A[k, free] / A[k, cols[k]]
        norm = 0.0
        for q in range(9):
            norm += x[q] * x[q]
        norm = math.sqrt(norm)
        for q in range(9):
            out[q // 3, q % 3] = x[q] / norm
    return True


@nb.njit(cache=True)
def _workspace():
    """Scratch arrays of ``_solve``: allocated once per batch, since a numba allocation (~20 ns) a dozen times
    over was a fifth of a sample's cost."""
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty((7, 2)), np.empty((7, 2)), np.empty((7, 9)),
            np.empty((3, 3)), np.empty((3, 3)), np.empty((4, 4)), np.empty((4, 1)), np.empty((3, 3)), np.empty(4),
            np.empty((4, 3, 3)), np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(9, dtype=np.int64),
            np.empty(9))


@nb.njit(cache=True)
def fundamental_7point(x1, x2, rank_tol, collinear_tol, coincident_tol, out):
    """F matrices (up to 3, in out (3, 3, 3)) through 7 correspondences x1, x2 (7, 2) (H&Z §11.1.2).

    Returns (status, count). Each F = T2ᵀ·M·T1 is scaled to ‖F‖_F = 1 with its largest-magnitude entry positive.
    """
    return _solve(x1, x2, rank_tol, collinear_tol, coincident_tol, out, _workspace())


@nb.njit(cache=True)
def _solve(x1, x2, rank_tol, collinear_tol, coincident_tol, out, ws):
    """``fundamental_7point`` with its scratch arrays ws from ``_workspace``."""
    T1, T2, n1, n2, A, F1, F2, vander, dets, G, coeffs, candidates, roots, tmp, F, cols, xs = ws
    status = hartley(x1, coincident_tol, collinear_tol, T1, n1)
    if status == OK:
        status = hartley(x2, coincident_tol, collinear_tol, T2, n2)
    if status != OK:
        return status, 0
    for i in range(7):
        u1, v1, u2, v2 = n1[i, 0], n1[i, 1], n2[i, 0], n2[i, 1]
        A[i, 0], A[i, 1], A[i, 2] = u2 * u1, u2 * v1, u2
        A[i, 3], A[i, 4], A[i, 5] = v2 * u1, v2 * v1, v2
        A[i, 6], A[i, 7], A[i, 8] = u1, v1, 1.0
    if not _null_space_7x9(A, rank_tol, F1, F2, cols, xs):
        return F7_RANK_DEFICIENT, 0
    # The cubic det(α·F1 + (1 − α)·F2) through four samples; coefficients highest degree first. Written with
    # loops rather than array expressions and @, which numba compiles several times slower.
    for r in range(4):
        al = 0.0 if r == 0 else (1.0 if r == 1 else (-1.0 if r == 2 else 2.0))
        for p in range(4):
            vander[r, p] = al ** (3 - p)
        _pencil_member(F1, F2, al, G)
        dets[r, 0] = det3(G)
    solve_in_place(vander, dets)
    scale = 0.0
    finite = True
    for p in range(4):
        coeffs[p] = dets[p, 0]
        finite = finite and math.isfinite(coeffs[p])
        scale = max(scale, abs(coeffs[p]))
    if not (finite and scale > 0.0):
        return F7_ALL_SINGULAR, 0
    count = 0
    if abs(coeffs[0]) <= rank_tol * scale:  # a root at α = ∞: F1 − F2 is singular
        for i in range(3):
            for j in range(3):
                candidates[0, i, j] = F1[i, j] - F2[i, j]
        count = 1
        coeffs[0] = 0.0
    nroots = polynomial_real_roots(coeffs, roots)
    for r in range(nroots):
        if count < 4:
            _pencil_member(F1, F2, roots[r], candidates[count])
            count += 1
    written = 0
    for k in range(min(count, 3)):
        # F = T2ᵀ · candidate · T1
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for q in range(3):
                    acc += candidates[k, i, q] * T1[q, j]
                tmp[i, j] = acc
        norm = 0.0
        big = 0.0
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for q in range(3):
                    acc += T2[q, i] * tmp[q, j]
                F[i, j] = acc
                norm += acc * acc
                if abs(acc) > abs(big):
                    big = acc
        norm = math.sqrt(norm)
        if not norm > 0.0:
            continue
        sign = -1.0 if big < 0.0 else 1.0
        for i in range(3):
            for j in range(3):
                out[written, i, j] = sign * F[i, j] / norm
        written += 1
    return OK, written


@nb.njit(cache=True)
def _pencil_member(F1, F2, alpha, out):
    """out = α·F1 + (1 − α)·F2 for 3 × 3 F1, F2."""
    for i in range(3):
        for j in range(3):
            out[i, j] = alpha * F1[i, j] + (1.0 - alpha) * F2[i, j]


@nb.njit(cache=True)
def fundamental_7point_batch(x1, x2, samples, rank_tol, collinear_tol, coincident_tol, out, counts):
    """``fundamental_7point`` on each minimal sample s of indices samples (S, 7) into x1, x2 (N, 2): out[s]
    (3, 3, 3) and counts[s] (0 when the sample is degenerate)."""
    a = np.empty((7, 2))
    b = np.empty((7, 2))
    ws = _workspace()
    for s in range(samples.shape[0]):
        gather_rows(x1, x2, samples[s], a, b)
        _, counts[s] = _solve(a, b, rank_tol, collinear_tol, coincident_tol, out[s], ws)

