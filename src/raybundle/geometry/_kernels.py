"""numba kernels of the minimal solvers: the 5-point essential matrix (Stewénius, Engels & Nistér 2006) and Lambda
Twist P3P (Persson & Nordberg, ECCV 2018), with the small dense linear algebra they share.

The linear algebra is written out for the tiny fixed sizes involved, where LAPACK's call overhead dominates:
one-sided Jacobi SVD (Hestenes 1958; Demmel & Veselić 1992), cyclic Jacobi for symmetric 3 × 3 eigenproblems,
Householder reduction to Hessenberg form followed by the Francis double-shift QR iteration for real eigenvalues
(Martin, Peters & Wilkinson, "The QR algorithm for real Hessenberg matrices", Numer. Math. 14, 1970 — EISPACK
``hqr``), and Gaussian elimination with partial or complete pivoting. Inputs are validated by the Python wrappers
in ``essential.py``, ``epipolar.py`` and ``pnp.py``; the kernels report degenerate configurations by status code.

Also here: the 7-point fundamental matrix (H&Z §11.1.2) and the Sampson distance (H&Z eq. 11.9), and ``_batch`` /
``_samples`` variants that run a minimal solver or the Sampson distance over many RANSAC samples or models per
call (see ``raybundle.robust.ransac.BatchEstimator``), reusing the single-sample kernels.
"""

import math

import numba as nb
import numpy as np

# Status codes returned by the solver kernels.
OK = 0
RANK_DEFICIENT = 1  # 5-point: the design matrix has rank < 5
SINGULAR_TEMPLATE = 2  # 5-point: the 10 × 10 elimination block is singular
ZERO_BEARING = 1  # P3P: a bearing has zero length
COLLINEAR = 2  # P3P: the world points are collinear or coincide
PARALLEL = 3  # P3P: two bearings are parallel

# An action-matrix eigenvalue whose imaginary part is below this fraction of 1 + |λ| is real.
_REAL_EIG_TOL = 1e-8
# An action-matrix eigenvector whose entry for the monomial 1 is below this fraction of its largest is at infinity.
_INFINITY_TOL = 1e-12
# Gauss–Newton iterations polishing the P3P depths.
_P3P_REFINE_ITERATIONS = 5
_EPS = 2.220446049250313e-16


# --- shared dense linear algebra ----------------------------------------------------------------------------------


@nb.njit(cache=True)
def jacobi_svd(A):
    """One-sided Jacobi SVD of A (n, m), n ≥ m: singular values s (m,) in descending order and V (m, m) with the right
    singular vectors as columns, and W = A·V (n, m), whose column j is s_j times the left singular vector."""
    n, m = A.shape
    W = A.copy()
    V = np.eye(m)
    for _ in range(60):
        rotated = False
        for p in range(m - 1):
            for q in range(p + 1, m):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(n):
                    alpha += W[i, p] * W[i, p]
                    beta += W[i, q] * W[i, q]
                    gamma += W[i, p] * W[i, q]
                if gamma == 0.0 or abs(gamma) <= _EPS * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                if abs(zeta) > 1e150:
                    t = 0.5 / zeta
                elif zeta >= 0.0:
                    t = 1.0 / (zeta + math.sqrt(1.0 + zeta * zeta))
                else:
                    t = -1.0 / (-zeta + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(n):
                    wp = W[i, p]
                    W[i, p] = c * wp - s * W[i, q]
                    W[i, q] = s * wp + c * W[i, q]
                for i in range(m):
                    vp = V[i, p]
                    V[i, p] = c * vp - s * V[i, q]
                    V[i, q] = s * vp + c * V[i, q]
        if not rotated:
            break
    norms = np.empty(m)
    for j in range(m):
        acc = 0.0
        for i in range(n):
            acc += W[i, j] * W[i, j]
        norms[j] = math.sqrt(acc)
    order = np.argsort(-norms)
    return norms[order], np.ascontiguousarray(V[:, order]), np.ascontiguousarray(W[:, order])


@nb.njit(cache=True)
def householder_qr(A):
    """A (m, n), m ≥ n, as Q·R by Householder reflections: Q (m, m) orthogonal, R (n, n) upper triangular."""
    m, n = A.shape
    R = A.copy()
    Q = np.eye(m)
    v = np.empty(m)
    for k in range(n):
        alpha = 0.0
        for i in range(k, m):
            alpha += R[i, k] * R[i, k]
        alpha = math.sqrt(alpha)
        if alpha == 0.0:
            continue
        if R[k, k] > 0.0:
            alpha = -alpha
        for i in range(k, m):
            v[i] = R[i, k]
        v[k] -= alpha
        vv = 0.0
        for i in range(k, m):
            vv += v[i] * v[i]
        scale = 2.0 / vv
        for j in range(k, n):  # R ← (I − 2vvᵀ/vᵀv)·R
            f = 0.0
            for i in range(k, m):
                f += v[i] * R[i, j]
            f *= scale
            for i in range(k, m):
                R[i, j] -= f * v[i]
        for i in range(m):  # Q ← Q·(I − 2vvᵀ/vᵀv)
            f = 0.0
            for j in range(k, m):
                f += Q[i, j] * v[j]
            f *= scale
            for j in range(k, m):
                Q[i, j] -= f * v[j]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            out[i, j] = R[i, j]
    return Q, out


@nb.njit(cache=True)
def right_singular_vectors(A):
    """Singular values s (m,) in descending order and right singular vectors V (m, m, columns) of A (n, m), any n.

    For n < m, Aᵀ = Q·R first: the last m − n columns of Q span the null space exactly (singular value 0), and the
    rest follow from the square Rᵀ, on which the Jacobi sweeps converge.
    """
    n, m = A.shape
    if n >= m:
        s, V, _ = jacobi_svd(A)
        return s, V
    Q, R = householder_qr(np.ascontiguousarray(A.T))
    sr, Vr, _ = jacobi_svd(np.ascontiguousarray(R.T))
    s = np.zeros(m)
    s[:n] = sr
    V = np.zeros((m, m))
    for i in range(m):
        for j in range(n):
            for k in range(n):
                V[i, j] += Q[i, k] * Vr[k, j]
        for j in range(n, m):
            V[i, j] = Q[i, j]
    return s, V


@nb.njit(cache=True)
def det3(A):
    """det A of a 3 × 3 matrix, r0 · (r1 × r2)."""
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) + A[0, 1] * (A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))


@nb.njit(cache=True)
def nearest_rotation(M):
    """The rotation (det +1) nearest to M (3, 3) in the Frobenius norm: U·diag(1, 1, ±1)·Vᵀ of M = U·S·Vᵀ."""
    s, V, W = jacobi_svd(M)
    U = np.empty((3, 3))
    for j in range(2):
        for i in range(3):
            U[i, j] = W[i, j] / s[j] if s[j] > 0.0 else (1.0 if i == j else 0.0)
    if s[2] > 0.0:
        for i in range(3):
            U[i, 2] = W[i, 2] / s[2]
    else:  # rank 2: complete U by the cross product
        U[0, 2] = U[1, 0] * U[2, 1] - U[2, 0] * U[1, 1]
        U[1, 2] = U[2, 0] * U[0, 1] - U[0, 0] * U[2, 1]
        U[2, 2] = U[0, 0] * U[1, 1] - U[1, 0] * U[0, 1]
    flip = -1.0 if det3(U) * det3(V) < 0.0 else 1.0
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = U[i, 0] * V[j, 0] + U[i, 1] * V[j, 1] + flip * U[i, 2] * V[j, 2]
    return R


@nb.njit(cache=True)
def solve_in_place(A, B):
    """Solve A·X = B by Gaussian elimination with partial pivoting, overwriting A and B (B becomes X).

    A (n, n), B (n, k). Returns False when a pivot is exactly zero (A singular), as LAPACK's gesv reports.
    """
    n = A.shape[0]
    k = B.shape[1]
    for col in range(n):
        piv = col
        best = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > best:
                best = abs(A[r, col])
                piv = r
        if best == 0.0:
            return False
        if piv != col:
            for j in range(n):
                A[col, j], A[piv, j] = A[piv, j], A[col, j]
            for j in range(k):
                B[col, j], B[piv, j] = B[piv, j], B[col, j]
        inv = 1.0 / A[col, col]
        for r in range(col + 1, n):
            f = A[r, col] * inv
            if f != 0.0:
                for j in range(col + 1, n):
                    A[r, j] -= f * A[col, j]
                for j in range(k):
                    B[r, j] -= f * B[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(k):
            acc = B[col, j]
            for c in range(col + 1, n):
                acc -= A[col, c] * B[c, j]
            B[col, j] = acc / A[col, col]
    return True


@nb.njit(cache=True)
def hessenberg_in_place(H):
    """Reduce H (n, n) to upper Hessenberg form by Householder similarities (same eigenvalues)."""
    n = H.shape[0]
    v = np.empty(n)
    for k in range(n - 2):
        alpha = 0.0
        for i in range(k + 1, n):
            alpha += H[i, k] * H[i, k]
        alpha = math.sqrt(alpha)
        if alpha == 0.0:
            continue
        if H[k + 1, k] > 0.0:
            alpha = -alpha
        vv = 0.0
        for i in range(k + 1, n):
            v[i] = H[i, k]
        v[k + 1] -= alpha
        for i in range(k + 1, n):
            vv += v[i] * v[i]
        if vv == 0.0:
            continue
        scale = 2.0 / vv
        for j in range(k, n):  # H ← (I − 2vvᵀ/vᵀv)·H
            f = 0.0
            for i in range(k + 1, n):
                f += v[i] * H[i, j]
            f *= scale
            for i in range(k + 1, n):
                H[i, j] -= f * v[i]
        for i in range(n):  # H ← H·(I − 2vvᵀ/vᵀv)
            f = 0.0
            for j in range(k + 1, n):
                f += H[i, j] * v[j]
            f *= scale
            for j in range(k + 1, n):
                H[i, j] -= f * v[j]
        H[k + 1, k] = alpha
        for i in range(k + 2, n):
            H[i, k] = 0.0


@nb.njit(cache=True)
def hessenberg_eigenvalues(H, wr, wi):
    """Eigenvalues wr + i·wi of an upper Hessenberg H (n, n) by the Francis double-shift QR iteration (EISPACK hqr).

    H is destroyed. Complex pairs come out adjacently. Returns False when 30·n iterations do not converge.
    """
    n = H.shape[0]
    norm = 0.0
    for i in range(n):
        for j in range(max(i - 1, 0), n):
            norm += abs(H[i, j])
    en = n - 1
    t = 0.0
    itn = 30 * n
    x = y = w = p = q = r = zz = 0.0
    while en >= 0:
        its = 0
        na = en - 1
        enm2 = na - 1
        while True:
            l = en  # look for a single small sub-diagonal element
            while l > 0:
                s = abs(H[l - 1, l - 1]) + abs(H[l, l])
                if s == 0.0:
                    s = norm
                if s + abs(H[l, l - 1]) == s:
                    break
                l -= 1
            x = H[en, en]
            if l == en:  # one root
                wr[en] = x + t
                wi[en] = 0.0
                en = na
                break
            y = H[na, na]
            w = H[en, na] * H[na, en]
            if l == na:  # two roots
                p = 0.5 * (y - x)
                q = p * p + w
                zz = math.sqrt(abs(q))
                x += t
                if q >= 0.0:
                    zz = p + math.copysign(zz, p)
                    wr[na] = x + zz
                    wr[en] = x - w / zz if zz != 0.0 else x + zz
                    wi[na] = 0.0
                    wi[en] = 0.0
                else:
                    wr[na] = x + p
                    wr[en] = x + p
                    wi[na] = zz
                    wi[en] = -zz
                en = enm2
                break
            if itn == 0:
                return False
            if its == 10 or its == 20:  # exceptional shift
                t += x
                for i in range(en + 1):
                    H[i, i] -= x
                s = abs(H[en, na]) + abs(H[na, enm2])
                x = 0.75 * s
                y = x
                w = -0.4375 * s * s
            its += 1
            itn -= 1
            m = enm2  # look for two consecutive small sub-diagonal elements
            while True:
                zz = H[m, m]
                r = x - zz
                s = y - zz
                p = (r * s - w) / H[m + 1, m] + H[m, m + 1]
                q = H[m + 1, m + 1] - zz - r - s
                r = H[m + 2, m + 1]
                s = abs(p) + abs(q) + abs(r)
                p /= s
                q /= s
                r /= s
                if m == l:
                    break
                s1 = abs(p) * (abs(H[m - 1, m - 1]) + abs(zz) + abs(H[m + 1, m + 1]))
                if s1 + abs(H[m, m - 1]) * (abs(q) + abs(r)) == s1:
                    break
                m -= 1
            for i in range(m + 2, en + 1):
                H[i, i - 2] = 0.0
                if i != m + 2:
                    H[i, i - 3] = 0.0
            for k in range(m, na + 1):  # double QR step on rows l..en, columns m..en
                notlast = k != na
                if k != m:
                    p = H[k, k - 1]
                    q = H[k + 1, k - 1]
                    r = H[k + 2, k - 1] if notlast else 0.0
                    x = abs(p) + abs(q) + abs(r)
                    if x == 0.0:
                        continue
                    p /= x
                    q /= x
                    r /= x
                s = math.copysign(math.sqrt(p * p + q * q + r * r), p)
                if k != m:
                    H[k, k - 1] = -s * x
                elif l != m:
                    H[k, k - 1] = -H[k, k - 1]
                p += s
                x = p / s
                y = q / s
                zz = r / s
                q /= p
                r /= p
                for j in range(k, en + 1):
                    p = H[k, j] + q * H[k + 1, j]
                    if notlast:
                        p += r * H[k + 2, j]
                        H[k + 2, j] -= p * zz
                    H[k + 1, j] -= p * y
                    H[k, j] -= p * x
                for i in range(l, min(en, k + 3) + 1):
                    p = x * H[i, k] + y * H[i, k + 1]
                    if notlast:
                        p += zz * H[i, k + 2]
                        H[i, k + 2] -= p * r
                    H[i, k + 1] -= p * q
                    H[i, k] -= p
    return True


@nb.njit(cache=True)
def null_vector(A, lam, v):
    """A null vector v (n,) of A − λ·I (A (n, n)) by Gaussian elimination with complete pivoting, unit norm."""
    n = A.shape[0]
    M = A.copy()
    for i in range(n):
        M[i, i] -= lam
    cols = np.arange(n)
    rank = n - 1
    for k in range(n - 1):
        pr, pc, best = k, k, 0.0
        for i in range(k, n):
            for j in range(k, n):
                if abs(M[i, j]) > best:
                    best = abs(M[i, j])
                    pr, pc = i, j
        if best == 0.0:
            rank = k
            break
        if pr != k:
            for j in range(n):
                M[k, j], M[pr, j] = M[pr, j], M[k, j]
        if pc != k:
            for i in range(n):
                M[i, k], M[i, pc] = M[i, pc], M[i, k]
            cols[k], cols[pc] = cols[pc], cols[k]
        inv = 1.0 / M[k, k]
        for i in range(k + 1, n):
            f = M[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    M[i, j] -= f * M[k, j]
    z = np.zeros(n)
    z[rank] = 1.0
    for k in range(rank - 1, -1, -1):
        acc = 0.0
        for j in range(k + 1, rank + 1):
            acc -= M[k, j] * z[j]
        z[k] = acc / M[k, k]
    norm = math.sqrt(np.sum(z * z))
    for k in range(n):
        v[cols[k]] = z[k] / norm


@nb.njit(cache=True)
def polynomial_real_roots(c, out):
    """Real roots of Σ c[i]·γ^(deg − i) (highest power first) as numpy.roots finds them, |Im| ≤ 1e-6·max(1, |γ|).

    Leading zero coefficients lower the degree and trailing ones give roots at 0. Writes to out, returns the count.
    """
    first = -1
    last = -1
    for i in range(c.shape[0]):
        if c[i] != 0.0:
            if first < 0:
                first = i
            last = i
    if first < 0:
        return 0
    count = 0
    deg = last - first
    if deg > 0:
        H = np.zeros((deg, deg))
        for j in range(deg):
            H[0, j] = -c[first + 1 + j] / c[first]
        for i in range(1, deg):
            H[i, i - 1] = 1.0
        wr = np.empty(deg)
        wi = np.empty(deg)
        if hessenberg_eigenvalues(H, wr, wi):
            for i in range(deg):
                if abs(wi[i]) <= 1e-6 * max(1.0, math.hypot(wr[i], wi[i])):
                    out[count] = wr[i]
                    count += 1
    for _ in range(c.shape[0] - 1 - last):
        out[count] = 0.0
        count += 1
    return count


# --- 5-point essential matrix -------------------------------------------------------------------------------------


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
                EEt[k, i, :] = EEt[i, k, :]
    trace = EEt[0, 0] + EEt[1, 1] + EEt[2, 2]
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
    n = y1.shape[0]
    A = np.empty((n, 9))
    for i in range(n):
        u1 = y1[i, 0]
        v1 = y1[i, 1]
        u2 = y2[i, 0]
        v2 = y2[i, 1]
        A[i, 0] = u2 * u1
        A[i, 1] = u2 * v1
        A[i, 2] = u2
        A[i, 3] = v2 * u1
        A[i, 4] = v2 * v1
        A[i, 5] = v2
        A[i, 6] = u1
        A[i, 7] = v1
        A[i, 8] = 1.0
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
    lead = np.ascontiguousarray(M[:, :10])
    B = np.ascontiguousarray(M[:, 10:])
    if not solve_in_place(lead, B) or not np.all(np.isfinite(B)):
        return SINGULAR_TEMPLATE, ratio, 0
    # Row i of the action matrix expresses x·b_i in the quotient-ring basis b: a basis monomial, or a leading cubic
    # m reduced by its eliminated row, m = −B[m]·b. Then action·b(p) = x(p)·b(p) at each solution p.
    action = np.zeros((10, 10))
    for r in range(reduced.shape[0]):
        for j in range(10):
            action[reduced[r, 0], j] = -B[reduced[r, 1], j]
    for r in range(unit.shape[0]):
        action[unit[r, 0], unit[r, 1]] = 1.0
    H = action.copy()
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
        if not abs(v[9]) > _INFINITY_TOL * np.max(np.abs(v)):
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


# --- Lambda Twist P3P ---------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _symmetric_eig3(D, w, E):
    """Eigenvalues w (3,) and eigenvectors (columns of E (3, 3)) of a symmetric D (3, 3) by cyclic Jacobi."""
    A = D.copy()
    for i in range(3):
        for j in range(3):
            E[i, j] = 1.0 if i == j else 0.0
    scale = 0.0
    for i in range(3):
        for j in range(3):
            scale += A[i, j] * A[i, j]
    tiny = 1e-36 * scale
    for _ in range(50):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        if off <= tiny:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            elif theta >= 0.0:
                t = 1.0 / (theta + math.sqrt(1.0 + theta * theta))
            else:
                t = -1.0 / (-theta + math.sqrt(1.0 + theta * theta))
            c = 1.0 / math.sqrt(1.0 + t * t)
            s = t * c
            r = 3 - p - q  # the third index
            arp = A[r, p]
            arq = A[r, q]
            A[r, p] = A[p, r] = c * arp - s * arq
            A[r, q] = A[q, r] = s * arp + c * arq
            A[p, p] -= t * apq
            A[q, q] += t * apq
            A[p, q] = A[q, p] = 0.0
            for i in range(3):
                ep = E[i, p]
                E[i, p] = c * ep - s * E[i, q]
                E[i, q] = s * ep + c * E[i, q]
    for i in range(3):
        w[i] = A[i, i]


@nb.njit(cache=True)
def _quadratic_form(u, D, v):
    acc = 0.0
    for i in range(3):
        for j in range(3):
            acc += u[i] * D[i, j] * v[j]
    return acc


@nb.njit(cache=True)
def _homogeneous_quadratic_roots(A, B, C, out):
    """Real (α, β) ≠ 0 up to scale with A·α² + 2B·αβ + C·β² = 0 into out (2, 2); returns how many."""
    scale = max(abs(A), abs(B), abs(C))
    if scale == 0.0:
        return 0
    A /= scale
    B /= scale
    C /= scale
    disc = B * B - A * C
    if disc < -1e-12:
        return 0
    root = math.sqrt(max(disc, 0.0))
    q = -(B + (root if B >= 0.0 else -root))
    if A == 0.0 and C == 0.0:  # 2B·αβ = 0
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = 1.0, 0.0, 0.0, 1.0
        return 2
    if q == 0.0:  # B = 0 and A·C = 0: a double root on an axis
        if abs(A) < abs(C):
            out[0, 0], out[0, 1] = 1.0, 0.0
        else:
            out[0, 0], out[0, 1] = 0.0, 1.0
        return 1
    if abs(A) >= abs(C):  # t = α/β from A·t² + 2B·t + C = 0
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = q / A, 1.0, C / q, 1.0
    else:  # u = β/α from C·u² + 2B·u + A = 0
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = 1.0, q / C, 1.0, A / q
    return 2


@nb.njit(cache=True)
def _refine_depths(lam, cosines, a):
    """Gauss–Newton on the distance constraints λi² + λj² − 2·c_ij·λi·λj = a_ij, keeping only improving steps."""
    pairs = ((0, 1), (0, 2), (1, 2))
    r = np.empty(3)
    for k in range(3):
        i, j = pairs[k]
        r[k] = lam[i] * lam[i] + lam[j] * lam[j] - 2.0 * cosines[k] * lam[i] * lam[j] - a[k]
    cost = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    J = np.empty((3, 3))
    step = np.empty((3, 1))
    cand = np.empty(3)
    r_cand = np.empty(3)
    for _ in range(_P3P_REFINE_ITERATIONS):
        J[:] = 0.0
        for k in range(3):
            i, j = pairs[k]
            J[k, i] = 2.0 * (lam[i] - cosines[k] * lam[j])
            J[k, j] = 2.0 * (lam[j] - cosines[k] * lam[i])
            step[k, 0] = r[k]
        if not solve_in_place(J, step):
            break
        for i in range(3):
            cand[i] = lam[i] - step[i, 0]
        for k in range(3):
            i, j = pairs[k]
            r_cand[k] = cand[i] * cand[i] + cand[j] * cand[j] - 2.0 * cosines[k] * cand[i] * cand[j] - a[k]
        cost_cand = r_cand[0] * r_cand[0] + r_cand[1] * r_cand[1] + r_cand[2] * r_cand[2]
        if not cost_cand < cost:
            break
        lam[:] = cand
        r[:] = r_cand
        cost = cost_cand


@nb.njit(cache=True)
def _cross(a, b):
    """a × b of two (3,) vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@nb.njit(cache=True)
def _adjugate_trace(A, B):
    """tr(adj(A)·B) for 3 × 3 A, B: adj(A) has columns r1 × r2, r2 × r0, r0 × r1 of A's rows r0, r1, r2."""
    acc = 0.0
    for c in range(3):
        col = _cross(A[(c + 1) % 3], A[(c + 2) % 3])
        acc += col[0] * B[c, 0] + col[1] * B[c, 1] + col[2] * B[c, 2]
    return acc


@nb.njit(cache=True)
def _pencil_members(D1, D2, members):
    """Degenerate members D1 + γ·D2 (real γ, plus D2 itself when det D2 ≈ 0) into members (4, 3, 3); how many."""
    # det(D1 + γ·D2) = det D1 + γ·tr(adj(D1)·D2) + γ²·tr(adj(D2)·D1) + γ³·det D2 for 3 × 3 matrices.
    c = np.array([det3(D2), _adjugate_trace(D2, D1), _adjugate_trace(D1, D2), det3(D1)])
    count = 0
    if abs(c[0]) <= 1e-12 * np.max(np.abs(c)):
        members[0] = D2
        count = 1
    roots = np.empty(3)
    for e in range(polynomial_real_roots(c, roots)):
        g = roots[e]
        for _ in range(3):  # Newton polish on the cubic
            dp = (3.0 * c[0] * g + 2.0 * c[1]) * g + c[2]
            if dp == 0.0:
                break
            g -= (((c[0] * g + c[1]) * g + c[2]) * g + c[3]) / dp
        members[count] = D1 + g * D2
        count += 1
    return count


@nb.njit(cache=True)
def _split_planes(members, count, bases):
    """The two planes of the most clearly indefinite member D0 (a degenerate quadric) as orthonormal bases
    bases[plane] = (e0, m) (2, 2, 3). Returns False when every member is semi-definite (no real plane pair)."""
    best_score = -1.0
    w = np.empty(3)
    Ev = np.empty((3, 3))
    for e in range(count):
        nrm = math.sqrt(np.sum(members[e] * members[e]))
        if not nrm > 0.0:
            continue
        _symmetric_eig3(members[e] / nrm, w, Ev)
        k = 0
        for i in range(1, 3):
            if abs(w[i]) < abs(w[k]):
                k = i
        o1, o2 = (1, 2) if k == 0 else ((0, 2) if k == 1 else (0, 1))
        sp, sn = (o1, o2) if w[o1] >= w[o2] else (o2, o1)
        if not (w[sp] > 0.0 > w[sn]):
            continue
        score = min(w[sp], -w[sn])
        if not score > best_score:
            continue
        best_score = score
        e0 = Ev[:, k]
        for plane in range(2):
            sign = 1.0 if plane == 0 else -1.0
            m = _cross(e0, math.sqrt(w[sp]) * Ev[:, sp] - sign * math.sqrt(-w[sn]) * Ev[:, sn])
            bases[plane, 0] = e0
            bases[plane, 1] = m / math.sqrt(np.sum(m * m))
    return best_score >= 0.0


@nb.njit(cache=True)
def _plane_depths(bases, D2, M_sum, cosines, a, depths):
    """Positive, distinct depth vectors Λ on the two planes that meet D2, scaled by Λᵀ·(M12 + M13 + M23)·Λ = Σa
    and polished by Gauss–Newton, into depths (4, 3); returns how many."""
    count = 0
    ab = np.empty((2, 2))
    lam = np.empty(3)
    a_sum = a[0] + a[1] + a[2]
    for plane in range(2):
        e0 = bases[plane, 0]
        m = bases[plane, 1]
        n_ab = _homogeneous_quadratic_roots(_quadratic_form(e0, D2, e0), _quadratic_form(e0, D2, m),
                                            _quadratic_form(m, D2, m), ab)
        for r in range(n_ab):
            for i in range(3):
                lam[i] = ab[r, 0] * e0[i] + ab[r, 1] * m[i]
            denom = _quadratic_form(lam, M_sum, lam)
            if not denom > 0.0:
                continue
            f = math.sqrt(a_sum / denom)
            if lam[0] + lam[1] + lam[2] < 0.0:
                f = -f
            for i in range(3):
                lam[i] *= f
            _refine_depths(lam, cosines, a)
            if not (lam[0] > 0.0 and lam[1] > 0.0 and lam[2] > 0.0):
                continue
            duplicate = False
            for o in range(count):
                same = True
                for i in range(3):
                    if not abs(lam[i] - depths[o, i]) <= 1e-9 * abs(depths[o, i]):
                        same = False
                duplicate = duplicate or same
            if not duplicate:
                depths[count] = lam
                count += 1
    return count


@nb.njit(cache=True)
def _pose_from_depths(X, y, lam, R_out, t_out):
    """The pose cam_from_world that puts X (3, 3) at depths lam (3,) along unit rays y (3, 3), into R_out (3, 3)
    and t_out (3,): R·[d12, d13, d12 × d13] = [e12, e13, e12 × e13] of the world and camera triangles, projected
    onto SO(3), and t = mean(camera points) − R·mean(X)."""
    P = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            P[i, k] = lam[i] * y[i, k]
    Xt = np.empty((3, 3))  # rows d12, d13, d12 × d13
    Pt = np.empty((3, 3))  # the same rows in the camera frame
    Xt[0] = X[0] - X[1]
    Xt[1] = X[0] - X[2]
    Xt[2] = _cross(Xt[0], Xt[1])
    Pt[0] = P[0] - P[1]
    Pt[1] = P[0] - P[2]
    Pt[2] = _cross(Pt[0], Pt[1])
    solve_in_place(Xt, Pt)  # Xtᵀ·Rᵀ = Ptᵀ; the caller has checked that X is not collinear
    R = nearest_rotation(np.ascontiguousarray(Pt.T))
    R_out[:, :] = R
    for i in range(3):
        acc = 0.0
        for k in range(3):
            acc += P[k, i] - R[i, 0] * X[k, 0] - R[i, 1] * X[k, 1] - R[i, 2] * X[k, 2]
        t_out[i] = acc / 3.0


@nb.njit(cache=True)
def p3p(X, bearings, R_out, t_out):
    """Lambda Twist on validated world points X (3, 3) and bearings (3, 3), one per row (any non-zero length).

    Writes up to four poses cam_from_world to R_out (≥ 4, 3, 3) and t_out (≥ 4, 3). Returns (status, index,
    number of poses); index is the first zero-length bearing for ZERO_BEARING.
    """
    y = np.empty((3, 3))
    for i in range(3):
        nrm = math.sqrt(bearings[i, 0] ** 2 + bearings[i, 1] ** 2 + bearings[i, 2] ** 2)
        if nrm == 0.0:
            return ZERO_BEARING, i, 0
        for k in range(3):
            y[i, k] = bearings[i, k] / nrm
    d12 = X[0] - X[1]
    d13 = X[0] - X[2]
    cn = math.sqrt(np.sum(_cross(d12, d13) ** 2))
    if cn <= 1e-12 * math.sqrt(np.sum(d12 * d12)) * math.sqrt(np.sum(d13 * d13)) or cn == 0.0:
        return COLLINEAR, 0, 0
    cosines = np.empty(3)
    a = np.empty(3)
    pairs = ((0, 1), (0, 2), (1, 2))
    Ms = np.zeros((3, 3, 3))  # Λᵀ·M_ij·Λ = λi² + λj² − 2·cos_ij·λi·λj = a_ij
    for k in range(3):
        i, j = pairs[k]
        cosines[k] = y[i, 0] * y[j, 0] + y[i, 1] * y[j, 1] + y[i, 2] * y[j, 2]
        a[k] = (X[i, 0] - X[j, 0]) ** 2 + (X[i, 1] - X[j, 1]) ** 2 + (X[i, 2] - X[j, 2]) ** 2
        if abs(cosines[k]) >= 1.0 - 1e-15:
            return PARALLEL, 0, 0
        Ms[k, i, i] = 1.0
        Ms[k, j, j] = 1.0
        Ms[k, i, j] = -cosines[k]
        Ms[k, j, i] = -cosines[k]
    D1 = a[2] * Ms[0] - a[0] * Ms[2]
    D2 = a[2] * Ms[1] - a[1] * Ms[2]
    D1 /= math.sqrt(np.sum(D1 * D1))
    D2 /= math.sqrt(np.sum(D2 * D2))
    members = np.empty((4, 3, 3))
    bases = np.empty((2, 2, 3))
    if not _split_planes(members, _pencil_members(D1, D2, members), bases):
        return OK, 0, 0
    depths = np.empty((4, 3))
    count = _plane_depths(bases, D2, Ms[0] + Ms[1] + Ms[2], cosines, a, depths)
    for o in range(count):
        _pose_from_depths(X, y, depths[o], R_out[o], t_out[o])
    return OK, 0, count


@nb.njit(cache=True)
def p3p_batch(X, bearings, R_out, t_out, counts):
    """``p3p`` on each sample s of X, bearings (S, 3, 3) into R_out[s] (4, 3, 3), t_out[s] (4, 3) and counts[s]
    (0 when the sample is degenerate)."""
    for s in range(X.shape[0]):
        _, _, counts[s] = p3p(X[s], bearings[s], R_out[s], t_out[s])


# --- epipolar scoring -----------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def sampson_signed(M, x1, x2, out):
    """Signed Sampson distance (N,) of x1, x2 (N, 2) under M (3, 3) (F, or E on normalised coordinates).

    (x2ᵀ·M·x1) / sqrt(l2₀² + l2₁² + l1₀² + l1₁²) with l2 = M·x1, l1 = Mᵀ·x2; 0/0 gives 0 and x/0 gives ±inf.
    Its square is the squared Sampson distance that RANSAC scores; the sign lets least squares refine with it.
    """
    for i in range(x1.shape[0]):
        a0, a1 = x1[i, 0], x1[i, 1]
        b0, b1 = x2[i, 0], x2[i, 1]
        l20 = M[0, 0] * a0 + M[0, 1] * a1 + M[0, 2]
        l21 = M[1, 0] * a0 + M[1, 1] * a1 + M[1, 2]
        l22 = M[2, 0] * a0 + M[2, 1] * a1 + M[2, 2]
        l10 = M[0, 0] * b0 + M[1, 0] * b1 + M[2, 0]
        l11 = M[0, 1] * b0 + M[1, 1] * b1 + M[2, 1]
        r = b0 * l20 + b1 * l21 + l22
        den = l20 * l20 + l21 * l21 + l10 * l10 + l11 * l11
        if den > 0.0:
            out[i] = r / math.sqrt(den)
        elif r == 0.0:
            out[i] = 0.0
        else:
            out[i] = math.copysign(np.inf, r)


@nb.njit(cache=True)
def sampson_sq_batch(M, x1, x2, scale, out):
    """scale × squared Sampson distance (``sampson_signed``) of x1, x2 (N, 2) under each M[m] (K, 3, 3) into
    out[m] (K, N)."""
    for m in range(M.shape[0]):
        row = out[m]
        sampson_signed(M[m], x1, x2, row)
        for i in range(row.shape[0]):
            v = row[i]
            row[i] = (v * v) * scale


# --- 7-point fundamental matrix -------------------------------------------------------------------------------------

F7_COINCIDENT = 1  # the points of one image coincide
F7_COLLINEAR = 2  # the points of one image lie on a line
F7_RANK_DEFICIENT = 3  # the 7 × 9 design matrix has rank < 7
F7_ALL_SINGULAR = 4  # every matrix of the pencil is singular


@nb.njit(cache=True)
def _scatter_collinear(a, b, c, tol):
    """Whether centred points with scatter matrix [[a, b], [b, c]] lie on a line: σ2/σ1 ≤ tol, i.e. λmin ≤ tol²·λmax
    from the closed-form eigenvalues (λmin = det / λmax: no cancellation)."""
    lam_max = 0.5 * (a + c) + math.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0))
    lam_min = (a * c - b * b) / lam_max if lam_max > 0.0 else 0.0
    return not lam_min > tol * tol * lam_max


@nb.njit(cache=True)
def _centroid(x):
    """Mean (cx, cy) of points x (N, 2), N ≥ 1."""
    cx = 0.0
    cy = 0.0
    for i in range(x.shape[0]):
        cx += x[i, 0]
        cy += x[i, 1]
    return cx / x.shape[0], cy / x.shape[0]


@nb.njit(cache=True)
def collinear(x, tol):
    """Whether points x (K, 2) lie on one line or coincide: σ2/σ1 of the centred points ≤ tol."""
    n = x.shape[0]
    cx, cy = _centroid(x)
    a = 0.0
    b = 0.0
    c = 0.0
    for i in range(n):
        dx = x[i, 0] - cx
        dy = x[i, 1] - cy
        a += dx * dx
        b += dx * dy
        c += dy * dy
    return _scatter_collinear(a, b, c, tol)


@nb.njit(cache=True)
def _hartley(x, coincident_tol, collinear_tol, T, xn):
    """Normalise x (N, 2) into xn (centroid 0, mean distance √2) with T (3, 3); returns a status code."""
    n = x.shape[0]
    cx, cy = _centroid(x)
    mean_dist = 0.0
    biggest = 1.0
    for i in range(n):
        mean_dist += math.hypot(x[i, 0] - cx, x[i, 1] - cy)
        biggest = max(biggest, abs(x[i, 0]), abs(x[i, 1]))
    mean_dist /= n
    if not mean_dist > coincident_tol * biggest:
        return F7_COINCIDENT
    s = math.sqrt(2.0) / mean_dist
    a = 0.0
    b = 0.0
    c = 0.0
    for i in range(n):
        xn[i, 0] = (x[i, 0] - cx) * s
        xn[i, 1] = (x[i, 1] - cy) * s
        a += xn[i, 0] * xn[i, 0]
        b += xn[i, 0] * xn[i, 1]
        c += xn[i, 1] * xn[i, 1]
    if _scatter_collinear(a, b, c, collinear_tol):
        return F7_COLLINEAR
    T[:, :] = 0.0
    T[0, 0] = s
    T[1, 1] = s
    T[0, 2] = -s * cx
    T[1, 2] = -s * cy
    T[2, 2] = 1.0
    return OK


@nb.njit(cache=True)
def _null_space_7x9(A, rank_tol, F1, F2):
    """Two vectors spanning the null space of A (7, 9), written as 3 × 3 matrices F1, F2 (row-major).

    Gaussian elimination with complete pivoting (A is overwritten) instead of an SVD: a Jacobi SVD of the 7 × 9
    matrix was most of the 7-point solver's cost, and any basis of the null space gives the same pencil of F.
    Returns False when the 7th pivot is below rank_tol times the first (rank < 7).
    """
    cols = np.arange(9)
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
        x = np.zeros(9)
        x[free] = 1.0
        for k in range(7):
            x[cols[k]] = -A[k, free] / A[k, cols[k]]
        norm = math.sqrt(np.sum(x * x))
        for q in range(9):
            out[q // 3, q % 3] = x[q] / norm
    return True


@nb.njit(cache=True)
def fundamental_7point(x1, x2, rank_tol, collinear_tol, coincident_tol, out):
    """F matrices (up to 3, in out (3, 3, 3)) through 7 correspondences x1, x2 (7, 2) (H&Z §11.1.2).

    Returns (status, count). Each F = T2ᵀ·M·T1 is scaled to ‖F‖_F = 1 with its largest-magnitude entry positive.
    """
    T1 = np.empty((3, 3))
    T2 = np.empty((3, 3))
    n1 = np.empty((7, 2))
    n2 = np.empty((7, 2))
    status = _hartley(x1, coincident_tol, collinear_tol, T1, n1)
    if status == OK:
        status = _hartley(x2, coincident_tol, collinear_tol, T2, n2)
    if status != OK:
        return status, 0
    A = np.empty((7, 9))
    for i in range(7):
        u1, v1, u2, v2 = n1[i, 0], n1[i, 1], n2[i, 0], n2[i, 1]
        A[i, 0], A[i, 1], A[i, 2] = u2 * u1, u2 * v1, u2
        A[i, 3], A[i, 4], A[i, 5] = v2 * u1, v2 * v1, v2
        A[i, 6], A[i, 7], A[i, 8] = u1, v1, 1.0
    F1 = np.empty((3, 3))
    F2 = np.empty((3, 3))
    if not _null_space_7x9(A, rank_tol, F1, F2):
        return F7_RANK_DEFICIENT, 0
    # The cubic det(α·F1 + (1 − α)·F2) through four samples; coefficients highest degree first.
    alphas = np.array([0.0, 1.0, -1.0, 2.0])
    vander = np.empty((4, 4))
    dets = np.empty((4, 1))
    for r in range(4):
        al = alphas[r]
        for p in range(4):
            vander[r, p] = al ** (3 - p)
        dets[r, 0] = det3(al * F1 + (1.0 - al) * F2)
    solve_in_place(vander, dets)
    coeffs = dets[:, 0].copy()
    scale = np.max(np.abs(coeffs))
    if not scale > 0.0:
        return F7_ALL_SINGULAR, 0
    candidates = np.empty((4, 3, 3))
    count = 0
    if abs(coeffs[0]) <= rank_tol * scale:  # a root at α = ∞: F1 − F2 is singular
        candidates[0] = F1 - F2
        count = 1
        coeffs[0] = 0.0
    roots = np.empty(3)
    nroots = polynomial_real_roots(coeffs, roots)
    for r in range(nroots):
        if count < 4:
            candidates[count] = roots[r] * F1 + (1.0 - roots[r]) * F2
            count += 1
    written = 0
    for k in range(min(count, 3)):
        F = T2.T @ candidates[k] @ T1
        norm = math.sqrt(np.sum(F * F))
        if not norm > 0.0:
            continue
        F /= norm
        big = 0
        for q in range(1, 9):
            if abs(F.flat[q]) > abs(F.flat[big]):
                big = q
        if F.flat[big] < 0.0:
            F = -F
        out[written] = F
        written += 1
    return OK, written


@nb.njit(cache=True)
def fundamental_7point_batch(x1, x2, samples, rank_tol, collinear_tol, coincident_tol, out, counts):
    """``fundamental_7point`` on each minimal sample s of indices samples (S, 7) into x1, x2 (N, 2): out[s]
    (3, 3, 3) and counts[s] (0 when the sample is degenerate)."""
    a = np.empty((7, 2))
    b = np.empty((7, 2))
    for s in range(samples.shape[0]):
        gather_rows(x1, x2, samples[s], a, b)
        _, counts[s] = fundamental_7point(a, b, rank_tol, collinear_tol, coincident_tol, out[s])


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


@nb.njit(cache=True)
def gather_rows(x1, x2, idx, a, b):
    """a, b = x1[idx], x2[idx] (K, 2) without allocating: a RANSAC sample of two point arrays (N, 2)."""
    for k in range(idx.shape[0]):
        i = idx[k]
        a[k, 0], a[k, 1] = x1[i, 0], x1[i, 1]
        b[k, 0], b[k, 1] = x2[i, 0], x2[i, 1]
