"""numba kernels of absolute pose: reprojection scoring and Levenberg–Marquardt pose refinement.

Both take the camera as its general parameters g (8,) = fx, fy, cx, cy, k1, k2, p1, p2 (every camera model maps
onto them, see ``raybundle.camera.models``) and project with ``raybundle.camera._kernels.project_general``, so
distortion is handled exactly. The Python wrappers in ``pnp.py`` and ``absolute_pose.py`` validate the inputs.
RANSAC scores thousands of hypotheses and LO refines many of them; at N ≈ 1000 points numpy's per-call overhead
was 20–50 times the arithmetic.
"""

import math

import numba as nb
import numpy as np

from raybundle.camera._kernels import project_general, project_uv
from raybundle.geometry._linalg_kernels import solve_in_place
from raybundle.geometry._p3p_kernels import p3p

# refine_pose_lm status codes, in the order ``refine_pose`` reports them.
MAX_ITERATIONS = 0
GRADIENT_TOLERANCE = 1
PARAMETER_TOLERANCE = 2
FUNCTION_TOLERANCE = 3
BAD_START = 4  # a point lies on the camera plane (depth 0) at the starting pose

_LM_DIAGONAL_MIN = 1e-6
_LM_DIAGONAL_MAX = 1e32
_SMALL_ANGLE = 1e-4


@nb.njit(cache=True)
def pose_squared_errors(g, R, t, X, uv, out):
    """Squared pixel errors (N,) of X (N, 3) under cam_from_world (R, t) against uv (N, 2); +inf where z ≤ 0."""
    pc = np.empty(3)
    proj = np.empty(2)
    for i in range(X.shape[0]):
        for k in range(3):
            pc[k] = R[k, 0] * X[i, 0] + R[k, 1] * X[i, 1] + R[k, 2] * X[i, 2] + t[k]
        if pc[2] <= 0.0 or not project_uv(g, pc, proj):
            out[i] = np.inf
            continue
        du = proj[0] - uv[i, 0]
        dv = proj[1] - uv[i, 1]
        out[i] = du * du + dv * dv


@nb.njit(cache=True)
def _normal_equations(g, focal_ratio, n_params, R, t, X, uv, H, grad):
    """Fill H = JᵀJ (n, n) and grad = Jᵀr (n,) and return the cost ½‖r‖²; inf when a point has z == 0.

    Parameters: δθ (left rotation update), δt, and with n_params = 7 the focal f, where (fx, fy) = f·focal_ratio.
    """
    H[:, :] = 0.0
    grad[:] = 0.0
    pc = np.empty(3)
    proj = np.empty(2)
    j_pc = np.empty((2, 3))
    j_g = np.empty((2, 8))
    J = np.empty((2, 7))
    cost = 0.0
    for i in range(X.shape[0]):
        for k in range(3):
            pc[k] = R[k, 0] * X[i, 0] + R[k, 1] * X[i, 1] + R[k, 2] * X[i, 2] + t[k]
        if not project_general(g, pc, proj, j_pc, j_g):
            return np.inf
        r0 = proj[0] - uv[i, 0]
        r1 = proj[1] - uv[i, 1]
        cost += 0.5 * (r0 * r0 + r1 * r1)
        q0, q1, q2 = pc[0] - t[0], pc[1] - t[1], pc[2] - t[2]  # R·X
        for r in range(2):
            # d pc / d δθ = −[R·X]×
            J[r, 0] = -j_pc[r, 1] * q2 + j_pc[r, 2] * q1
            J[r, 1] = j_pc[r, 0] * q2 - j_pc[r, 2] * q0
            J[r, 2] = -j_pc[r, 0] * q1 + j_pc[r, 1] * q0
            J[r, 3] = j_pc[r, 0]
            J[r, 4] = j_pc[r, 1]
            J[r, 5] = j_pc[r, 2]
        J[0, 6] = j_g[0, 0] * focal_ratio[0]
        J[1, 6] = j_g[1, 1] * focal_ratio[1]
        for a in range(n_params):
            grad[a] += J[0, a] * r0 + J[1, a] * r1
            for b in range(a, n_params):
                H[a, b] += J[0, a] * J[0, b] + J[1, a] * J[1, b]
    for a in range(n_params):
        for b in range(a):
            H[a, b] = H[b, a]
    return cost


@nb.njit(cache=True)
def _rotate_left(w0, w1, w2, R, out):
    """out = exp([w]×)·R (Rodrigues, Taylor series below a small angle); out must not alias R.

    The rotation vector comes as three scalars and the products as loops: one signature for every caller, and
    none of numba's matrix-product or array-assignment machinery to compile.
    """
    theta = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    t2 = theta * theta
    if theta < _SMALL_ANGLE:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        a = math.sin(theta) / theta
        h = math.sin(0.5 * theta) / (0.5 * theta)
        b = 0.5 * h * h
    K = np.empty((3, 3))
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -w2, w1
    K[1, 0], K[1, 1], K[1, 2] = w2, 0.0, -w0
    K[2, 0], K[2, 1], K[2, 2] = -w1, w0, 0.0
    E = np.empty((3, 3))  # I + a·K + b·K²
    for i in range(3):
        for j in range(3):
            kk = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            E[i, j] = (1.0 if i == j else 0.0) + a * K[i, j] + b * kk
    for i in range(3):
        for j in range(3):
            out[i, j] = E[i, 0] * R[0, j] + E[i, 1] * R[1, j] + E[i, 2] * R[2, j]


@nb.njit(cache=True)
def refine_pose_lm(g0, focal_ratio, refine_focal, X, uv, R, t, options, info):
    """Levenberg–Marquardt on the reprojection error; overwrites R (3, 3), t (3,) with the refined pose.

    g0 (8,) general camera parameters at the start; focal_ratio (2,) = (fx, fy) / f at the start;
    refine_focal: also refine f. options (6,) = max_num_iterations, function_tolerance, gradient_tolerance,
    parameter_tolerance, initial_damping, min_relative_decrease. info (5,) receives the final f, the initial
    and final cost ½‖r‖², the iterations run and the status code. Nielsen's damping schedule on the Marquardt
    diagonal, as in ``raybundle.geometry.triangulation.refine_points``.
    """
    n = 7 if refine_focal else 6
    max_iter = math.floor(options[0])  # int() would compile numba's generic int() (~0.6 s); equal for counts ≥ 0
    ftol, gtol, ptol, lam, min_decrease = options[1], options[2], options[3], options[4], options[5]
    g = np.empty(8)
    for k in range(8):
        g[k] = g0[k]
    f = g0[0] / focal_ratio[0] if refine_focal else 0.0
    H = np.empty((7, 7))
    grad = np.empty(7)
    H_new = np.empty((7, 7))
    grad_new = np.empty(7)
    A = np.empty((n, n))
    step = np.empty((n, 1))
    R_new = np.empty((3, 3))
    t_new = np.empty(3)
    cost = _normal_equations(g, focal_ratio, n, R, t, X, uv, H, grad)
    info[1] = cost
    if not math.isfinite(cost):
        info[0], info[2], info[3], info[4] = f, cost, 0, BAD_START
        return
    nu = 2.0
    status = MAX_ITERATIONS
    it = 0
    while it < max_iter:
        gmax = 0.0
        for a in range(n):
            gmax = max(gmax, abs(grad[a]))
        if gmax <= gtol:
            status = GRADIENT_TOLERANCE
            break
        it += 1
        for a in range(n):
            for b in range(n):
                A[a, b] = H[a, b]
            A[a, a] += lam * min(max(H[a, a], _LM_DIAGONAL_MIN), _LM_DIAGONAL_MAX)
            step[a, 0] = -grad[a]
        if not solve_in_place(A, step):
            lam *= nu
            nu *= 2.0
            continue
        step_sq = 0.0
        for a in range(n):
            step_sq += step[a, 0] * step[a, 0]
        # ‖x‖ over (rotation vector, t, f): the rotation vector's norm is the rotation angle.
        cos_angle = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
        x_sq = math.acos(cos_angle) ** 2 + t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + f * f
        if math.sqrt(step_sq) <= ptol * (math.sqrt(x_sq) + ptol):
            status = PARAMETER_TOLERANCE
            break
        _rotate_left(step[0, 0], step[1, 0], step[2, 0], R, R_new)
        for k in range(3):
            t_new[k] = t[k] + step[3 + k, 0]
        f_new = f + step[6, 0] if refine_focal else f
        accepted = False
        rho = 0.0
        cost_new = np.inf
        if f_new > 0.0 or not refine_focal:
            if refine_focal:
                g[0] = f_new * focal_ratio[0]
                g[1] = f_new * focal_ratio[1]
            cost_new = _normal_equations(g, focal_ratio, n, R_new, t_new, X, uv, H_new, grad_new)
            predicted = 0.0
            for a in range(n):
                d = min(max(H[a, a], _LM_DIAGONAL_MIN), _LM_DIAGONAL_MAX)
                predicted += step[a, 0] * (lam * d * step[a, 0] - grad[a])
            predicted *= 0.5
            rho = (cost - cost_new) / predicted if predicted > 0.0 else -np.inf
            accepted = math.isfinite(cost_new) and rho > min_decrease
        if accepted:
            decrease = cost - cost_new
            for k in range(3):
                t[k] = t_new[k]
                for c in range(3):
                    R[k, c] = R_new[k, c]
            f = f_new
            cost = cost_new
            H, H_new = H_new, H
            grad, grad_new = grad_new, grad
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if decrease <= ftol * (cost + decrease):
                status = FUNCTION_TOLERANCE
                break
        else:
            if refine_focal:
                g[0] = f * focal_ratio[0]
                g[1] = f * focal_ratio[1]
            lam *= nu
            nu *= 2.0
    info[0], info[2], info[3], info[4] = f, cost, it, status


@nb.njit(cache=True)
def pose_squared_errors_batch(g, R, t, X, uv, out):
    """``pose_squared_errors`` of M poses R (M, 3, 3), t (M, 3): out (M, N)."""
    for m in range(R.shape[0]):
        pose_squared_errors(g, R[m], t[m], X, uv, out[m])


@nb.njit(cache=True)
def p3p_fourth_batch(X, bearings, uv, usable, samples, g, R_out, t_out, ok):
    """One pose per 4-point sample (B, 4): P3P on the first three correspondences, and of its poses the one whose
    reprojection of the fourth point is closest (finite only: in front of the camera). ok (B,) marks the samples
    that gave a pose; samples with an unusable bearing, degenerate geometry or no real solution give none."""
    R = np.empty((4, 3, 3))
    t = np.empty((4, 3))
    Xs = np.empty((3, 3))
    ys = np.empty((3, 3))
    err = np.empty(1)
    for b in range(samples.shape[0]):
        ok[b] = False
        s = samples[b]
        if not (usable[s[0]] and usable[s[1]] and usable[s[2]] and usable[s[3]]):
            continue
        for r in range(3):
            for k in range(3):
                Xs[r, k] = X[s[r], k]
                ys[r, k] = bearings[s[r], k]
        status, _, count = p3p(Xs, ys, R, t)
        if status != 0 or count == 0:
            continue
        best = np.inf
        for c in range(count):
            pose_squared_errors(g, R[c], t[c], X[s[3]:s[3] + 1], uv[s[3]:s[3] + 1], err)
            if err[0] < best:
                best = err[0]
                for r in range(3):
                    t_out[b, r] = t[c, r]
                    for k in range(3):
                        R_out[b, r, k] = R[c, r, k]
        ok[b] = math.isfinite(best)
