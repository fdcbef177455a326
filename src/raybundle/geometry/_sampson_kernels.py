"""numba kernels of the Sampson distance (H&Z eq. 11.9) of correspondences under F, or E on normalised
coordinates: signed for one model, squared and scaled for many (see ``raybundle.robust.ransac.BatchEstimator``).

RANSAC scores thousands of models; ``epipolar.py`` and the essential-matrix refinement (``_essential_kernels``)
call these.
"""

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def sampson_signed(M, x1, x2, out):
    """Signed Sampson distance (N,) of x1, x2 (N, 2) under M (3, 3) (F, or E on normalised coordinates).

    (x2ᵀ·M·x1) / sqrt(l2₀² + l2₁² + l1₀² + l1₁²) with l2 = M·x1, l1 = Mᵀ·x2; 0/0 gives 0 and x/0 gives ±inf.
    Its square is the squared Sampson distance that RANSAC scores; the sign lets least squares refine with it.
    """
    for i in range(x1.shape[0]):
        a0, a1 = x1[i, 0], x1[i, 1]
        b0, b1 = x2[i, 0], x2[i, 1]
        l20 = M[0, 0] * a0 + M[0, 1] * a1 + M[0, 2]
        l21 = M[1, 0] * a0 + M[1, 1] * a1 + M[1, 2]
        l22 = M[2, 0] * a0 + M[2, 1] * a1 + M[2, 2]
        l10 = M[0, 0] * b0 + M[1, 0] * b1 + M[2, 0]
        l11 = M[0, 1] * b0 + M[1, 1] * b1 + M[2, 1]
        r = b0 * l20 + b1 * l21 + l22
        den = l20 * l20 + l21 * l21 + l10 * l10 + l11 * l11
        if den > 0.0:
            out[i] = r / math.sqrt(den)
        elif r == 0.0:
            out[i] = 0.0
        else:
            out[i] = math.copysign(np.inf, r)


@nb.njit(cache=True)
def sampson_sq_batch(M, x1, x2, scale, out):
    """scale × squared Sampson distance (``sampson_signed``) of x1, x2 (N, 2) under each M[m] (K, 3, 3) into
    out[m] (K, N)."""
    for m in range(M.shape[0]):
        row = out[m]
        sampson_signed(M[m], x1, x2, row)
        for i in range(row.shape[0]):
            v = row[i]
            row[i] = (v * v) * scale

