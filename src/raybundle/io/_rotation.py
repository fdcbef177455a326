"""Rotations read from files: check that a matrix written with few digits is a rounded rotation, then project it.

The projection itself is ``raybundle.geometry.rotation.nearest_rotation``; this module only adds the check that
a file's matrix is close enough to a rotation to be one, so that a garbled file is an error rather than a pose.
"""

from __future__ import annotations

import numpy as np

from raybundle.geometry.rotation import nearest_rotation

# How far a file's rotation (max |RᵀR − I|) may be from orthonormal before it is rejected rather than projected.
FILE_ROTATION_TOL = 1e-4


def rotation_from_file(M: np.ndarray, tol: float = FILE_ROTATION_TOL) -> np.ndarray:
    """The rotation (3, 3) nearest to M (3, 3), read from a file.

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
    return nearest_rotation(M)
