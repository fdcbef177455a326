"""numba kernels of the small dense linear algebra that the minimal solvers share, written out for the tiny fixed
sizes involved, where LAPACK's call overhead dominates.

One-sided Jacobi SVD (Hestenes 1958; Demmel & Veselić 1992) and, for wide matrices, a Householder QR first;
the rotation nearest to a 3 × 3 matrix; Householder reduction to Hessenberg form followed by the Francis
double-shift QR iteration for real eigenvalues (Martin, Peters & Wilkinson, "The QR algorithm for real Hessenberg
matrices", Numer. Math. 14, 1970 — EISPACK ``hqr``), null vectors and the real roots of a polynomial from them;
Gaussian elimination with partial or complete pivoting. Callers: ``_fivepoint_kernels``, ``_p3p_kernels``,
``_sevenpoint_kernels``, ``_homography_kernels``, ``_essential_kernels``, ``_pose_kernels``.
"""

import math

import numba as nb
import numpy as np

_EPS = 2.220446049250313e-16


@nb.njit(cache=True)
def jacobi_svd(A):
    """One-sided Jacobi SVD of A (n, m), n ≥ m: singular values s (m,) in descending order and V (m, m) with the right
    singular vectors as columns, and W = A·V (n, m), whose column j is s_j times the left singular vector."""
    n, m = A.shape
    # Copies, the identity and the final permutation are explicit loops: numba compiles them several times faster
    # than A.copy(), np.eye, np.argsort and fancy indexing, and this kernel is compiled on every fresh install.
    W = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            W[i, j] = A[i, j]
    V = np.zeros((m, m))
    for j in range(m):
        V[j, j] = 1.0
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
    order = np.empty(m, dtype=np.int64)  # descending norms; insertion sort keeps ties in column order
    for j in range(m):
        k = j
        while k > 0 and norms[order[k - 1]] < norms[j]:
            order[k] = order[k - 1]
            k -= 1
        order[k] = j
    s_sorted = np.empty(m)
    V_sorted = np.empty((m, m))
    W_sorted = np.empty((n, m))
    for j in range(m):
        o = order[j]
        s_sorted[j] = norms[o]
        for i in range(m):
            V_sorted[i, j] = V[i, o]
        for i in range(n):
            W_sorted[i, j] = W[i, o]
    return s_sorted, V_sorted, W_sorted


@nb.njit(cache=True)
def householder_step(R, k, m, n, v):
    """Reflect rows k..m−1 of R (≥ m, ≥ n) in place so that column k is zero below the diagonal, columns k..n−1
    changing; v[k:m] receives the reflector. Returns 2 / vᵀv, or 0.0 when the column is zero there already (no
    reflection)."""
    alpha = 0.0
    for i in range(k, m):
        alpha += R[i, k] * R[i, k]
    alpha = math.sqrt(alpha)
    if alpha == 0.0:
        return 0.0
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
    return scale


@nb.njit(cache=True)
def householder_qr(A):
    """A (m, n), m ≥ n, as Q·R by Householder reflections: Q (m, m) orthogonal, R (n, n) upper triangular."""
    m, n = A.shape
    R = np.empty((m, n))
    Q = np.zeros((m, m))
    for i in range(m):
        Q[i, i] = 1.0
        for j in range(n):
            R[i, j] = A[i, j]
    v = np.empty(m)
    for k in range(n):
        scale = householder_step(R, k, m, n, v)
        if scale == 0.0:
            continue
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
    # Transposes by explicit loops: numba compiles them several times faster than A.T + ascontiguousarray.
    At = np.empty((m, n))
    for i in range(n):
        for j in range(m):
            At[j, i] = A[i, j]
    Q, R = householder_qr(At)
    Rt = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Rt[j, i] = R[i, j]
    sr, Vr, _ = jacobi_svd(Rt)
    s = np.zeros(m)
    for j in range(n):
        s[j] = sr[j]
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

