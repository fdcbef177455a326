"""numba kernels of the small dense linear algebra that the minimal solvers share, written out for the tiny fixed
sizes involved, where LAPACK's call overhead dominates.

One-sided Jacobi SVD (Hestenes 1958; Demmel & Veselić 1992) and, for wide matrices, a Householder QR first;
the rotation nearest to a 3 × 3 matrix; the Francis double-shift QR iteration for the eigenvalues of a Hessenberg
matrix (Martin, Peters & Wilkinson, "The QR algorithm for real Hessenberg matrices", Numer. Math. 14, 1970 —
EISPACK ``hqr``) and the real roots of a polynomial from its companion matrix; the real roots of a polynomial by a
Sturm chain (for the 5-point problem's degree 10, where it is several times cheaper); Gaussian elimination with
partial pivoting. Callers: ``_fivepoint_kernels``, ``_p3p_kernels``,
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
def transpose(A):
    """Aᵀ (m, n) of A (n, m) as a new C-contiguous array; explicit loops, which numba compiles several times faster
    than A.T + ascontiguousarray."""
    At = np.empty((A.shape[1], A.shape[0]))
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            At[j, i] = A[i, j]
    return At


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
    Q, R = householder_qr(transpose(A))
    sr, Vr, _ = jacobi_svd(transpose(R))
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


# _cubic_real_roots leaves a cubic to the companion matrix when its discriminant is within this fraction of the
# size of its two terms (the count of real roots is then a matter of rounding), or when a complex pair comes so
# close to the real axis that numpy.roots's test would call it real.
_CUBIC_AMBIGUOUS = 1e-9
_REAL_IMAG = 1e-6
# ... or when a polished root leaves a residual above this fraction of the terms' magnitudes, or two roots lie
# within this relative distance of each other.
_BACKWARD_ERROR = 1e-12
_NEAR_DOUBLE = 1e-5


@nb.njit(cache=True)
def _cubic_newton(c0, c1, c2, c3, x):
    """x after two Newton steps on c0·x³ + c1·x² + c2·x + c3 (a step that leaves the finite numbers is not taken)."""
    for _ in range(2):
        f = ((c0 * x + c1) * x + c2) * x + c3
        df = (3.0 * c0 * x + 2.0 * c1) * x + c2
        if df == 0.0:
            break
        step = f / df
        if not math.isfinite(step):
            break
        x -= step
    return x


@nb.njit(cache=True)
def _cubic_real_roots(c0, c1, c2, c3, out):
    """The real roots of c0·x³ + c1·x² + c2·x + c3 (c0 ≠ 0) in closed form (Cardano for one real root, the
    trigonometric form for three), each polished by Newton's method: writes out, returns the count; 0 when the
    case is too close to call or the closed form too inaccurate (see _CUBIC_AMBIGUOUS), and the caller uses the
    companion matrix instead.

    About a tenth of the cost of the companion matrix's eigenvalues, which were a third of the 7-point solver's.
    """
    a = c1 / c0
    a3 = a / 3.0
    p3 = (c2 / c0 - a * a3) / 3.0  # p / 3 of the depressed cubic t³ + p·t + q, x = t − a/3
    h = 0.5 * (((2.0 * a3 * a3) - c2 / c0) * a3 + c3 / c0)  # q / 2
    t1 = h * h
    t2 = p3 * p3 * p3
    disc = t1 + t2
    if not (math.isfinite(disc) and abs(disc) > _CUBIC_AMBIGUOUS * (t1 + abs(t2))):
        return 0
    if disc > 0.0:
        # One real root u + v; u is the cube root without cancellation, v = −p/(3u).
        w = -h - math.sqrt(disc) if h >= 0.0 else -h + math.sqrt(disc)
        u = math.copysign(abs(w) ** (1.0 / 3.0), w)
        v = -p3 / u if u != 0.0 else 0.0
        re = -0.5 * (u + v) - a3
        im = 0.5 * math.sqrt(3.0) * abs(u - v)
        if im <= _REAL_IMAG * max(1.0, math.hypot(re, im)):
            return 0  # numpy.roots would call the complex pair real
        out[0] = _cubic_newton(c0, c1, c2, c3, u + v - a3)
        return 1 if _cubic_root_holds(c0, c1, c2, c3, out[0]) else 0
    # Three real roots: t_k = 2·√(−p/3)·cos(θ − 2πk/3), cos 3θ = −(q/2) / √(−(p/3)³).
    r = 2.0 * math.sqrt(-p3)
    theta = math.acos(min(1.0, max(-1.0, -h / math.sqrt(-t2)))) / 3.0
    for k in range(3):
        out[k] = _cubic_newton(c0, c1, c2, c3, r * math.cos(theta - 2.0 * math.pi * k / 3.0) - a3)
        if not _cubic_root_holds(c0, c1, c2, c3, out[k]):
            return 0
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if abs(out[i] - out[j]) <= _NEAR_DOUBLE * max(1.0, abs(out[i]), abs(out[j])):
            return 0  # a near-double root: ill-conditioned, numpy.roots may see a complex pair
    return 3


@nb.njit(cache=True)
def _cubic_root_holds(c0, c1, c2, c3, x):
    """Whether x is a root to rounding: the residual is small beside the sum of the terms' magnitudes (the closed
    form loses the small roots of a cubic whose leading coefficient is tiny beside the others)."""
    f = ((c0 * x + c1) * x + c2) * x + c3
    size = ((abs(c0) * abs(x) + abs(c1)) * abs(x) + abs(c2)) * abs(x) + abs(c3)
    return math.isfinite(f) and abs(f) <= _BACKWARD_ERROR * size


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
    # A cubic (the 7-point and P3P pencils) in closed form; 0 from it means too close to call (a real cubic always
    # has a real root), and the companion matrix decides as for any other degree.
    if deg == 3:
        count = _cubic_real_roots(c[first], c[first + 1], c[first + 2], c[first + 3], out)
    if deg > 0 and count == 0:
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


@nb.njit(cache=True)
def _horner(p, deg, x):
    value = p[0]
    for i in range(1, deg + 1):
        value = value * x + p[i]
    return value


@nb.njit(cache=True)
def _sign_changes(S, degrees, length, x):
    """Sign variations of the Sturm chain S[:length] (row k of degree degrees[k], highest power first) at x."""
    changes = 0
    last = 0.0
    for k in range(length):
        v = _horner(S[k], degrees[k], x)
        if v != 0.0:
            if last != 0.0 and (v > 0.0) != (last > 0.0):
                changes += 1
            last = v
    return changes


@nb.njit(cache=True)
def sturm_real_roots(c, out):
    """The distinct real roots of Σ c[i]·x^(deg − i) (highest power first; leading zeros lower the degree) by a
    Sturm chain, bisection to isolate each root and safeguarded Newton steps to polish it. Writes to out
    (≥ deg entries) in ascending order, returns the count.

    For the degree-10 polynomial of the 5-point problem at RANSAC's call rates: a few thousand floating-point
    operations where the eigenvalues of the companion matrix (``polynomial_real_roots``) cost several times more,
    and complex roots are never computed.
    """
    n_all = c.shape[0]
    first = 0
    while first < n_all and c[first] == 0.0:
        first += 1
    deg = n_all - 1 - first
    if deg <= 0:
        return 0
    S = np.zeros((deg + 1, deg + 1))
    degrees = np.zeros(deg + 1, dtype=np.int64)
    lead = c[first]
    bound = 0.0
    for i in range(deg + 1):
        S[0, i] = c[first + i] / lead
        if i > 0:
            bound = max(bound, abs(S[0, i]))
    bound += 1.0  # Cauchy's bound: every root lies in (−bound, bound)
    degrees[0] = deg
    for i in range(deg):
        S[1, i] = (deg - i) * S[0, i]
    degrees[1] = deg - 1
    length = 2
    r = np.empty(deg + 1)
    while degrees[length - 1] > 0:
        a, b = S[length - 2], S[length - 1]
        da, db = degrees[length - 2], degrees[length - 1]
        scale = 0.0
        for i in range(da + 1):
            r[i] = a[i]
            scale = max(scale, abs(a[i]))
        for i in range(da - db + 1):
            q = r[i] / b[0]
            for j in range(db + 1):
                r[i + j] -= q * b[j]
        # The remainder is r[da − db + 1 … da]; leading entries lost to cancellation count as zero.
        start = da - db + 1
        while start <= da and abs(r[start]) <= 1e-13 * scale:
            start += 1
        if start > da:
            break  # a multiple root: the chain ends at the greatest common divisor, which counts distinct roots
        norm = abs(r[start])
        d = da - start
        for i in range(d + 1):
            S[length, i] = -r[start + i] / norm  # a positive factor keeps the sign variations
        degrees[length] = d
        length += 1
    lo = np.empty(64)
    hi = np.empty(64)
    v_lo = np.empty(64, dtype=np.int64)
    v_hi = np.empty(64, dtype=np.int64)
    lo[0], hi[0] = -bound, bound
    v_lo[0] = _sign_changes(S, degrees, length, -bound)
    v_hi[0] = _sign_changes(S, degrees, length, bound)
    top = 1
    count = 0
    p = S[0]
    # Rounding can make the sign variations non-monotone (a sub-interval with a negative count, its sibling with
    # more than the total): never write more roots than the degree allows or out can hold.
    cap = min(deg, out.shape[0])
    while top > 0 and count < cap:
        top -= 1
        a, b, va, vb = lo[top], hi[top], v_lo[top], v_hi[top]
        roots = va - vb
        if roots <= 0:
            continue
        if roots == 1 or b - a <= 1e-14 * bound or top >= 62:
            out[count] = _polish_root(p, deg, a, b)
            count += 1
            continue
        mid = 0.5 * (a + b)
        vm = _sign_changes(S, degrees, length, mid)
        # The right half first onto the stack, so that roots come out in ascending order.
        lo[top], hi[top], v_lo[top], v_hi[top] = mid, b, vm, vb
        lo[top + 1], hi[top + 1], v_lo[top + 1], v_hi[top + 1] = a, mid, va, vm
        top += 2
    return count


@nb.njit(cache=True)
def _polish_root(p, deg, a, b):
    """The root of p (degree deg, highest power first) in [a, b], where p changes sign: Newton steps, or a
    bisection where a step would leave the bracket or shrink it by less than half (far from its roots a
    degree-10 polynomial pulls Newton in by only a tenth a step; Numerical Recipes' rtsafe)."""
    fa = _horner(p, deg, a)
    fb = _horner(p, deg, b)
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    x = 0.5 * (a + b)
    dx_old = b - a
    dx = dx_old
    for _ in range(200):
        f = p[0]
        df = 0.0
        for i in range(1, deg + 1):
            df = df * x + f
            f = f * x + p[i]
        if f == 0.0:
            return x
        if (f > 0.0) == (fa > 0.0):
            a = x
        else:
            b = x
        newton_leaves = ((x - b) * df - f) * ((x - a) * df - f) > 0.0
        if df == 0.0 or newton_leaves or abs(2.0 * f) > abs(dx_old * df):
            dx_old = dx
            dx = 0.5 * (b - a)
            x = a + dx
        else:
            dx_old = dx
            dx = f / df
            x -= dx
        if abs(dx) <= 4e-16 * max(1.0, abs(x)):
            return x
    return x
