"""numba kernels of Lambda Twist P3P (Persson & Nordberg, ECCV 2018): the degenerate member of the conic pencil,
its two planes, the depths on them polished by Gauss–Newton, and the poses; ``p3p_batch`` solves many RANSAC
samples per call.

Inputs are validated by the Python wrappers in ``pnp.py``; the kernels report degenerate configurations by status
code. The symmetric 3 × 3 eigenproblem is solved by cyclic Jacobi.
"""

import math

import numba as nb
import numpy as np

from raybundle.geometry._linalg_kernels import det3, nearest_rotation, polynomial_real_roots, solve_in_place

# Status codes returned by p3p.
OK = 0
ZERO_BEARING = 1  # a bearing has zero length
COLLINEAR = 2  # the world points are collinear or coincide
PARALLEL = 3  # two bearings are parallel

# Gauss–Newton iterations polishing the depths.
_P3P_REFINE_ITERATIONS = 5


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
def _pair(k):
    """The indices (i, j) of the k-th pair of (0, 1), (0, 2), (1, 2)."""
    return (0 if k < 2 else 1), (1 if k == 0 else 2)


@nb.njit(cache=True)
def _refine_depths(lam, cosines, a):
    """Gauss–Newton on the distance constraints λi² + λj² − 2·c_ij·λi·λj = a_ij, keeping only improving steps."""
    r = np.empty(3)
    for k in range(3):
        i, j = _pair(k)
        r[k] = lam[i] * lam[i] + lam[j] * lam[j] - 2.0 * cosines[k] * lam[i] * lam[j] - a[k]
    cost = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    J = np.empty((3, 3))
    step = np.empty((3, 1))
    cand = np.empty(3)
    r_cand = np.empty(3)
    for _ in range(_P3P_REFINE_ITERATIONS):
        for k in range(3):
            i, j = _pair(k)
            for c in range(3):
                J[k, c] = 0.0
            J[k, i] = 2.0 * (lam[i] - cosines[k] * lam[j])
            J[k, j] = 2.0 * (lam[j] - cosines[k] * lam[i])
            step[k, 0] = r[k]
        if not solve_in_place(J, step):
            break
        for i in range(3):
            cand[i] = lam[i] - step[i, 0]
        for k in range(3):
            i, j = _pair(k)
            r_cand[k] = cand[i] * cand[i] + cand[j] * cand[j] - 2.0 * cosines[k] * cand[i] * cand[j] - a[k]
        cost_cand = r_cand[0] * r_cand[0] + r_cand[1] * r_cand[1] + r_cand[2] * r_cand[2]
        if not cost_cand < cost:
            break
        for i in range(3):
            lam[i] = cand[i]
            r[i] = r_cand[i]
        cost = cost_cand


# The kernels below are written with explicit loops over the tiny fixed sizes rather than numpy array expressions:
# numba types and lowers each array expression as a loop nest of its own, which made this file's kernels take
# about 35 CPU seconds to compile on first use; the loops compile several times faster and run no slower.


@nb.njit(cache=True)
def _cross_rows(A, p, q, B, r, out, o):
    """out[o] = A[p] × B[r] for rows of (·, 3) arrays."""
    out[o, 0] = A[p, 1] * B[r, 2] - A[p, 2] * B[r, 1]
    out[o, 1] = A[p, 2] * B[r, 0] - A[p, 0] * B[r, 2]
    out[o, 2] = A[p, 0] * B[r, 1] - A[p, 1] * B[r, 0]


@nb.njit(cache=True)
def _adjugate_trace(A, B):
    """tr(adj(A)·B) for 3 × 3 A, B: adj(A) has columns r1 × r2, r2 × r0, r0 × r1 of A's rows r0, r1, r2."""
    acc = 0.0
    col = np.empty((1, 3))
    for c in range(3):
        _cross_rows(A, (c + 1) % 3, 0, A, (c + 2) % 3, col, 0)
        acc += col[0, 0] * B[c, 0] + col[0, 1] * B[c, 1] + col[0, 2] * B[c, 2]
    return acc


@nb.njit(cache=True)
def _pencil_members(D1, D2, members):
    """Degenerate members D1 + γ·D2 (real γ, plus D2 itself when det D2 ≈ 0) into members (4, 3, 3); how many."""
    # det(D1 + γ·D2) = det D1 + γ·tr(adj(D1)·D2) + γ²·tr(adj(D2)·D1) + γ³·det D2 for 3 × 3 matrices.
    c = np.empty(4)
    c[0] = det3(D2)
    c[1] = _adjugate_trace(D2, D1)
    c[2] = _adjugate_trace(D1, D2)
    c[3] = det3(D1)
    largest = max(max(abs(c[0]), abs(c[1])), max(abs(c[2]), abs(c[3])))
    count = 0
    if abs(c[0]) <= 1e-12 * largest:
        for i in range(3):
            for j in range(3):
                members[0, i, j] = D2[i, j]
        count = 1
    roots = np.empty(3)
    for e in range(polynomial_real_roots(c, roots)):
        g = roots[e]
        for _ in range(3):  # Newton polish on the cubic
            dp = (3.0 * c[0] * g + 2.0 * c[1]) * g + c[2]
            if dp == 0.0:
                break
            g -= (((c[0] * g + c[1]) * g + c[2]) * g + c[3]) / dp
        for i in range(3):
            for j in range(3):
                members[count, i, j] = D1[i, j] + g * D2[i, j]
        count += 1
    return count


@nb.njit(cache=True)
def _split_planes(members, count, bases):
    """The two planes of the most clearly indefinite member D0 (a degenerate quadric) as orthonormal bases
    bases[plane] = (e0, m) (2, 2, 3). Returns False when every member is semi-definite (no real plane pair)."""
    best_score = -1.0
    w = np.empty(3)
    Ev = np.empty((3, 3))
    D = np.empty((3, 3))
    vec = np.empty((2, 3))  # row 0: e0; row 1: the combination of the other two eigenvectors
    m = np.empty((1, 3))
    for e in range(count):
        nrm = 0.0
        for i in range(3):
            for j in range(3):
                nrm += members[e, i, j] * members[e, i, j]
        nrm = math.sqrt(nrm)
        if not nrm > 0.0:
            continue
        for i in range(3):
            for j in range(3):
                D[i, j] = members[e, i, j] / nrm
        _symmetric_eig3(D, w, Ev)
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
        for i in range(3):
            vec[0, i] = Ev[i, k]
        for plane in range(2):
            sign = 1.0 if plane == 0 else -1.0
            for i in range(3):
                vec[1, i] = math.sqrt(w[sp]) * Ev[i, sp] - sign * math.sqrt(-w[sn]) * Ev[i, sn]
            _cross_rows(vec, 0, 0, vec, 1, m, 0)
            m_norm = math.sqrt(m[0, 0] * m[0, 0] + m[0, 1] * m[0, 1] + m[0, 2] * m[0, 2])
            for i in range(3):
                bases[plane, 0, i] = vec[0, i]
                bases[plane, 1, i] = m[0, i] / m_norm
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
                for i in range(3):
                    depths[count, i] = lam[i]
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
    for k in range(3):
        Xt[0, k] = X[0, k] - X[1, k]
        Xt[1, k] = X[0, k] - X[2, k]
        Pt[0, k] = P[0, k] - P[1, k]
        Pt[1, k] = P[0, k] - P[2, k]
    _cross_rows(Xt, 0, 0, Xt, 1, Xt, 2)
    _cross_rows(Pt, 0, 0, Pt, 1, Pt, 2)
    solve_in_place(Xt, Pt)  # Xtᵀ·Rᵀ = Ptᵀ; the caller has checked that X is not collinear
    Rt = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            Rt[i, k] = Pt[k, i]
    R = nearest_rotation(Rt)
    for i in range(3):
        acc = 0.0
        for k in range(3):
            R_out[i, k] = R[i, k]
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
    d = np.empty((3, 3))  # rows d12, d13, d12 × d13
    for k in range(3):
        d[0, k] = X[0, k] - X[1, k]
        d[1, k] = X[0, k] - X[2, k]
    _cross_rows(d, 0, 0, d, 1, d, 2)
    sq = np.zeros(3)
    for r in range(3):
        for k in range(3):
            sq[r] += d[r, k] * d[r, k]
    cn = math.sqrt(sq[2])
    if cn <= 1e-12 * math.sqrt(sq[0]) * math.sqrt(sq[1]) or cn == 0.0:
        return COLLINEAR, 0, 0
    cosines = np.empty(3)
    a = np.empty(3)
    Ms = np.zeros((3, 3, 3))  # Λᵀ·M_ij·Λ = λi² + λj² − 2·cos_ij·λi·λj = a_ij
    for k in range(3):
        i, j = _pair(k)
        cosines[k] = y[i, 0] * y[j, 0] + y[i, 1] * y[j, 1] + y[i, 2] * y[j, 2]
        a[k] = (X[i, 0] - X[j, 0]) ** 2 + (X[i, 1] - X[j, 1]) ** 2 + (X[i, 2] - X[j, 2]) ** 2
        if abs(cosines[k]) >= 1.0 - 1e-15:
            return PARALLEL, 0, 0
        Ms[k, i, i] = 1.0
        Ms[k, j, j] = 1.0
        Ms[k, i, j] = -cosines[k]
        Ms[k, j, i] = -cosines[k]
    D1 = np.empty((3, 3))
    D2 = np.empty((3, 3))
    M_sum = np.empty((3, 3))
    n1 = 0.0
    n2 = 0.0
    for i in range(3):
        for j in range(3):
            D1[i, j] = a[2] * Ms[0, i, j] - a[0] * Ms[2, i, j]
            D2[i, j] = a[2] * Ms[1, i, j] - a[1] * Ms[2, i, j]
            M_sum[i, j] = Ms[0, i, j] + Ms[1, i, j] + Ms[2, i, j]
            n1 += D1[i, j] * D1[i, j]
            n2 += D2[i, j] * D2[i, j]
    n1 = math.sqrt(n1)
    n2 = math.sqrt(n2)
    for i in range(3):
        for j in range(3):
            D1[i, j] /= n1
            D2[i, j] /= n2
    members = np.empty((4, 3, 3))
    bases = np.empty((2, 2, 3))
    if not _split_planes(members, _pencil_members(D1, D2, members), bases):
        return OK, 0, 0
    depths = np.empty((4, 3))
    count = _plane_depths(bases, D2, M_sum, cosines, a, depths)
    for o in range(count):
        _pose_from_depths(X, y, depths[o], R_out[o], t_out[o])
    return OK, 0, count


@nb.njit(cache=True)
def p3p_batch(X, bearings, R_out, t_out, counts):
    """``p3p`` on each sample s of X, bearings (S, 3, 3) into R_out[s] (4, 3, 3), t_out[s] (4, 3) and counts[s]
    (0 when the sample is degenerate)."""
    for s in range(X.shape[0]):
        _, _, counts[s] = p3p(X[s], bearings[s], R_out[s], t_out[s])

