"""Calibrated two-view geometry: the essential matrix, its minimal and linear solvers, and relative pose.

For normalised camera coordinates y = K⁻¹·x (homogeneous, last coordinate 1) of one scene point and the relative
pose cam2_from_cam1 (x2 = R·x1 + t), y2ᵀ·E·y1 = 0 with E = [t]×·R (Hartley & Zisserman, *Multiple View Geometry*,
2nd ed., §9.6).

- ``essential_from_fundamental``: E = K2ᵀ·F·K1 (H&Z eq. 9.12), projected onto the essential matrices.
- ``essential_5point``: the minimal 5-point solver of H. Stewénius, C. Engels and D. Nistér, "Recent
  developments on direct relative orientation", ISPRS J. Photogrammetry and Remote Sensing 60(4), 2006. E is
  sought in the 4-dimensional null space of the epipolar constraints; det E = 0 and 2·E·Eᵀ·E − tr(E·Eᵀ)·E = 0
  (D. Nistér, "An efficient solution to the five-point relative pose problem", IEEE TPAMI 26(6), 2004) give 10
  cubics in 3 unknowns, reduced by Gauss–Jordan elimination in Nistér's monomial order to a degree-10
  polynomial in one unknown, whose real roots come from a Sturm chain.
  ``essential_5point_batch`` solves many samples in one call; both run as numba kernels (``_fivepoint_kernels``).
- ``essential_8point``: the normalised 8-point algorithm (H&Z Alg. 11.1) on normalised coordinates, projected.
- ``decompose_essential``: the four poses (R, ±t), (R', ±t) of E = U·diag(1, 1, 0)·Vᵀ (H&Z §9.6.2, Result 9.19).
- ``select_pose_by_cheirality``: the candidate that puts most points in front of both cameras (H&Z §9.6.3), from
  linear (DLT) triangulation (H&Z §12.2) and COLMAP's depth window (0, 1000·‖t‖).

Every E returned has singular values (1, 1, 0), so ‖E‖_F = √2, with its sign chosen so that its largest-magnitude
entry is positive; every candidate translation has ‖t‖ = 1. The camera-2 centre in the camera-1 frame is −Rᵀ·t.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _fivepoint_kernels
from raybundle.geometry.epipolar import (
    _check_pair,
    _eight_point,
    _sampson,
    _stack_solutions,
    _unit,
)
from raybundle.geometry.rigid import Rigid3

__all__ = [
    "CheiralityResult",
    "EssentialBatch",
    "TwoViewTriangulation",
    "decompose_essential",
    "essential_5point",
    "essential_5point_batch",
    "essential_8point",
    "essential_from_fundamental",
    "essential_sampson_error",
    "select_pose_by_cheirality",
    "triangulate_two_view",
]

# A singular value below this fraction of the largest counts as zero.
_RANK_TOL = 1e-10
# Points triangulated farther than this many baselines count as at infinity (COLMAP's CheckCheirality).
_MAX_DEPTH_BASELINES = 1000.0

# Monomials in (x, y, z) as exponent triples, in the graded reverse lexicographic order of Stewénius et al.: the
# 10 cubics that Gauss–Jordan elimination makes leading, then the quotient-ring basis x², xy, y², xz, yz, z², x,
# y, z, 1.
_LINEAR = ((1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 0))
_QUOTIENT_BASIS = ((2, 0, 0), (1, 1, 0), (0, 2, 0), (1, 0, 1), (0, 1, 1), (0, 0, 2), (1, 0, 0), (0, 1, 0), (0, 0, 1),
                   (0, 0, 0))
_ALL_CUBIC = ((3, 0, 0), (2, 1, 0), (1, 2, 0), (0, 3, 0), (2, 0, 1), (1, 1, 1), (0, 2, 1), (1, 0, 2), (0, 1, 2),
              (0, 0, 3), *_QUOTIENT_BASIS)


def _product_index(a: tuple, b: tuple, c: tuple) -> np.ndarray:
    """Index table (len a, len b) int64: monomial a[i]·b[j] is c[table[i, j]]."""
    index = {m: k for k, m in enumerate(c)}
    return np.array([[index[tuple(p + q for p, q in zip(ma, mb, strict=True))] for mb in b] for ma in a],
                    dtype=np.int64)


_LINEAR_TIMES_LINEAR = _product_index(_LINEAR, _LINEAR, _QUOTIENT_BASIS)  # (4, 4)
_LINEAR_TIMES_QUADRATIC = _product_index(_LINEAR, _QUOTIENT_BASIS, _ALL_CUBIC)  # (4, 10)


# Nistér's order of the 20 monomials (2004, §3.2): eliminating the first ten leaves rows whose differences are
# linear in x and y (see ``_fivepoint_kernels.essential_5point``).
_NISTER_MONOMIALS = ((3, 0, 0), (0, 3, 0), (2, 1, 0), (1, 2, 0), (2, 0, 1), (2, 0, 0), (0, 2, 1), (0, 2, 0),
                     (1, 1, 1), (1, 1, 0), (1, 0, 2), (1, 0, 1), (1, 0, 0), (0, 1, 2), (0, 1, 1), (0, 1, 0),
                     (0, 0, 3), (0, 0, 2), (0, 0, 1), (0, 0, 0))
_NISTER_ORDER = np.array([_ALL_CUBIC.index(m) for m in _NISTER_MONOMIALS], dtype=np.int64)
_5POINT_TABLES = (_LINEAR_TIMES_LINEAR, _LINEAR_TIMES_QUADRATIC, _NISTER_ORDER)
# Rays meeting at an angle whose squared sine is below this are parallel for the cheirality vote (θ < 1e-5 rad).
_PARALLEL_SIN2 = 1e-10
# The most real solutions of the 5-point problem: the degree of its ideal.
_MAX_5POINT_SOLUTIONS = 10


class TwoViewTriangulation(NamedTuple):
    """Points triangulated from two views: points (N, 3) in the camera-1 frame, depth1 (N,), depth2 (N,).

    Depths are z in each camera's frame. Points at infinity (parallel rays) come out with huge or non-finite
    coordinates and depths.
    """

    points: np.ndarray
    depth1: np.ndarray
    depth2: np.ndarray


class EssentialBatch(NamedTuple):
    """Solutions of ``essential_5point_batch``: E (S, 10, 3, 3), of which E[s, :counts[s]] are set; counts (S,)."""

    E: np.ndarray
    counts: np.ndarray


class CheiralityResult(NamedTuple):
    """The pose cam2_from_cam1 chosen from an essential matrix's four candidates.

    rotation (3, 3), translation (3,) with ‖t‖ = 1, in_front (N,) bool: the points in front of both cameras under
    this pose, counts (4,) int: how many points each candidate of ``decompose_essential`` puts in front.
    """

    rotation: np.ndarray
    translation: np.ndarray
    in_front: np.ndarray
    counts: np.ndarray


def _project_essential(M: np.ndarray, name: str) -> np.ndarray:
    """The nearest matrix to M with singular values (1, 1, 0), sign fixed; rank M < 2 raises."""
    U, s, Vt = np.linalg.svd(M)
    if not s[1] > _RANK_TOL * s[0]:
        raise DegenerateConfigurationError(f"{name} has rank < 2, so it has no nearest essential matrix")
    return np.sqrt(2.0) * _unit((U * np.array([1.0, 1.0, 0.0])) @ Vt)


def essential_from_fundamental(F, K1, K2) -> np.ndarray:
    """Essential matrix of a fundamental matrix and the two calibrations: F, K1, K2 (3, 3) -> E (3, 3).

    E = K2ᵀ·F·K1 (H&Z eq. 9.12), projected to singular values (1, 1, 0). F maps pixels of camera 1 (calibration
    K1) to lines in camera 2 (K2). Raises ValueError for bad shapes or values and DegenerateConfigurationError when
    K2ᵀ·F·K1 has rank < 2.
    """
    F = as_array("F", F, (3, 3))
    K1 = as_array("K1", K1, (3, 3))
    K2 = as_array("K2", K2, (3, 3))
    return _project_essential(K2.T @ F @ K1, "K2ᵀ·F·K1")


def essential_8point(y1, y2) -> np.ndarray:
    """Essential matrix by the normalised 8-point algorithm: y1, y2 (N, 2) normalised coordinates -> E (3, 3).

    N ≥ 8; the linear solution (H&Z Alg. 11.1) is projected to singular values (1, 1, 0). Raises as
    ``fundamental_8point`` does: ValueError for N < 8 or non-finite values, DegenerateConfigurationError for
    collinear points, a planar scene or pure rotation.
    """
    y1, y2 = _check_pair("y1", y1, "y2", y2, 8)
    return _project_essential(_eight_point(y1, y2, ("y1", "y2")), "the 8-point solution")


def essential_5point(y1, y2) -> list[np.ndarray]:
    """Essential matrices through 5 correspondences (Stewénius 2006, Nistér 2004): y1, y2 (N, 2) -> [E (3, 3)].

    y1, y2 are normalised camera coordinates, N ≥ 5: exactly 5 is the minimal problem; for N > 5 the 4 smallest
    right singular vectors of the design matrix span the search space (least squares). Returns the real
    solutions, up to 10 (usually 2 to 6), in no particular order, each with singular values (1, 1, 0). Raises
    ValueError for N < 5 or non-finite values and DegenerateConfigurationError when the design matrix has rank
    < 5 (e.g. repeated points) or the elimination template is singular.
    """
    y1, y2 = _check_pair("y1", y1, "y2", y2, 5)
    return _essential_5point_checked(y1, y2)


def _essential_5point_checked(y1: np.ndarray, y2: np.ndarray) -> list[np.ndarray]:
    """``essential_5point`` on validated input (RANSAC's inner loop skips the checks)."""
    out = np.empty((_MAX_5POINT_SOLUTIONS, 3, 3))
    status, ratio, count = _fivepoint_kernels.essential_5point(np.ascontiguousarray(y1), np.ascontiguousarray(y2),
                                                               _RANK_TOL, *_5POINT_TABLES, out, True)
    if status == _fivepoint_kernels.RANK_DEFICIENT:
        raise DegenerateConfigurationError(f"the design matrix of y1, y2 has rank < 5 (σ5/σ1 = {ratio:.2e})")
    if status == _fivepoint_kernels.SINGULAR_TEMPLATE:
        raise DegenerateConfigurationError("the 5-point elimination template is singular")
    return list(out[:count])


def _essential_5point_samples(y1: np.ndarray, y2: np.ndarray, samples: np.ndarray,
                              collinear_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The 5-point kernel on validated y1, y2 (N, 2) for each sample of indices (S, 5): (E (M, 3, 3), owner (M,)),
    as ``_essential_5point_checked`` gives them sample by sample; degenerate samples, and samples whose points lie
    on one line in either image (σ2/σ1 ≤ collinear_tol), give none."""
    out = np.empty((len(samples), _MAX_5POINT_SOLUTIONS, 3, 3))
    counts = np.zeros(len(samples), dtype=np.int64)
    _fivepoint_kernels.essential_5point_samples(np.ascontiguousarray(y1), np.ascontiguousarray(y2),
                                                np.ascontiguousarray(samples, dtype=np.intp), float(collinear_tol),
                                                _RANK_TOL, *_5POINT_TABLES, out, counts)
    return _stack_solutions(out, counts)


def essential_5point_batch(y1, y2) -> EssentialBatch:
    """``essential_5point`` on S samples at once: y1, y2 (S, N, 2) normalised coordinates, N ≥ 5.

    Returns ``EssentialBatch(E (S, 10, 3, 3), counts (S,) int)``: sample s has solutions E[s, :counts[s]] (the
    rest is unset). A degenerate sample (rank < 5, singular template) gets counts[s] = 0 instead of raising.
    Raises ValueError for bad shapes, N < 5 or non-finite values.
    """
    y1 = as_array("y1", y1, (None, None, 2))
    y2 = as_array("y2", y2, y1.shape)
    if y1.shape[1] < 5:
        raise ValueError(f"y1 and y2 need at least 5 points per sample, got {y1.shape[1]}")
    out = np.empty((len(y1), _MAX_5POINT_SOLUTIONS, 3, 3))
    counts = np.zeros(len(y1), dtype=np.int64)
    _fivepoint_kernels.essential_5point_batch(np.ascontiguousarray(y1), np.ascontiguousarray(y2), _RANK_TOL,
                                              *_5POINT_TABLES, out, counts)
    return EssentialBatch(out, counts)


def decompose_essential(E) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four candidate poses cam2_from_cam1 of an essential matrix: E (3, 3) -> [(R (3, 3), t (3,))] × 4.

    With E = U·diag(1, 1, 0)·Vᵀ (det U = det V = +1) and W = [[0, −1, 0], [1, 0, 0], [0, 0, 1]], the candidates
    are (U·W·Vᵀ, u3), (U·W·Vᵀ, −u3), (U·Wᵀ·Vᵀ, u3), (U·Wᵀ·Vᵀ, −u3) (H&Z Result 9.19): det R = +1, ‖t‖ = 1, and
    [t]×·R ∝ E. The camera-2 centre of each is C = −Rᵀ·t. Only one puts the scene in front of both cameras; see
    ``select_pose_by_cheirality``. Raises DegenerateConfigurationError when rank E < 2.
    """
    E = as_array("E", E, (3, 3))
    U, s, Vt = np.linalg.svd(E)
    if not s[1] > _RANK_TOL * s[0]:
        raise DegenerateConfigurationError("E has rank < 2 and is not an essential matrix")
    # Flipping the null-space column (singular value ≈ 0) keeps U·diag(1, 1, 0)·Vᵀ and makes U, V rotations.
    if np.linalg.det(U) < 0.0:
        U[:, 2] = -U[:, 2]
    if np.linalg.det(Vt) < 0.0:
        Vt[2] = -Vt[2]
    W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    Ra, Rb = U @ W @ Vt, U @ W.T @ Vt
    t = U[:, 2].copy()
    return [(Ra, t), (Ra.copy(), -t), (Rb, t.copy()), (Rb.copy(), -t)]


def triangulate_two_view(R, t, y1, y2) -> TwoViewTriangulation:
    """Linear (DLT) triangulation (H&Z §12.2) from normalised coordinates: R (3, 3), t (3,), y1, y2 (N, 2).

    Cameras [I | 0] and [R | t] (cam2_from_cam1). Returns ``TwoViewTriangulation(points (N, 3) in the camera-1
    frame, depth1 (N,), depth2 (N,))``; it unpacks as a tuple. Each point is the smallest right singular vector of
    its row-normalised 4×4 system. Parallel rays give points at infinity: huge or non-finite coordinates, without
    warnings. Raises ValueError unless R is a rotation. A minimal helper: the general multi-view triangulation lives
    in ``raybundle.geometry.triangulation``.
    """
    pose = Rigid3(as_array("R", R, (3, 3)), as_array("t", t, (3,)))
    y1, y2 = _check_pair("y1", y1, "y2", y2, 0)
    if len(y1) == 0:
        return TwoViewTriangulation(np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([pose.rotation, pose.translation[:, None]])
    A = np.stack(
        [
            y1[:, :1] * P1[2] - P1[0],
            y1[:, 1:] * P1[2] - P1[1],
            y2[:, :1] * P2[2] - P2[0],
            y2[:, 1:] * P2[2] - P2[1],
        ],
        axis=1,
    )  # (N, 4, 4)
    A /= np.linalg.norm(A, axis=2, keepdims=True)
    Xh = np.linalg.svd(A)[2][:, 3, :]  # (N, 4)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        X = Xh[:, :3] / Xh[:, 3:]
        depth2 = X @ pose.rotation[2] + pose.translation[2]
    return TwoViewTriangulation(X, X[:, 2].copy(), depth2)


def _ray_depths(R: np.ndarray, t: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depths (N,), (N,) in cameras 1 and 2 of the points closest to both rays, by least squares on
    d1·R·f1 − d2·f2 = −t with f = (y, 1) (the mid-point method, H&Z §12.5), in closed form per point.

    Only the signs and sizes of the depths matter for the cheirality vote, and this 2 × 2 solve is ~100× cheaper
    than a 4 × 4 SVD per point; parallel rays give non-finite or huge depths, which the vote rejects.
    """
    f1 = np.column_stack([y1, np.ones(len(y1))]) @ R.T  # R·f1
    f2 = np.column_stack([y2, np.ones(len(y2))])
    a = np.einsum("ij,ij->i", f1, f1)
    b = np.einsum("ij,ij->i", f1, f2)
    c = np.einsum("ij,ij->i", f2, f2)
    p, q = -(f1 @ t), f2 @ t
    det = a * c - b * b  # = a·c·sin²(angle between the rays)
    # Parallel rays make both numerator and det vanish, and their round-off ratio is arbitrary: mark them NaN.
    det = np.where(det > _PARALLEL_SIN2 * a * c, det, np.nan)
    return (c * p + b * q) / det, (b * p + a * q) / det


def select_pose_by_cheirality(E, y1, y2, max_depth: float = _MAX_DEPTH_BASELINES) -> CheiralityResult:
    """The candidate pose of E that puts most points in front of both cameras: E (3, 3), y1, y2 (N, 2).

    Each of the four candidates of ``decompose_essential`` (‖t‖ = 1) triangulates the normalised coordinates y1,
    y2; a point counts as in front when 0 < depth < max_depth in both cameras (max_depth in baselines, default
    1000 as in COLMAP, so that points at infinity do not vote). Returns ``CheiralityResult(rotation (3, 3),
    translation (3,), in_front (N,) bool, counts (4,) int)``; ties go to the earlier candidate. For pure rotation
    (no parallax) no point is in front of any candidate: counts is all 0 and in_front all False, so check
    ``counts.max()``. Raises ValueError for bad shapes, non-finite values or max_depth ≤ 0, and
    DegenerateConfigurationError when rank E < 2.
    """
    max_depth = float(max_depth)
    if not max_depth > 0.0:
        raise ValueError(f"max_depth must be positive, got {max_depth}")
    y1, y2 = _check_pair("y1", y1, "y2", y2, 0)
    candidates = decompose_essential(E)
    masks = []
    for R, t in candidates:
        d1, d2 = _ray_depths(R, t, y1, y2)
        masks.append((d1 > 0.0) & (d1 < max_depth) & (d2 > 0.0) & (d2 < max_depth))
    counts = np.array([int(m.sum()) for m in masks], dtype=np.int64)
    best = int(np.argmax(counts))
    R, t = candidates[best]
    return CheiralityResult(R, t, masks[best], counts)


def essential_sampson_error(E, y1, y2) -> np.ndarray:
    """Squared Sampson distance in normalised units: E (3, 3), y1, y2 (N, 2) normalised coordinates -> (N,).

    The same formula as ``sampson_error``; multiply by focal² (for equal focal lengths f, exactly f²) to get px².
    """
    E = as_array("E", E, (3, 3))
    y1, y2 = _check_pair("y1", y1, "y2", y2, 0)
    return _sampson(E, y1, y2)
