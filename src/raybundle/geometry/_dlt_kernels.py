"""numba kernels of the normalised linear solvers: the 8-point algorithm (F or E before projection; H&Z Alg. 11.1)
and the homography DLT (H&Z Alg. 4.2), for any number of points.

LO-RANSAC fits them on every new best model's inliers and on ten random subsets of them, a few hundred times per
image pair; in numpy each fit cost ~0.5 ms of small-array overhead (two SVDs, the normalisation, the checks), which
was most of a well-matched pair's verification. The wrappers in ``epipolar.py`` and ``homography.py`` validate the
input and turn the status codes into errors; the arithmetic is the numpy version's: Hartley normalisation
(centroid 0, mean distance √2), the collinearity test on σ2/σ1 of the centred points (by Jacobi SVD, as accurate as
LAPACK's for small σ2), the null vector of the design matrix (padded to 9 rows, or through its 9 × 9 R factor
above 9 rows), and the same rank tests.
"""


import numba as nb
import numpy as np

from raybundle.geometry._linalg_kernels import householder_step, jacobi_svd
from raybundle.geometry._point_set_kernels import COINCIDENT as HARTLEY_COINCIDENT
from raybundle.geometry._point_set_kernels import COLLINEAR as HARTLEY_COLLINEAR
from raybundle.geometry._point_set_kernels import hartley

# Status codes.
OK = 0
COINCIDENT1 = 1  # the first point set coincides
COINCIDENT2 = 2
COLLINEAR1 = 3  # the first point set lies on a line
COLLINEAR2 = 4
RANK_DEFICIENT = 5  # the design matrix has rank < 8
SINGULAR = 6  # the homography is singular


@nb.njit(cache=True)
def _product(A, B, out, transpose_a):
    """out = A·B (or Aᵀ·B) for 3 × 3 matrices."""
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += (A[k, i] if transpose_a else A[i, k]) * B[k, j]
            out[i, j] = acc


@nb.njit(cache=True)
def _collinear(xn, tol):
    """σ2 ≤ tol·σ1 for the singular values of centred points xn (N, 2) (normalised: centroid 0 already)."""
    if xn.shape[0] < 2:
        return True
    s, _, _ = jacobi_svd(xn)
    return not s[1] > tol * s[0]


@nb.njit(cache=True)
def _r_factor(A, rows):
    """R (9, 9) of A[:rows] = Q·R (rows ≥ 9) by Householder reflections, without forming Q: A and R share their
    singular values and right singular vectors, and Jacobi on the 9 × 9 R costs the same for any number of rows
    (on all of a good pair's inliers, a thousand rows, Jacobi on A itself took milliseconds)."""
    R = np.empty((rows, 9))
    for i in range(rows):
        for j in range(9):
            R[i, j] = A[i, j]
    v = np.empty(rows)
    for k in range(9):
        householder_step(R, k, rows, 9, v)
    out = np.zeros((9, 9))
    for i in range(9):
        for j in range(i, 9):
            out[i, j] = R[i, j]
    return out


@nb.njit(cache=True)
def _null_vector(A, rows):
    """Singular values (9,) of A[:rows] padded with zero rows to at least 9, and its last right singular vector."""
    if rows > 9:
        P = _r_factor(A, rows)
    else:
        P = np.zeros((9, 9))
        for i in range(rows):
            for j in range(9):
                P[i, j] = A[i, j]
    s, V, _ = jacobi_svd(P)
    v = np.empty(9)
    for j in range(9):
        v[j] = V[j, 8]
    return s, v


@nb.njit(cache=True)
def epipolar_design(x1, x2):
    """The design matrix A (N, 9) of x2ᵀ·M·x1 = 0 for x1, x2 (N, 2): row i is (x2_i, 1) ⊗ (x1_i, 1), so that
    A·vec(M) = 0 with M read row by row (the 8-point algorithm's and the 5-point solver's)."""
    n = x1.shape[0]
    A = np.empty((n, 9))
    for i in range(n):
        u1 = x1[i, 0]
        v1 = x1[i, 1]
        u2 = x2[i, 0]
        v2 = x2[i, 1]
        A[i, 0] = u2 * u1
        A[i, 1] = u2 * v1
        A[i, 2] = u2
        A[i, 3] = v2 * u1
        A[i, 4] = v2 * v1
        A[i, 5] = v2
        A[i, 6] = u1
        A[i, 7] = v1
        A[i, 8] = 1.0
    return A


@nb.njit(cache=True)
def eight_point(x1, x2, coincident_tol, collinear_tol, rank_tol, out):
    """Rank-2 M (3, 3) into out with x2ᵀ·M·x1 ≈ 0 from x1, x2 (N ≥ 8, 2), not scaled. Returns (status, σ8/σ1)."""
    n = x1.shape[0]
    T1 = np.empty((3, 3))
    T2 = np.empty((3, 3))
    a = np.empty((n, 2))
    b = np.empty((n, 2))
    # Hartley normalisation (``_point_set_kernels.hartley``) with its closed-form collinearity test reduced to an
    # exactly singular scatter matrix; ``_collinear`` then decides by SVD, as the numpy version did.
    first = hartley(x1, coincident_tol, 0.0, T1, a)
    if first == HARTLEY_COINCIDENT:
        return COINCIDENT1, 0.0
    second = hartley(x2, coincident_tol, 0.0, T2, b)
    if second == HARTLEY_COINCIDENT:
        return COINCIDENT2, 0.0
    if first == HARTLEY_COLLINEAR:
        return COLLINEAR1, 0.0
    if second == HARTLEY_COLLINEAR:
        return COLLINEAR2, 0.0
    if _collinear(a, collinear_tol):
        return COLLINEAR1, 0.0
    if _collinear(b, collinear_tol):
        return COLLINEAR2, 0.0
    A = epipolar_design(a, b)
    s, v = _null_vector(A, n)
    ratio = s[7] / s[0] if s[0] > 0.0 else 0.0
    if not s[7] > rank_tol * s[0]:
        return RANK_DEFICIENT, ratio
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = v[3 * i + j]
    # Rank 2: U·diag(σ1, σ2, 0)·Vᵀ = W[:, :2]·V[:, :2]ᵀ, with W = M·V = U·diag(σ).
    _, V3, W3 = jacobi_svd(M)
    M2 = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M2[i, j] = W3[i, 0] * V3[j, 0] + W3[i, 1] * V3[j, 1]
    tmp = np.empty((3, 3))
    _product(M2, T1, tmp, False)
    _product(T2, tmp, out, True)  # out = T2ᵀ·M2·T1
    return OK, ratio


@nb.njit(cache=True)
def homography_dlt(x1, x2, coincident_tol, tol, out):
    """H (3, 3) into out with x2 ~ H·x1 from x1, x2 (N ≥ 4, 2), not scaled. Returns a status: RANK_DEFICIENT when
    σ8 < tol·σ1 (the points do not determine H), SINGULAR when the estimate is."""
    n = x1.shape[0]
    T1 = np.empty((3, 3))
    T2 = np.empty((3, 3))
    p = np.empty((n, 2))
    q = np.empty((n, 2))
    first = hartley(x1, coincident_tol, 0.0, T1, p)
    if first == HARTLEY_COINCIDENT:
        return COINCIDENT1
    second = hartley(x2, coincident_tol, 0.0, T2, q)
    if second == HARTLEY_COINCIDENT:
        return COINCIDENT2
    if first == HARTLEY_COLLINEAR or second == HARTLEY_COLLINEAR:
        return RANK_DEFICIENT  # points exactly on a line determine no homography
    A = np.zeros((2 * n, 9))
    for k in range(n):
        ph0 = p[k, 0]
        ph1 = p[k, 1]
        r = 2 * k
        A[r, 3] = -ph0
        A[r, 4] = -ph1
        A[r, 5] = -1.0
        A[r, 6] = q[k, 1] * ph0
        A[r, 7] = q[k, 1] * ph1
        A[r, 8] = q[k, 1]
        A[r + 1, 0] = ph0
        A[r + 1, 1] = ph1
        A[r + 1, 2] = 1.0
        A[r + 1, 6] = -q[k, 0] * ph0
        A[r + 1, 7] = -q[k, 0] * ph1
        A[r + 1, 8] = -q[k, 0]
    s, v = _null_vector(A, 2 * n)
    if s[7] < tol * s[0]:
        return RANK_DEFICIENT
    Hn = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Hn[i, j] = v[3 * i + j]
    sv, _, _ = jacobi_svd(Hn)
    if sv[2] < tol * sv[0]:
        return SINGULAR
    # out = T2⁻¹·Hn·T1, with T2⁻¹ = [[1/s, 0, cx], [0, 1/s, cy], [0, 0, 1]] in closed form.
    inv_s = 1.0 / T2[0, 0]
    cx = -T2[0, 2] * inv_s
    cy = -T2[1, 2] * inv_s
    tmp = np.empty((3, 3))
    _product(Hn, T1, tmp, False)
    for j in range(3):
        out[0, j] = inv_s * tmp[0, j] + cx * tmp[2, j]
        out[1, j] = inv_s * tmp[1, j] + cy * tmp[2, j]
        out[2, j] = tmp[2, j]
    return OK
