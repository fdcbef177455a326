"""numba kernel of the essential matrix's non-linear refinement: Levenberg–Marquardt on the signed Sampson
distance over the 5-dof pose, E = [t]×·R with R ← exp([ω]×)·R0 and t = normalise(t0 + B·δ) (B (2, 3) spans the
plane orthogonal to t0).

RANSAC refines every new best E; scipy's least_squares spent ~95 % of its time in Python around ~5 µs of
arithmetic per residual evaluation, so the whole loop runs here. The Jacobian is by forward differences (the
analytic one of the Sampson distance is long and this costs 6 residual evaluations per iteration).
"""

import math

import numba as nb
import numpy as np

from raybundle.geometry._linalg_kernels import solve_in_place
from raybundle.geometry._pose_kernels import _rotate_left
from raybundle.geometry._sampson_kernels import sampson_signed

_STEP = 1e-7  # forward-difference step in the tangent parameters (radians, and units of ‖t‖ = 1)


@nb.njit(cache=True)
def _essential(p, R0, t0, basis, E):
    """E (3, 3) of the pose parameters p (5,)."""
    R = np.empty((3, 3))
    _rotate_left(p[0], p[1], p[2], R0, R)
    t = np.empty(3)
    for k in range(3):
        t[k] = t0[k] + p[3] * basis[0, k] + p[4] * basis[1, k]
    norm = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
    for k in range(3):
        t[k] = t[k] / norm
    S = np.empty((3, 3))  # [t]×
    S[0, 0], S[0, 1], S[0, 2] = 0.0, -t[2], t[1]
    S[1, 0], S[1, 1], S[1, 2] = t[2], 0.0, -t[0]
    S[2, 0], S[2, 1], S[2, 2] = -t[1], t[0], 0.0
    for i in range(3):
        for j in range(3):
            E[i, j] = S[i, 0] * R[0, j] + S[i, 1] * R[1, j] + S[i, 2] * R[2, j]


@nb.njit(cache=True)
def _half_sum_sq(r):
    """0.5·Σ r², summed in order."""
    acc = 0.0
    for i in range(r.shape[0]):
        acc += r[i] * r[i]
    return 0.5 * acc


@nb.njit(cache=True)
def refine_essential(R0, t0, basis, y1, y2, max_iterations, function_tolerance, E_out):
    """Refine E = [t0]×·R0 on normalised correspondences y1, y2 (K, 2); writes E_out and returns the iterations,
    or −1 when a residual is not finite at the start.

    Products and copies are loops over preallocated arrays, which compile in a fraction of the time of numba's
    matrix product and array assignment.
    """
    n = y1.shape[0]
    p = np.zeros(5)
    q = np.empty(5)
    E = np.empty((3, 3))
    r = np.empty(n)
    r_try = np.empty(n)
    J = np.empty((n, 5))
    H = np.empty((5, 5))
    g = np.empty(5)
    A = np.empty((5, 5))
    step = np.empty((5, 1))
    _essential(p, R0, t0, basis, E)
    sampson_signed(E, y1, y2, r)
    cost = _half_sum_sq(r)
    if not math.isfinite(cost):
        return -1
    lam = 1e-3
    decrease = 0.0
    it = 0
    while it < max_iterations:
        it += 1
        for k in range(5):
            for a in range(5):
                q[a] = p[a]
            q[k] += _STEP
            _essential(q, R0, t0, basis, E)
            sampson_signed(E, y1, y2, r_try)
            for i in range(n):
                J[i, k] = (r_try[i] - r[i]) / _STEP
        # H = JᵀJ, g = Jᵀr
        for a in range(5):
            acc = 0.0
            for i in range(n):
                acc += J[i, a] * r[i]
            g[a] = acc
            for b in range(5):
                acc = 0.0
                for i in range(n):
                    acc += J[i, a] * J[i, b]
                H[a, b] = acc
        accepted = False
        for _ in range(10):  # raise the damping until a step lowers the cost
            for a in range(5):
                for b in range(5):
                    A[a, b] = H[a, b]
                A[a, a] += lam * max(H[a, a], 1e-12)
                step[a, 0] = -g[a]
            if not solve_in_place(A, step):
                lam *= 10.0
                continue
            for a in range(5):
                q[a] = p[a] + step[a, 0]
            _essential(q, R0, t0, basis, E)
            sampson_signed(E, y1, y2, r_try)
            cost_try = _half_sum_sq(r_try)
            if math.isfinite(cost_try) and cost_try < cost:
                decrease = cost - cost_try
                for a in range(5):
                    p[a] = q[a]
                for i in range(n):
                    r[i] = r_try[i]
                cost = cost_try
                lam = max(lam * 0.3, 1e-12)
                accepted = True
                break
            lam *= 10.0
        if not accepted or decrease <= function_tolerance * (cost + decrease):
            break
    _essential(p, R0, t0, basis, E_out)
    return it
