"""numba kernels of the Sampson distance (H&Z eq. 11.9) of correspondences under F, or E on normalised
coordinates: signed for one model, squared and scaled for many (see ``raybundle.robust.ransac.BatchEstimator``).

RANSAC scores thousands of models; ``epipolar.py`` and the essential-matrix refinement (``_essential_kernels``)
call these.
"""

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _sampson_terms(m00, m01, m02, m10, m11, m12, m20, m21, m22, a0, a1, b0, b1):
    """(r, den) of one correspondence (a0, a1) ↔ (b0, b1) under M: r = x2ᵀ·M·x1 and den = l2₀² + l2₁² + l1₀² + l1₁²
    with l2 = M·x1, l1 = Mᵀ·x2; M's entries come as scalars, which the callers hold in locals (stores to their
    outputs could alias M, which would make every point reload all nine)."""
    l20 = m00 * a0 + m01 * a1 + m02
    l21 = m10 * a0 + m11 * a1 + m12
    l22 = m20 * a0 + m21 * a1 + m22
    l10 = m00 * b0 + m10 * b1 + m20
    l11 = m01 * b0 + m11 * b1 + m21
    return b0 * l20 + b1 * l21 + l22, l20 * l20 + l21 * l21 + l10 * l10 + l11 * l11


@nb.njit(cache=True)
def sampson_signed(M, x1, x2, out):
    """Signed Sampson distance (N,) of x1, x2 (N, 2) under M (3, 3) (F, or E on normalised coordinates).

    (x2ᵀ·M·x1) / sqrt(l2₀² + l2₁² + l1₀² + l1₁²) with l2 = M·x1, l1 = Mᵀ·x2; 0/0 gives 0 and x/0 gives ±inf.
    Its square is the squared Sampson distance that RANSAC scores; the sign lets least squares refine with it.
    """
    m00, m01, m02 = M[0, 0], M[0, 1], M[0, 2]
    m10, m11, m12 = M[1, 0], M[1, 1], M[1, 2]
    m20, m21, m22 = M[2, 0], M[2, 1], M[2, 2]
    for i in range(x1.shape[0]):
        r, den = _sampson_terms(m00, m01, m02, m10, m11, m12, m20, m21, m22, x1[i, 0], x1[i, 1], x2[i, 0], x2[i, 1])
        if den > 0.0:
            out[i] = r / math.sqrt(den)
        elif r == 0.0:
            out[i] = 0.0
        else:
            out[i] = math.copysign(np.inf, r)


@nb.njit(cache=True)
def sampson_sq_batch(M, x1, x2, scale, out):
    """scale × squared Sampson distance (``sampson_signed``, squared) of x1, x2 (N, 2) under each M[m] (K, 3, 3)
    into out[m] (K, N).

    RANSAC's scoring, a fifth of two-view verification: r²/den needs no square root."""
    for m in range(M.shape[0]):
        m00, m01, m02 = M[m, 0, 0], M[m, 0, 1], M[m, 0, 2]
        m10, m11, m12 = M[m, 1, 0], M[m, 1, 1], M[m, 1, 2]
        m20, m21, m22 = M[m, 2, 0], M[m, 2, 1], M[m, 2, 2]
        for i in range(x1.shape[0]):
            r, den = _sampson_terms(m00, m01, m02, m10, m11, m12, m20, m21, m22,
                                    x1[i, 0], x1[i, 1], x2[i, 0], x2[i, 1])
            if den > 0.0:
                out[m, i] = (r * r / den) * scale
            elif r == 0.0:
                out[m, i] = 0.0
            else:
                out[m, i] = np.inf
