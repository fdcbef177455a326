"""numba kernels of homography RANSAC: the exact 4-point homography and the symmetric transfer error.

Verification fits a homography to every image pair, and on non-planar pairs RANSAC runs to its iteration cap; in
numpy each sample cost ~100 µs of call overhead (an 8 × 9 SVD, an inverse, a dozen temporaries), here ~2 µs.
The ``_batch`` variants run the same kernels over many RANSAC samples or models per call (see
``raybundle.robust.ransac.BatchEstimator``). Inputs are validated by the callers in ``two_view.py`` and
``homography.py``.
"""

import math

import numba as nb
import numpy as np

from raybundle.geometry._linalg_kernels import solve_in_place
from raybundle.geometry._point_set_kernels import gather_rows


@nb.njit(cache=True)
def _twice_area(a, b, c):
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


@nb.njit(cache=True)
def homography_4point(p, q, T1, T2_inv, min_area, H):
    """Exact H (3, 3) with q ~ Hn·p for 4 normalised correspondences p, q (4, 2), returned denormalised as
    T2⁻¹·Hn·T1 and scaled to H[2, 2] = 1. Returns False for a degenerate sample: three points of either image on
    one line (a triangle of twice-area below min_area), or a singular system.

    Hn is solved with h33 = 1 by Gaussian elimination: for normalised coordinates (centroid at the origin)
    h33 = 0 would need the centroid to map to infinity, which a sample of spread inliers does not do.
    """
    for pts in (p, q):
        for i, j, k in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
            if abs(_twice_area(pts[i], pts[j], pts[k])) < min_area:
                return False
    A = np.zeros((8, 8))
    b = np.zeros((8, 1))
    for n in range(4):
        x, y, u, v = p[n, 0], p[n, 1], q[n, 0], q[n, 1]
        r = 2 * n
        A[r, 0], A[r, 1], A[r, 2] = x, y, 1.0
        A[r, 6], A[r, 7] = -u * x, -u * y
        b[r, 0] = u
        A[r + 1, 3], A[r + 1, 4], A[r + 1, 5] = x, y, 1.0
        A[r + 1, 6], A[r + 1, 7] = -v * x, -v * y
        b[r + 1, 0] = v
    if not solve_in_place(A, b):
        return False
    Hn = np.empty((3, 3))
    for k in range(8):
        Hn[k // 3, k % 3] = b[k, 0]
    Hn[2, 2] = 1.0
    # M = T2⁻¹·Hn·T1 by loops: numba's matrix product and array expressions cost seconds to compile.
    P = np.empty((3, 3))
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            P[i, j] = T2_inv[i, 0] * Hn[0, j] + T2_inv[i, 1] * Hn[1, j] + T2_inv[i, 2] * Hn[2, j]
    norm_sq = 0.0
    for i in range(3):
        for j in range(3):
            m = P[i, 0] * T1[0, j] + P[i, 1] * T1[1, j] + P[i, 2] * T1[2, j]
            if not math.isfinite(m):
                return False
            M[i, j] = m
            norm_sq += m * m
    scale = M[2, 2] if abs(M[2, 2]) > 1e-10 * math.sqrt(norm_sq) else math.sqrt(norm_sq)
    for i in range(3):
        for j in range(3):
            H[i, j] = M[i, j] / scale
    return True


@nb.njit(cache=True)
def homography_4point_batch(n1, n2, samples, T1, T2_inv, min_area, H, ok):
    """``homography_4point`` on each minimal sample s of indices samples (S, 4) into the normalised points
    n1, n2 (N, 2): H[s] (3, 3) and ok[s] (False for a degenerate sample, H[s] then unset)."""
    p = np.empty((4, 2))
    q = np.empty((4, 2))
    for s in range(samples.shape[0]):
        gather_rows(n1, n2, samples[s], p, q)
        ok[s] = homography_4point(p, q, T1, T2_inv, min_area, H[s])


@nb.njit(cache=True)
def _inverse3(H, out):
    """out = H⁻¹ by the adjugate; False when det H == 0."""
    c00 = H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1]
    c01 = H[1, 2] * H[2, 0] - H[1, 0] * H[2, 2]
    c02 = H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0]
    det = H[0, 0] * c00 + H[0, 1] * c01 + H[0, 2] * c02
    if det == 0.0 or not np.isfinite(det):
        return False
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = (H[0, 2] * H[2, 1] - H[0, 1] * H[2, 2]) * inv
    out[1, 1] = (H[0, 0] * H[2, 2] - H[0, 2] * H[2, 0]) * inv
    out[2, 1] = (H[0, 1] * H[2, 0] - H[0, 0] * H[2, 1]) * inv
    out[0, 2] = (H[0, 1] * H[1, 2] - H[0, 2] * H[1, 1]) * inv
    out[1, 2] = (H[0, 2] * H[1, 0] - H[0, 0] * H[1, 2]) * inv
    out[2, 2] = (H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]) * inv
    return True


# error_model="numpy": a point mapped to infinity (w = 0) gives inf, not ZeroDivisionError.
@nb.njit(cache=True, error_model="numpy")
def _transfer_sq(M, a0, a1, b0, b1):
    w = M[2, 0] * a0 + M[2, 1] * a1 + M[2, 2]
    u = (M[0, 0] * a0 + M[0, 1] * a1 + M[0, 2]) / w
    v = (M[1, 0] * a0 + M[1, 1] * a1 + M[1, 2]) / w
    return (b0 - u) ** 2 + (b1 - v) ** 2


@nb.njit(cache=True, error_model="numpy")
def transfer_errors(H, x1, x2, symmetric, out):
    """Squared transfer errors (N,): ‖x2 − H·x1‖² (+ ‖x1 − H⁻¹·x2‖² when symmetric); inf where not finite.

    Returns False (out all inf) when symmetric and H is singular.
    """
    H_inv = np.empty((3, 3))
    if symmetric and not _inverse3(H, H_inv):
        out[:] = np.inf
        return False
    for i in range(x1.shape[0]):
        e = _transfer_sq(H, x1[i, 0], x1[i, 1], x2[i, 0], x2[i, 1])
        if symmetric:
            e += _transfer_sq(H_inv, x2[i, 0], x2[i, 1], x1[i, 0], x1[i, 1])
        out[i] = e if np.isfinite(e) else np.inf
    return True


@nb.njit(cache=True, error_model="numpy")
def transfer_errors_batch(H, x1, x2, symmetric, out):
    """``transfer_errors`` of each model H[m] (M, 3, 3) into out[m] (M, N)."""
    for m in range(H.shape[0]):
        transfer_errors(H[m], x1, x2, symmetric, out[m])
