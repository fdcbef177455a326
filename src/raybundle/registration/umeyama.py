"""Closed-form least-squares similarity between corresponding point sets, and its robust (RANSAC) variant.

``umeyama`` minimises Σ‖dst_i − (s·R·src_i + t)‖² over rotation R, translation t and (optionally) scale s by the
SVD of the cross-covariance, with the reflection fix of S. Umeyama, "Least-squares estimation of transformation
parameters between two point patterns", IEEE TPAMI 13(4), 1991 (Lemma and eqs. 40–42); with the scale held at 1
it is the Kabsch / Arun et al. (1987) solution. ``estimate_similarity`` runs the generic LO-RANSAC
(``raybundle.robust.ransac``) over ``SimilarityEstimator``: 3-point minimal samples, Umeyama on the inliers as
the non-minimal fit, squared point distances in the destination's units as the residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array, is_int
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Sim3
from raybundle.geometry.rotation import nearest_rotation
from raybundle.robust.ransac import RansacOptions, RansacResult, ransac, register_estimator

__all__ = ["SimilarityEstimator", "SimilarityOptions", "SimilarityResult", "estimate_similarity", "umeyama"]

# The cross-covariance must have rank ≥ 2: its second singular value relative to the first below this means the
# points are collinear (or coincident) in the source or the destination, and the rotation about that line is free.
_RANK_TOL = 1e-10
_MIN_POINTS = 3


def umeyama(src, dst, with_scale: bool = True) -> Sim3:
    """Least-squares dst_from_src similarity of corresponding points: dst ≈ T.apply(src).

    src (N, 3), dst (N, 3): row i of each is one correspondence, N ≥ 3. with_scale: estimate the scale s; when
    False the result is a rigid (SE(3)) transform returned as a ``Sim3`` with scale exactly 1 (one return type
    either way; ``Rigid3(T.rotation, T.translation)`` converts it). Raises ``DegenerateConfigurationError`` for
    fewer than 3 points or collinear / coincident points (in src or dst), ValueError for bad shapes or non-finite
    values.
    """
    x = as_array("src", src, (None, 3))
    y = as_array("dst", dst, (x.shape[0], 3))
    n = x.shape[0]
    if n < _MIN_POINTS:
        raise DegenerateConfigurationError(f"umeyama needs at least {_MIN_POINTS} correspondences, got {n}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    cov = yc.T @ xc / n  # Σ_xy of Umeyama's eq. 38
    d = np.linalg.svd(cov, compute_uv=False)
    if not d[0] > 0.0 or d[1] <= _RANK_TOL * d[0]:
        raise DegenerateConfigurationError("the points are collinear or coincident: the rotation is not determined")
    R = nearest_rotation(cov)  # U·S·Vᵀ with S = diag(1, 1, ±1), the reflection fix of eq. 39
    # tr(D·S) of eq. 42 is tr(Rᵀ·Σ_xy).
    scale = float(np.sum(R * cov)) / float(np.mean(np.einsum("ij,ij->i", xc, xc))) if with_scale else 1.0
    return Sim3(scale, R, my - scale * (R @ mx))


@register_estimator("similarity")
class SimilarityEstimator:
    """RANSAC ``Estimator`` of a dst_from_src ``Sim3`` from N point correspondences.

    src (N, 3), dst (N, 3); with_scale: estimate the scale (else it is 1). Minimal samples have 3 points;
    non-minimal fits are ``umeyama`` on all given indices; residuals are ‖dst − T(src)‖² (N,) in dst units².
    Degenerate (collinear) samples give no model.
    """

    min_sample_size = _MIN_POINTS

    def __init__(self, src, dst, with_scale: bool = True) -> None:
        self.src = as_array("src", src, (None, 3))
        self.dst = as_array("dst", dst, (self.src.shape[0], 3))
        self.with_scale = bool(with_scale)

    def estimate(self, data_indices: np.ndarray) -> list[Sim3]:
        """The Umeyama fit to the indexed correspondences (K,) int, K ≥ 3; [] when they are degenerate."""
        idx = np.asarray(data_indices, dtype=np.intp)
        try:
            return [umeyama(self.src[idx], self.dst[idx], self.with_scale)]
        except (DegenerateConfigurationError, ValueError):
            return []  # ValueError: a near-degenerate sample whose scale underflowed to 0

    def residuals(self, model: Sim3) -> np.ndarray:
        """Squared distances (N,) between dst and the transformed src."""
        d = self.dst - model.apply(self.src)
        return np.einsum("ij,ij->i", d, d)


@dataclass(frozen=True)
class SimilarityOptions:
    """How ``estimate_similarity`` samples and scores.

    max_error: inlier threshold on the point distance ‖dst − T(src)‖, in dst units; required.
    with_scale: estimate the scale (Sim(3)); False gives a rigid transform (scale 1). Default True.
    confidence: RANSAC's probability of drawing one all-inlier sample, in (0, 1). Default 0.999.
    max_iterations: samples drawn at most. Default 10000.
    min_inliers: fewer inliers than this (≥ 3) is a failure. Default 3.
    local_optimization: LO-RANSAC on every new best model. Default True.
    seed: int, None or numpy Generator for the sampling. Default 0: reproducible.
    """

    max_error: float
    with_scale: bool = True
    confidence: float = 0.999
    max_iterations: int = 10000
    min_inliers: int = _MIN_POINTS
    local_optimization: bool = True
    seed: int | np.random.Generator | None = 0

    def ransac_options(self) -> RansacOptions:
        """The ``RansacOptions`` these options imply."""
        return RansacOptions(
            max_error=self.max_error,
            confidence=self.confidence,
            min_iterations=min(10, self.max_iterations) if isinstance(self.max_iterations, int) else 10,
            max_iterations=self.max_iterations,
            local_optimization=self.local_optimization,
            seed=self.seed,
        )

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        self.ransac_options().check()
        if not isinstance(self.with_scale, bool | np.bool_):
            raise ValueError(f"with_scale must be a bool, got {self.with_scale!r}")
        k = self.min_inliers
        if not (is_int(k) and k >= _MIN_POINTS):
            raise ValueError(f"min_inliers must be an integer >= {_MIN_POINTS}, got {k!r}")


@dataclass(frozen=True, eq=False)
class SimilarityResult:
    """What ``estimate_similarity`` found.

    transform: dst_from_src ``Sim3`` (scale 1 without with_scale), re-fitted by Umeyama on the final inliers, or
    None on failure; inlier_mask (N,) bool: correspondences within max_error of it; num_inliers; rmse: RMS point
    distance over the inliers (NaN on failure); iterations: RANSAC samples drawn; ransac: the ``RansacResult``;
    success; message: what happened, in words.
    """

    transform: Sim3 | None
    inlier_mask: np.ndarray
    num_inliers: int
    rmse: float
    iterations: int
    ransac: RansacResult
    success: bool
    message: str


def estimate_similarity(src, dst, options: SimilarityOptions) -> SimilarityResult:
    """Robust dst_from_src similarity from N correspondences with outliers (see the module docstring).

    src (N, 3), dst (N, 3); options: ``SimilarityOptions`` (max_error is required). Returns a
    ``SimilarityResult`` with inlier_mask (N,). Fewer than 3 correspondences, all samples degenerate or fewer
    than min_inliers inliers give success=False with a message, not an error. Raises ValueError for bad shapes,
    mismatched lengths, non-finite values or bad options; TypeError when options is not a SimilarityOptions.
    """
    if not isinstance(options, SimilarityOptions):
        raise TypeError(f"options must be a SimilarityOptions, got {type(options).__name__}")
    options.check()
    x = as_array("src", src, (None, 3))
    y = as_array("dst", dst, (None, 3))
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"src and dst must have the same length, got {x.shape[0]} and {y.shape[0]}")
    estimator = SimilarityEstimator(x, y, options.with_scale)
    rr = ransac(estimator, x.shape[0], options.ransac_options())
    n = x.shape[0]
    if rr.model is None or not rr.success:
        return _failed(n, rr, f"RANSAC found no transform: {rr.message}")
    model, mask = rr.model, rr.inlier_mask
    # RANSAC's final step already re-fits on the inliers; one more fit keeps the result exactly the least-squares
    # transform of the inliers it reports.
    threshold_sq = float(options.max_error) ** 2
    refit = estimator.estimate(np.flatnonzero(mask))
    if refit and np.count_nonzero(estimator.residuals(refit[0]) <= threshold_sq) >= np.count_nonzero(mask):
        model = refit[0]
    sq = estimator.residuals(model)
    mask = sq <= threshold_sq
    k = int(np.count_nonzero(mask))
    if k < options.min_inliers:
        return _failed(n, rr, f"the best transform has {k} inliers of {n}, fewer than min_inliers = "
                       f"{options.min_inliers}")
    rmse = float(np.sqrt(np.mean(sq[mask])))
    return SimilarityResult(
        transform=model,
        inlier_mask=mask,
        num_inliers=k,
        rmse=rmse,
        iterations=rr.iterations,
        ransac=rr,
        success=True,
        message=f"{k} of {n} correspondences are inliers ({k / n:.1%}), RMSE {rmse:.3g}; "
        f"RANSAC: {rr.iterations} samples",
    )


def _failed(n: int, rr: RansacResult, message: str) -> SimilarityResult:
    return SimilarityResult(None, np.zeros(n, dtype=bool), 0, math.nan, rr.iterations, rr, False, message)
