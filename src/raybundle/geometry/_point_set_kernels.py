"""numba kernels on sets of 2-D points that the RANSAC solvers share: the collinearity test, Hartley normalisation
(centroid 0, mean distance √2; H&Z §4.4.4) and gathering a sample's rows.

``collinear`` and ``hartley`` decide from the closed-form eigenvalues of the 2 × 2 scatter matrix: an SVD per
RANSAC sample cost more than the 5-point solver. Their numpy counterparts, for input validated once, are
``raybundle.geometry.point_sets.collinear`` and ``normalize_points``.
"""

import math

import numba as nb

# hartley's status codes; the 7-point solver reports COINCIDENT and COLLINEAR as its own.
OK = 0
COINCIDENT = 1  # the points coincide
COLLINEAR = 2  # the points lie on one line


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
def hartley(x, coincident_tol, collinear_tol, T, xn):
    """Normalise x (N, 2) into xn (centroid 0, mean distance √2) with T (3, 3); returns OK, or COINCIDENT or
    COLLINEAR (T and xn then unset or partly set) when the points coincide or lie on a line."""
    n = x.shape[0]
    cx, cy = _centroid(x)
    mean_dist = 0.0
    biggest = 1.0
    for i in range(n):
        mean_dist += math.hypot(x[i, 0] - cx, x[i, 1] - cy)
        biggest = max(biggest, abs(x[i, 0]), abs(x[i, 1]))
    mean_dist /= n
    if not mean_dist > coincident_tol * biggest:
        return COINCIDENT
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
        return COLLINEAR
    T[:, :] = 0.0
    T[0, 0] = s
    T[1, 1] = s
    T[0, 2] = -s * cx
    T[1, 2] = -s * cy
    T[2, 2] = 1.0
    return OK


@nb.njit(cache=True)
def gather_rows(x1, x2, idx, a, b):
    """a, b = x1[idx], x2[idx] (K, 2) without allocating: a RANSAC sample of two point arrays (N, 2)."""
    for k in range(idx.shape[0]):
        i = idx[k]
        a[k, 0], a[k, 1] = x1[i, 0], x1[i, 1]
        b[k, 0], b[k, 1] = x2[i, 0], x2[i, 1]

