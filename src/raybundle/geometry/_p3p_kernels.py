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

