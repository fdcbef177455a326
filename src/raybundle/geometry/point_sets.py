"""Conditioning and degeneracy of point sets, shared by the estimators of F, E, H and the camera matrix.

- ``normalize_points``: Hartley's isotropic normalisation (Hartley & Zisserman, 2nd ed., §4.4.4): a similarity T
  moves the centroid to 0 and scales the mean distance from it to √k for points in k dimensions (√2 for image
  points), so that a DLT's design matrix is well conditioned.
- ``collinear``: whether 2-D points lie on one line (or coincide), so that they cannot determine F, E or H.

The numba kernels of RANSAC's minimal solvers have their own copy of each (``_point_set_kernels``: ``hartley``
and ``collinear``).
"""

from __future__ import annotations

import math

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError

__all__ = ["collinear", "normalize_points"]

# Points whose mean distance from their centroid is below this fraction of their magnitude (at least 1) coincide.
_COINCIDENT_TOL = 1e-12
# Points whose spread across their principal direction is below this fraction of the spread along it are collinear.
_COLLINEAR_TOL = 1e-9


def normalize_points(x, dim: int = 2, name: str = "x") -> tuple[np.ndarray, np.ndarray]:
    """Hartley normalisation: x (N, dim) -> (x_normalized (N, dim), T (dim + 1, dim + 1)).

    T = [[s·I, −s·c], [0, 1]] moves the centroid c to the origin and scales the mean distance from it to √dim;
    x_normalized = (T·[x, 1]ᵀ)ᵀ[:, :dim]. name labels the errors. Raises ValueError for another shape, N = 0 or
    non-finite values and DegenerateConfigurationError when all points coincide: their mean distance from the
    centroid is at most 1e-12·max(1, largest |coordinate|).
    """
    pts = as_array(name, x, (None, dim))
    if len(pts) == 0:
        raise ValueError(f"{name} is empty: normalisation needs at least one point")
    centroid = pts.mean(axis=0)
    centred = pts - centroid
    mean_dist = float(np.mean(np.linalg.norm(centred, axis=1)))
    if not mean_dist > _COINCIDENT_TOL * max(1.0, float(np.max(np.abs(pts)))):
        raise DegenerateConfigurationError(f"{name}: all points coincide, so no normalising scale exists")
    s = math.sqrt(dim) / mean_dist
    T = np.eye(dim + 1)
    T[:dim, :dim] *= s
    T[:dim, dim] = -s * centroid
    return centred * s, T


def collinear(x, tol: float = _COLLINEAR_TOL) -> bool:
    """Whether points x (K ≥ 1, 2) lie on one line or coincide: σ2 ≤ tol·σ1 for the singular values of the
    centred points. Raises ValueError for another shape, K = 0 or non-finite values.
    """
    pts = as_array("x", x, (None, 2))
    if len(pts) == 0:
        raise ValueError("x is empty: collinearity needs at least one point")
    # The SVD of the points, not the eigenvalues of their scatter matrix: squaring the spread would lose σ2/σ1
    # below √ε ≈ 1.5e-8, above the default tolerance.
    s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    return len(s) < 2 or bool(s[1] <= tol * s[0])
