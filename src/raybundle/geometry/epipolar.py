"""Epipolar geometry of two views in pixels: the fundamental matrix, its epipoles and lines, and point errors.

For homogeneous pixels x1 = (u1, v1, 1) and x2 = (u2, v2, 1) of one scene point, x2ᵀ·F·x1 = 0; F·x1 is the
epipolar line of x1 in image 2 and Fᵀ·x2 that of x2 in image 1 (Hartley & Zisserman, *Multiple View Geometry*,
2nd ed., ch. 9 and Table 9.1).

- ``fundamental_8point``: the normalised 8-point algorithm, rank 2 enforced by zeroing the smallest singular
  value (H&Z Alg. 11.1).
- ``fundamental_7point``: the minimal 7-point algorithm, the real roots α of det(α·F1 + (1 − α)·F2) = 0 over the
  2-dimensional null space {F1, F2} (H&Z §11.1.2).
- ``sampson_error``: the squared Sampson distance, the first-order approximation of the squared geometric
  (reprojection) error in both images (H&Z §11.4.3, eq. 11.9); ``symmetric_epipolar_distance``: the sum of squared
  point-to-epipolar-line distances in both images (H&Z eq. 11.10). Both are in px².

The points are normalised by ``point_sets.normalize_points`` (H&Z §4.4.4). The Gold Standard (maximum-likelihood)
refinement, H&Z Alg. 11.2, is not done here. Every F returned has ‖F‖_F = 1, with its sign chosen so that its
largest-magnitude entry is positive. Correspondences whose design matrix has rank below 8 (points collinear in an
image, a planar scene, cameras sharing a centre) do not determine F and raise ``DegenerateConfigurationError``.
"""

from __future__ import annotations

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _dlt_kernels, _sampson_kernels, _sevenpoint_kernels
from raybundle.geometry.point_sets import _COINCIDENT_TOL, _COLLINEAR_TOL
from raybundle.robust import _batch_kernels

__all__ = [
    "epipolar_lines",
    "epipoles",
    "fundamental_7point",
    "fundamental_8point",
    "sampson_error",
    "symmetric_epipolar_distance",
]

# A singular value σ_k of a (normalised) design matrix below this fraction of σ_1 counts as zero.
_RANK_TOL = 1e-10


def _check_pair(name1: str, x1, name2: str, x2, min_points: int, exact: int | None = None):
    """Validate two (N, 2) arrays of corresponding points, N ≥ min_points (or N == exact)."""
    a = as_array(name1, x1, (None, 2))
    b = as_array(name2, x2, (None, 2))
    if len(a) != len(b):
        raise ValueError(f"{name1} and {name2} must hold the same number of points, got {len(a)} and {len(b)}")
    if exact is not None and len(a) != exact:
        raise ValueError(f"{name1} and {name2} must hold exactly {exact} points, got {len(a)}")
    if len(a) < min_points:
        raise ValueError(f"{name1} and {name2} need at least {min_points} points, got {len(a)}")
    return a, b


def _homogeneous(x: np.ndarray) -> np.ndarray:
    """(N, 2) -> (N, 3) with a last coordinate of 1."""
    return np.hstack([x, np.ones((len(x), 1))])


def _unit(M: np.ndarray) -> np.ndarray:
    """M / ‖M‖_F with the sign that makes its largest-magnitude entry positive."""
    M = M / np.linalg.norm(M)
    return -M if M.flat[np.argmax(np.abs(M))] < 0.0 else M


def _eight_point(x1: np.ndarray, x2: np.ndarray, names: tuple[str, str]) -> np.ndarray:
    """Rank-2 M with x2ᵀ·M·x1 ≈ 0 by the normalised 8-point algorithm on validated points (N ≥ 8); not scaled.
    A numba kernel (``_dlt_kernels.eight_point``): LO-RANSAC runs it hundreds of times per image pair."""
    M = np.empty((3, 3))
    status, ratio = _dlt_kernels.eight_point(np.ascontiguousarray(x1, dtype=float),
                                             np.ascontiguousarray(x2, dtype=float), _COINCIDENT_TOL, _COLLINEAR_TOL,
                                             _RANK_TOL, M)
    if status in (_dlt_kernels.COINCIDENT1, _dlt_kernels.COINCIDENT2):
        name = names[0] if status == _dlt_kernels.COINCIDENT1 else names[1]
        raise DegenerateConfigurationError(f"{name}: all points coincide, so no normalising scale exists")
    if status in (_dlt_kernels.COLLINEAR1, _dlt_kernels.COLLINEAR2):
        name = names[0] if status == _dlt_kernels.COLLINEAR1 else names[1]
        raise DegenerateConfigurationError(f"{name}: all points are collinear")
    if status == _dlt_kernels.RANK_DEFICIENT:
        raise DegenerateConfigurationError(
            f"the design matrix of {names[0]}, {names[1]} has rank < 8 (σ8/σ1 = {ratio:.2e}): the scene is "
            "planar, the cameras share a centre (pure rotation) or the points are collinear"
        )
    return M


def _safe_ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, with 0/0 = 0 and x/0 = inf for x > 0 (num ≥ 0, den ≥ 0)."""
    out = np.where(num > 0.0, np.inf, 0.0)
    ok = den > 0.0
    out[ok] = num[ok] / den[ok]
    return out


def _residuals_and_lines(M: np.ndarray, x1: np.ndarray, x2: np.ndarray):
    """Algebraic residuals x2ᵀ·M·x1 (N,), lines M·x1 in image 2 (N, 3) and Mᵀ·x2 in image 1 (N, 3)."""
    x1h, x2h = _homogeneous(x1), _homogeneous(x2)
    l2 = x1h @ M.T
    l1 = x2h @ M
    return np.einsum("ij,ij->i", x2h, l2), l2, l1


def _signed_sampson(M: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Signed Sampson distance of validated points (N, 2) under M (F or E); a numba kernel, as RANSAC scores
    thousands of models."""
    out = np.empty(x1.shape[0])
    _sampson_kernels.sampson_signed(np.ascontiguousarray(M, dtype=float), np.ascontiguousarray(x1),
                                    np.ascontiguousarray(x2), out)
    return out


def _sampson(M: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Squared Sampson distance of validated points (N, 2) under M (F or E): the batch kernel's, so that RANSAC
    scores a model alike whether it comes from a block of samples or one at a time."""
    return _sampson_batch(np.asarray(M)[None], x1, x2)[0]


def _sampson_batch(M: np.ndarray, x1: np.ndarray, x2: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """scale × ``_sampson`` of validated points (N, 2) under each of M (K, 3, 3): (K, N)."""
    out = np.empty((len(M), x1.shape[0]))
    _sampson_kernels.sampson_sq_batch(np.ascontiguousarray(M, dtype=float), np.ascontiguousarray(x1),
                                      np.ascontiguousarray(x2), float(scale), out)
    return out


def _stack_solutions(out: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solutions out[s, :counts[s]] of S samples (S, k, 3, 3) stacked: (models (M, 3, 3), owner (M,) sample index),
    sample by sample, dropping any with a non-finite entry (as the single-sample wrappers do)."""
    return _batch_kernels.stack_solutions(out, counts)


def fundamental_8point(x1, x2) -> np.ndarray:
    """Fundamental matrix by the normalised 8-point algorithm (H&Z Alg. 11.1): x1, x2 (N, 2) pixels -> F (3, 3).

    N ≥ 8 correspondences (least squares for N > 8); x2ᵀ·F·x1 ≈ 0, rank F = 2, ‖F‖_F = 1. Raises ValueError
    for fewer than 8 points, mismatched lengths or non-finite values, and DegenerateConfigurationError when the
    points are coincident or collinear in either image or the design matrix has rank < 8 (planar scene, pure
    rotation).
    """
    x1, x2 = _check_pair("x1", x1, "x2", x2, 8)
    return _unit(_eight_point(x1, x2, ("x1", "x2")))


def fundamental_7point(x1, x2) -> list[np.ndarray]:
    """Fundamental matrices through 7 correspondences (H&Z §11.1.2): x1, x2 (7, 2) pixels -> list of F (3, 3).

    The 7×9 design matrix leaves a pencil α·F1 + (1 − α)·F2 of solutions; det = 0 is a cubic in α whose real
    roots give 1 or 3 matrices (one more, F1 − F2, should the cubic term vanish). Each F has rank 2, ‖F‖_F = 1
    and satisfies the 7 constraints exactly. Raises ValueError for other shapes or non-finite values and
    DegenerateConfigurationError for coincident or collinear points or a design matrix of rank < 7.
    """
    x1, x2 = _check_pair("x1", x1, "x2", x2, 7, exact=7)
    status, models = _fundamental_7point_checked(x1, x2)
    if status == _sevenpoint_kernels.F7_COINCIDENT:
        raise DegenerateConfigurationError("x1 or x2: all points coincide, so no normalising scale exists")
    if status == _sevenpoint_kernels.F7_COLLINEAR:
        raise DegenerateConfigurationError("x1 or x2: all points are collinear")
    if status == _sevenpoint_kernels.F7_RANK_DEFICIENT:
        raise DegenerateConfigurationError("the 7×9 design matrix has rank < 7")
    if status == _sevenpoint_kernels.F7_ALL_SINGULAR:
        raise DegenerateConfigurationError("every matrix of the 7-point pencil is singular")
    return models


def _fundamental_7point_checked(x1: np.ndarray, x2: np.ndarray) -> tuple[int, list[np.ndarray]]:
    """The 7-point kernel on validated (7, 2) points: (status, F matrices); RANSAC calls it without the checks."""
    out = np.empty((3, 3, 3))
    status, count = _sevenpoint_kernels.fundamental_7point(np.ascontiguousarray(x1), np.ascontiguousarray(x2),
                                                           _RANK_TOL, _COLLINEAR_TOL, _COINCIDENT_TOL, out)
    return status, [out[k].copy() for k in range(count)]


def _fundamental_7point_samples(x1: np.ndarray, x2: np.ndarray, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 7-point kernel on validated points x1, x2 (N, 2) for each sample of indices (S, 7): (F (M, 3, 3),
    owner (M,)), as ``_fundamental_7point_checked`` gives them sample by sample; degenerate samples give none."""
    out = np.empty((len(samples), 3, 3, 3))
    counts = np.zeros(len(samples), dtype=np.int64)
    _sevenpoint_kernels.fundamental_7point_batch(np.ascontiguousarray(x1), np.ascontiguousarray(x2),
                                                 np.ascontiguousarray(samples, dtype=np.intp), _RANK_TOL,
                                                 _COLLINEAR_TOL, _COINCIDENT_TOL, out, counts)
    return _stack_solutions(out, counts)


def sampson_error(F, x1, x2) -> np.ndarray:
    """Squared Sampson distance in px²: F (3, 3), x1, x2 (N, 2) pixels -> (N,).

    (x2ᵀF·x1)² / ((F·x1)₁² + (F·x1)₂² + (Fᵀ·x2)₁² + (Fᵀ·x2)₂²), the first-order approximation of the squared
    distance, in the joint 4-D space of (x1, x2), to the nearest correspondence that satisfies F exactly
    (H&Z eq. 11.9). Independent of the scale of F. A zero denominator gives 0 for an exact fit, else inf.
    """
    F = as_array("F", F, (3, 3))
    x1, x2 = _check_pair("x1", x1, "x2", x2, 0)
    return _sampson(F, x1, x2)


def symmetric_epipolar_distance(F, x1, x2) -> np.ndarray:
    """Sum of squared point-to-epipolar-line distances in px²: F (3, 3), x1, x2 (N, 2) pixels -> (N,).

    d(x2, F·x1)² + d(x1, Fᵀ·x2)² (H&Z eq. 11.10); at least 4 times ``sampson_error``, and about 4 times when
    both images have similar scale. A point whose epipolar line is undefined (at the epipole) gives inf unless the
    fit is exact.
    """
    F = as_array("F", F, (3, 3))
    x1, x2 = _check_pair("x1", x1, "x2", x2, 0)
    r, l2, l1 = _residuals_and_lines(F, x1, x2)
    r2 = r * r
    return _safe_ratio(r2, l2[:, 0] ** 2 + l2[:, 1] ** 2) + _safe_ratio(r2, l1[:, 0] ** 2 + l1[:, 1] ** 2)


def _canonical_homogeneous(e: np.ndarray) -> np.ndarray:
    """Unit vector e (3,) with e[2] ≥ 0 (or, for e[2] == 0, its largest-magnitude entry positive)."""
    e = e / np.linalg.norm(e)
    if e[2] < 0.0 or (e[2] == 0.0 and e[np.argmax(np.abs(e))] < 0.0):
        e = -e
    return e


def epipoles(F) -> tuple[np.ndarray, np.ndarray]:
    """Epipoles of F (3, 3) -> (e1 (3,), e2 (3,)), homogeneous unit vectors with F·e1 = 0 and Fᵀ·e2 = 0.

    e1 is the image in view 1 of the centre of camera 2, e2 that in view 2 of the centre of camera 1 (H&Z
    Table 9.1). They come from the SVD of F: for a full-rank (noisy) F, the least-squares null vectors. The sign
    makes the last coordinate non-negative, so e[:2] / e[2] is the pixel (an epipole at infinity has e[2] = 0).
    Raises DegenerateConfigurationError when rank F < 2, so that the null vectors are not unique.
    """
    F = as_array("F", F, (3, 3))
    U, s, Vt = np.linalg.svd(F)
    if not s[1] > _RANK_TOL * s[0]:
        raise DegenerateConfigurationError("F has rank < 2, so its epipoles are not unique")
    return _canonical_homogeneous(Vt[2]), _canonical_homogeneous(U[:, 2])


def epipolar_lines(F, x1) -> np.ndarray:
    """Epipolar lines in image 2 of points in image 1: F (3, 3), x1 (N, 2) pixels -> lines (N, 3).

    Line (a, b, c) = F·[x1, 1] scaled so that a² + b² = 1; a·u + b·v + c is then the signed distance in pixels
    of (u, v) in image 2 from the line. Lines in image 1 of points in image 2 are ``epipolar_lines(F.T, x2)``.
    A point at the epipole has no epipolar line: its row is NaN.
    """
    F = as_array("F", F, (3, 3))
    x1 = as_array("x1", x1, (None, 2))
    lines = _homogeneous(x1) @ F.T
    norm = np.hypot(lines[:, 0], lines[:, 1])
    out = np.full_like(lines, np.nan)
    ok = norm > 0.0
    out[ok] = lines[ok] / norm[ok, None]
    return out
