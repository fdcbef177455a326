"""Plane-to-plane homographies x2 ~ H·x1: estimation, transfer and its error.

``homography_dlt`` is the normalised direct linear transformation of Hartley & Zisserman, 2nd ed., Alg. 4.2: each
point set is moved by a similarity to centroid 0 and mean distance √2 (§4.4.4), the 2N × 9 system of eq. 4.3
(two rows of x2 × H·x1 = 0 per correspondence) is solved by SVD, and the result is denormalised,
H = T2⁻¹·H̃·T1. ``homography_transfer_error`` is the symmetric transfer error of H&Z eq. 4.7 (or the one-sided
transfer error of eq. 4.6), in squared pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _dlt_kernels, _homography_kernels
from raybundle.geometry.point_sets import _COINCIDENT_TOL, collinear, normalize_points

__all__ = [
    "HomographyOptions",
    "apply_homography",
    "homography_dlt",
    "homography_transfer_error",
    "isotropic_normalization",
]

# H is scaled so that H[2, 2] = 1 unless |H[2, 2]| is below this fraction of ‖H‖_F; then ‖H‖_F = 1.
_MIN_H22 = 1e-10
# apply/transfer treat H as singular when σ_min / σ_max of H falls below this.
_MIN_CONDITION = 1e-12


@dataclass
class HomographyOptions:
    """How ``homography_dlt`` recognises degenerate input.

    degeneracy_tolerance: three points of a minimal (4-point) sample are collinear when σ2/σ1 of the three
        (``point_sets.collinear``) is at most this; the linear system has no
        unique solution when its second-smallest singular value is below this fraction of the largest; and
        the estimate is singular when its σ_min / σ_max is below this (1e-8).
    """

    degeneracy_tolerance: float = 1e-8

    def check(self) -> None:
        """Raise ValueError for a bad tolerance."""
        if not (np.isfinite(self.degeneracy_tolerance) and self.degeneracy_tolerance >= 0.0):
            raise ValueError(f"degeneracy_tolerance must be finite and >= 0, got {self.degeneracy_tolerance}")


def isotropic_normalization(points) -> np.ndarray:
    """The similarity T (k+1, k+1) moving points (N, k) to centroid 0 and mean distance √k (H&Z §4.4.4): the T of
    ``point_sets.normalize_points(points, k)``, for callers that need only T.

    Raises DegenerateConfigurationError when all points coincide, ValueError for bad input.
    """
    k = np.shape(points)[-1] if np.ndim(points) == 2 else 2
    return normalize_points(points, k, "points")[1]


def _check_minimal_collinear(name: str, x: np.ndarray, tol: float) -> None:
    """Raise DegenerateConfigurationError if three of four points are (nearly) collinear."""
    for i, j, k in combinations(range(len(x)), 3):
        if collinear(x[[i, j, k]], tol):
            raise DegenerateConfigurationError(
                f"{name}[{i}], {name}[{j}] and {name}[{k}] are collinear; "
                "a homography needs 4 points with no 3 collinear"
            )


def _scale_homography(H: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(H)
    if abs(H[2, 2]) > _MIN_H22 * norm:
        return H / H[2, 2]
    H = H / norm
    return H if H.flat[np.argmax(np.abs(H))] > 0 else -H


def homography_dlt(x1, x2, options: HomographyOptions | None = None) -> np.ndarray:
    """Homography H (3, 3) with x2 ~ H·x1 by the normalised DLT (Hartley & Zisserman, Alg. 4.2).

    x1, x2 (N, 2) corresponding points, N ≥ 4 (least squares in the algebraic error when N > 4).
    H is scaled so that H[2, 2] = 1, or ‖H‖_F = 1 (largest entry positive) when H[2, 2] ≈ 0.
    Raises ValueError for bad shapes, N < 4 or non-finite values, and DegenerateConfigurationError (a
    ValueError) when three of four minimal points are collinear, when the points do not determine H uniquely
    (e.g. all collinear), or when the estimate is singular.
    """
    opts = HomographyOptions() if options is None else options
    opts.check()
    a = as_array("x1", x1, (None, 2))
    b = as_array("x2", x2, (a.shape[0], 2))
    n = a.shape[0]
    if n < 4:
        raise ValueError(f"homography_dlt needs at least 4 correspondences, got {n}")
    tol = opts.degeneracy_tolerance
    if n == 4:
        _check_minimal_collinear("x1", normalize_points(a, name="x1")[0], tol)
        _check_minimal_collinear("x2", normalize_points(b, name="x2")[0], tol)
    # The normalised DLT is a numba kernel (``_dlt_kernels.homography_dlt``): LO-RANSAC runs it hundreds of times
    # per image pair.
    H = np.empty((3, 3))
    status = _dlt_kernels.homography_dlt(np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float),
                                         _COINCIDENT_TOL, tol, H)
    if status in (_dlt_kernels.COINCIDENT1, _dlt_kernels.COINCIDENT2):
        name = "x1" if status == _dlt_kernels.COINCIDENT1 else "x2"
        raise DegenerateConfigurationError(f"{name}: all points coincide, so no normalising scale exists")
    if status == _dlt_kernels.RANK_DEFICIENT:
        raise DegenerateConfigurationError(
            "the correspondences do not determine a unique homography (collinear or repeated points)"
        )
    if status == _dlt_kernels.SINGULAR:
        raise DegenerateConfigurationError(
            "the estimated homography is singular: the correspondences are degenerate (collinear in one image?)"
        )
    return _scale_homography(H)


def _homography(name: str, H) -> np.ndarray:
    return as_array(name, H, (3, 3))


def _apply(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = x @ H[:, :2].T + H[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return y[:, :2] / y[:, 2:]


def apply_homography(H, x) -> np.ndarray:
    """Map points x (N, 2) by H (3, 3): returns H·x dehomogenised, (N, 2).

    Points that H maps to infinity come back non-finite (inf or NaN).
    """
    return _apply(_homography("H", H), as_array("x", x, (None, 2)))


def homography_transfer_error(H, x1, x2, symmetric: bool = True) -> np.ndarray:
    """Squared transfer errors in px² (N,) of correspondences x1, x2 (N, 2) under x2 ~ H·x1, H (3, 3).

    symmetric: ‖x2 − H·x1‖² + ‖x1 − H⁻¹·x2‖² (H&Z eq. 4.7); otherwise the one-sided ‖x2 − H·x1‖² (eq. 4.6).
    Points mapped to infinity have error inf. Raises ValueError for bad shapes, non-finite values, or a singular
    H when symmetric.
    """
    Hm = _homography("H", H)
    a = as_array("x1", x1, (None, 2))
    b = as_array("x2", x2, (a.shape[0], 2))
    if symmetric:
        sv = np.linalg.svd(Hm, compute_uv=False)
        if not sv[-1] > _MIN_CONDITION * sv[0]:
            raise ValueError("H is singular, so the symmetric transfer error is undefined; use symmetric=False")
    err = np.empty(a.shape[0])
    _homography_kernels.transfer_errors(np.ascontiguousarray(Hm), a, b, bool(symmetric), err)
    return err
