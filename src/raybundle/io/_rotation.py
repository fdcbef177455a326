"""Rotations read from files: the nearest rotation to a matrix written with few digits (float32, 6 decimals)."""

from __future__ import annotations

import numpy as np

# How far a file's rotation (max |RᵀR − I|) may be from orthonormal before it is rejected rather than projected.
FILE_ROTATION_TOL = 1e-4


def nearest_rotation(M: np.ndarray, tol: float = FILE_ROTATION_TOL) -> np.ndarray:
    """The rotation (3, 3) nearest to M (3, 3) in the Frobenius norm (U·Vᵀ of its SVD).

    Files round rotations to a few digits, so RᵀR strays from I by up to about 1e-6 (float32, 6 decimals),
    which is beyond ``Rigid3``'s check. Raises ValueError, saying how far off it is, when max |MᵀM − I| > tol
    or det M ≤ 0: then M is not a rounded rotation.
    """
    M = np.asarray(M, dtype=np.float64)
    err = float(np.max(np.abs(M.T @ M - np.eye(3))))
    if not err <= tol:
        raise ValueError(f"not a rotation: max |RᵀR − I| = {err:.3g} > {tol:g}")
    if not np.linalg.det(M) > 0:
        raise ValueError("not a rotation: determinant is negative (a reflection)")
    u, _, vt = np.linalg.svd(M)
    return u @ vt
