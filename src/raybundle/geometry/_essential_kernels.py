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
    _rotate_left(p[:3], R0, R)
    t = t0 + p[3] * basis[0] + p[4] * basis[1]
    t = t / math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
    S = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    E[:, :] = S @ R


@nb.njit(cache=True)
def refine_essential(R0, t0, basis, y1, y2, max_iterations, function_tolerance, E_out):
    """Refine E = [t0]×·R0 on normalised correspondences y1, y2 (K, 2); writes E_out and returns the iterations,
    or −1 when a residual is not finite at the start."""
    n = y1.shape[0]
    p = np.zeros(5)
    E = np.empty((3, 3))
    r = np.empty(n)
    r_try = np.empty(n)
    J = np.empty((n, 5))
    _essential(p, R0, t0, basis, E)
    sampson_signed(E, y1, y2, r)
    cost = 0.5 * np.sum(r * r)
    if not np.isfinite(cost):
        return -1
    lam = 1e-3
    decrease = 0.0
    it = 0
    while it < max_iterations:
        it += 1
        for k in range(5):
            q = p.copy()
            q[k] += _STEP
            _essential(q, R0, t0, basis, E)
            sampson_signed(E, y1, y2, r_try)
            for i in range(n):
                J[i, k] = (r_try[i] - r[i]) / _STEP
        H = J.T @ J
        g = J.T @ r
        accepted = False
        for _ in range(10):  # raise the damping until a step lowers the cost
            A = H.copy()
            for k in range(5):
                A[k, k] += lam * max(H[k, k], 1e-12)
            step = -g.reshape(5, 1).copy()
            if not solve_in_place(A, step):
                lam *= 10.0
                continue
            q = p + step[:, 0]
            _essential(q, R0, t0, basis, E)
            sampson_signed(E, y1, y2, r_try)
            cost_try = 0.5 * np.sum(r_try * r_try)
            if np.isfinite(cost_try) and cost_try < cost:
                decrease = cost - cost_try
                p = q
                r[:] = r_try
                cost = cost_try
                lam = max(lam * 0.3, 1e-12)
                accepted = True
                break
            lam *= 10.0
        if not accepted or decrease <= function_tolerance * (cost + decrease):
            break
    _essential(p, R0, t0, basis, E_out)
    return it
