"""numba kernel of ``raybundle.geometry.triangulation.refine_points``: each point's Levenberg–Marquardt over its
own observations only.

The vectorised numpy form works on (views × points) arrays, and in an incremental model a batch of tracks spans
dozens of views of which each point is seen in three or four: on the 80 lego renders it spent 8 of the mapper's
49 s on the unobserved entries. The kernel walks each point's observations (a compressed list by point) and
takes the same steps, in the same order, as the numpy form did: per point the iterations are independent of the
other points, so the lockstep over all points there and the point-by-point loop here give the same result up to
the order of floating-point sums.

Inputs are validated by the caller; the kernel reports nothing but its outputs.
"""

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def _point_cost(M, p, views, xy, a, b, X, grad_out, H_out, want_derivatives):
    """0.5·Σ‖π(X) − x‖² over observations a … b − 1 of one point, inf when X is on or behind an observing view's
    image plane (not z > 0); with want_derivatives also JᵀJ (3, 3) into H_out and Jᵀr (3,) into grad_out."""
    cost = 0.0
    if want_derivatives:
        for i in range(3):
            grad_out[i] = 0.0
            for j in range(3):
                H_out[i, j] = 0.0
    behind = False
    for e in range(a, b):
        v = views[e]
        u0 = M[v, 0, 0] * X[0] + M[v, 0, 1] * X[1] + M[v, 0, 2] * X[2] + p[v, 0]
        u1 = M[v, 1, 0] * X[0] + M[v, 1, 1] * X[1] + M[v, 1, 2] * X[2] + p[v, 1]
        z = M[v, 2, 0] * X[0] + M[v, 2, 1] * X[1] + M[v, 2, 2] * X[2] + p[v, 2]
        if not z > 0.0:
            behind = True
        zz = z if z != 0.0 else np.nan
        px = u0 / zz
        py = u1 / zz
        r0 = px - xy[e, 0]
        r1 = py - xy[e, 1]
        cost += r0 * r0 + r1 * r1
        if want_derivatives:
            # d pixel / d X = (M[:2] − pixel ⊗ M[2]) / z, row by row as scalars (no allocation per observation)
            a0 = (M[v, 0, 0] - px * M[v, 2, 0]) / z
            a1 = (M[v, 0, 1] - px * M[v, 2, 1]) / z
            a2 = (M[v, 0, 2] - px * M[v, 2, 2]) / z
            b0 = (M[v, 1, 0] - py * M[v, 2, 0]) / z
            b1 = (M[v, 1, 1] - py * M[v, 2, 1]) / z
            b2 = (M[v, 1, 2] - py * M[v, 2, 2]) / z
            grad_out[0] += a0 * r0 + b0 * r1
            grad_out[1] += a1 * r0 + b1 * r1
            grad_out[2] += a2 * r0 + b2 * r1
            H_out[0, 0] += a0 * a0 + b0 * b0
            H_out[0, 1] += a0 * a1 + b0 * b1
            H_out[0, 2] += a0 * a2 + b0 * b2
            H_out[1, 1] += a1 * a1 + b1 * b1
            H_out[1, 2] += a1 * a2 + b1 * b2
            H_out[2, 2] += a2 * a2 + b2 * b2
    if want_derivatives:
        H_out[1, 0] = H_out[0, 1]
        H_out[2, 0] = H_out[0, 2]
        H_out[2, 1] = H_out[1, 2]
    if behind:
        return np.inf
    return 0.5 * cost


@nb.njit(cache=True, inline="always")
def _squared_error(M, p, views, xy, a, b, X):
    """Σ‖π(X) − x‖² over observations a … b − 1 (NaN where a depth is exactly 0; behind a view counts)."""
    total = 0.0
    for e in range(a, b):
        v = views[e]
        u0 = M[v, 0, 0] * X[0] + M[v, 0, 1] * X[1] + M[v, 0, 2] * X[2] + p[v, 0]
        u1 = M[v, 1, 0] * X[0] + M[v, 1, 1] * X[1] + M[v, 1, 2] * X[2] + p[v, 1]
        z = M[v, 2, 0] * X[0] + M[v, 2, 1] * X[1] + M[v, 2, 2] * X[2] + p[v, 2]
        zz = z if z != 0.0 else np.nan
        r0 = u0 / zz - xy[e, 0]
        r1 = u1 / zz - xy[e, 1]
        total += r0 * r0 + r1 * r1
    return total


@nb.njit(cache=True, error_model="numpy")
def refine_points_lm(M, p, starts, views, xy, X, max_iterations, initial_damping, gradient_tolerance,
                     parameter_tolerance, function_tolerance, min_relative_decrease, min_diagonal, max_diagonal,
                     initial_sq, final_sq, converged):
    """Refine each point X[n] (N, 3) in place over its observations starts[n] … starts[n + 1] − 1 (views (E,) into
    M (V, 3, 3), p (V, 3): homogeneous pixel M·X + p; xy (E, 2) observed pixels).

    A point with fewer than two observations, a non-finite coordinate or a depth not above 0 in an observing view
    is left as it is. Writes initial_sq, final_sq (N,): the sum of squared pixel errors before and after, and
    converged (N,) bool: a tolerance was met within max_iterations.
    """
    N = X.shape[0]
    H = np.empty((3, 3))
    g = np.empty(3)
    H_new = np.empty((3, 3))
    g_new = np.empty(3)
    A = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.empty(3)
    X_new = np.empty(3)
    D = np.empty(3)
    for n in range(N):
        a = starts[n]
        b = starts[n + 1]
        Xn = X[n]
        initial_sq[n] = _squared_error(M, p, views, xy, a, b, Xn)
        converged[n] = False
        finite = math.isfinite(Xn[0]) and math.isfinite(Xn[1]) and math.isfinite(Xn[2])
        if b - a < 2 or not finite:
            final_sq[n] = initial_sq[n]
            continue
        if not math.isfinite(_point_cost(M, p, views, xy, a, b, Xn, g, H, False)):
            final_sq[n] = initial_sq[n]
            continue
        lam = initial_damping
        nu = 2.0
        for _ in range(max_iterations):
            cost = _point_cost(M, p, views, xy, a, b, Xn, g, H, True)
            gmax = max(abs(g[0]), abs(g[1]), abs(g[2]))
            done_grad = gmax <= gradient_tolerance or cost == 0.0
            for i in range(3):
                D[i] = min(max(H[i, i], min_diagonal), max_diagonal)
            for i in range(3):
                for j in range(3):
                    A[i, j] = H[i, j]
                A[i, i] += lam * D[i]
                rhs[i] = -g[i]
            _solve3(A, rhs, step)
            step_norm = math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
            x_norm = math.sqrt(Xn[0] ** 2 + Xn[1] ** 2 + Xn[2] ** 2)
            done_step = step_norm <= parameter_tolerance * (x_norm + parameter_tolerance)
            for i in range(3):
                X_new[i] = Xn[i] + step[i]
            cost_new = _point_cost(M, p, views, xy, a, b, X_new, g_new, H_new, False)
            predicted = 0.0
            for i in range(3):
                predicted += step[i] * (lam * D[i] * step[i] - g[i])
            predicted *= 0.5
            rho = (cost - cost_new) / predicted
            accept = math.isfinite(cost_new) and cost_new < cost and rho > min_relative_decrease and not done_grad
            done_func = False
            if accept:
                for i in range(3):
                    Xn[i] = X_new[i]
                done_func = cost - cost_new <= function_tolerance * cost
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
            else:
                lam *= nu
                nu *= 2.0
            if done_grad or done_step or done_func:
                converged[n] = True
                break
        final_sq[n] = _squared_error(M, p, views, xy, a, b, Xn)


@nb.njit(cache=True, inline="always")
def _solve3(A, b, x):
    """x = A⁻¹·b for A (3, 3) by Gaussian elimination with partial pivoting (A and b are overwritten); NaN for a
    singular A."""
    for col in range(3):
        piv = col
        for r in range(col + 1, 3):
            if abs(A[r, col]) > abs(A[piv, col]):
                piv = r
        if A[piv, col] == 0.0:
            for i in range(3):
                x[i] = np.nan
            return
        if piv != col:
            for j in range(3):
                A[col, j], A[piv, j] = A[piv, j], A[col, j]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, 3):
            f = A[r, col] / A[col, col]
            for j in range(col, 3):
                A[r, j] -= f * A[col, j]
            b[r] -= f * b[col]
    for i in range(2, -1, -1):
        s = b[i]
        for j in range(i + 1, 3):
            s -= A[i, j] * x[j]
        x[i] = s / A[i, i]


@nb.njit(cache=True)
def widest_ray_angles(rays, ptr, angle):
    """Per point the largest angle between two of its unit rays: rays (M, 3) grouped by point, point n's rows
    ptr[n] … ptr[n + 1] − 1; angle (N,) out, in radians (0 for points with fewer than two rays).

    Of each point's pairs, the one with the smallest cosine (the first in order of row gap, then of first row,
    among equal cosines), and its angle as 2·atan2(‖a − b‖, ‖a + b‖), accurate near 0 and π. Σ L(L − 1)/2 pairs,
    without the arrays of pairs and the sort that the numpy form needed.
    """
    for n in range(ptr.shape[0] - 1):
        start = ptr[n]
        length = ptr[n + 1] - start
        angle[n] = 0.0
        if length < 2:
            continue
        best = np.inf
        i_best = start
        j_best = start + 1
        for k in range(1, length):
            for i in range(start, start + length - k):
                j = i + k
                c = rays[i, 0] * rays[j, 0] + rays[i, 1] * rays[j, 1] + rays[i, 2] * rays[j, 2]
                if c < best:
                    best = c
                    i_best = i
                    j_best = j
        d0 = rays[i_best, 0] - rays[j_best, 0]
        d1 = rays[i_best, 1] - rays[j_best, 1]
        d2 = rays[i_best, 2] - rays[j_best, 2]
        s0 = rays[i_best, 0] + rays[j_best, 0]
        s1 = rays[i_best, 1] + rays[j_best, 1]
        s2 = rays[i_best, 2] + rays[j_best, 2]
        angle[n] = 2.0 * math.atan2(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), math.sqrt(s0 * s0 + s1 * s1 + s2 * s2))
