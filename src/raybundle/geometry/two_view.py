"""Robust two-view geometry from point correspondences: F, E and H by LO-RANSAC, relative pose, model selection.

- ``FundamentalEstimator``, ``EssentialEstimator``, ``HomographyEstimator``: ``raybundle.robust.ransac`` estimators
  (registered as "fundamental", "essential", "homography"). F: the 7-point minimal and the normalised 8-point
  non-minimal solver (Hartley & Zisserman, 2nd ed., §11.1.2 and Alg. 11.1), squared Sampson distance in px²
  (H&Z eq. 11.9). E: the 5-point minimal solver (Nistér 2004; Stewénius et al. 2006) and, for more points, the
  8-point and least-squares 5-point solutions, on normalised coordinates; the squared Sampson distance is scaled by
  focal² so that the threshold is in pixels; locally optimised models are refined by Levenberg–Marquardt over the 5
  pose degrees of freedom. H: the 4-point DLT on coordinates normalised once for all data, and the normalised DLT
  (H&Z Alg. 4.2) for more points; symmetric transfer error in px² (H&Z eq. 4.7).
- ``estimate_fundamental``, ``estimate_essential``, ``estimate_homography``: one robust fit each, typed results.
- ``recover_pose``: the candidate of E's four decompositions (H&Z Result 9.19) that puts most points in front of
  both cameras (H&Z §9.6.3), with the triangulated points and their triangulation angles.
- ``estimate_two_view_geometry``: model selection after COLMAP (J. L. Schönberger & J.-M. Frahm, "Structure-from-
  Motion Revisited", CVPR 2016; ``src/colmap/estimators/two_view_geometry.cc``): E (given cameras), F and H are
  fitted; too few inliers is DEGENERATE; E explaining too small a share of F's inliers means the calibration is
  off (UNCALIBRATED); H explaining most of the E or F inliers means a planar scene or a pure rotation, told apart by
  the parallax angle ‖t‖/d = σ1 − σ3 of the normalised homography (PANORAMIC below
  ``min_triangulation_angle_deg``); otherwise CALIBRATED (with the relative pose) or UNCALIBRATED. The parallax
  angle replaces the triangulation angles under E's pose for this split because a plane gives E a two-fold
  ambiguity (H. C. Longuet-Higgins, "The reconstruction of a plane surface from two perspective projections",
  Proc. R. Soc. Lond. B 227, 1986; Ma, Soatto, Košecká & Sastry, *An Invitation to 3-D Vision*, §5.3) whose twin
  pose can have near-zero angles, and a pure rotation leaves E's t undetermined.

Pixels follow the package convention (centre of the top-left pixel at (0, 0)); ``unproject`` maps them to
normalised coordinates, so lens distortion is handled. Poses are ``cam2_from_cam1`` (x2 = R·x1 + t) with ‖t‖ = 1.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array, is_int, is_real
from raybundle.camera import get_camera_model, unproject
from raybundle.camera.camera import Camera
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _essential_kernels, _homography_kernels
from raybundle.geometry.epipolar import (
    _fundamental_7point_checked,
    _fundamental_7point_samples,
    _sampson,
    _sampson_batch,
    fundamental_8point,
)
from raybundle.geometry.essential import (
    _essential_5point_checked,
    _essential_5point_samples,
    decompose_essential,
    essential_8point,
    select_pose_by_cheirality,
    triangulate_two_view,
)
from raybundle.geometry.homography import homography_dlt
from raybundle.geometry.point_sets import _COLLINEAR_TOL, collinear, normalize_points
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import nearest_rotation
from raybundle.geometry.triangulation import triangulation_angle
from raybundle.robust.ransac import RansacOptions, RansacResult, ransac, register_estimator

__all__ = [
    "EssentialEstimator",
    "EssentialResult",
    "FundamentalEstimator",
    "FundamentalResult",
    "HomographyEstimator",
    "HomographyResult",
    "RelativePose",
    "TwoViewConfiguration",
    "TwoViewGeometry",
    "TwoViewOptions",
    "estimate_essential",
    "estimate_fundamental",
    "estimate_homography",
    "estimate_two_view_geometry",
    "recover_pose",
]

# Errors a solver may raise on a degenerate sample; RANSAC treats the sample as giving no model.
_SAMPLE_ERRORS = (DegenerateConfigurationError, np.linalg.LinAlgError)
# Levenberg–Marquardt evaluations allowed to the essential-matrix refinement.
# Levenberg–Marquardt iterations and relative cost decrease that stop the refinement of E.
_REFINE_MAX_ITERATIONS = 10
_REFINE_FUNCTION_TOLERANCE = 1e-10
# Twice the area of a triangle of normalised points (mean distance √2) below which its points are collinear.
_COLLINEAR_AREA = 1e-8


# ---------------------------------------------------------------------------------------------------------------
# Options and results
# ---------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TwoViewOptions:
    """How the two-view estimators sample, score and classify (defaults after COLMAP's TwoViewGeometryOptions).

    max_error_px: inlier threshold on the Sampson distance, in pixels, for F and E (E's is scaled by the mean
        focal length). Default 1.0.
    max_homography_error_px: inlier threshold on the square root of H's symmetric transfer error
        ‖x2 − H·x1‖² + ‖x1 − H⁻¹·x2‖², in pixels. Default 2.0. For noise σ in every coordinate this error is about
        2σ·√χ²₂, against σ·|N(0, 1)| for the Sampson distance: at σ = 0.5 px the defaults keep about 86 % and 95 %
        of the true matches, so a plane still shows an H / E inlier ratio near 0.9. Raise both together (about
        3σ and 6σ) for noisier matches.
    confidence: RANSAC's probability of drawing one all-inlier sample, in (0, 1). Default 0.999.
    max_iterations: RANSAC samples drawn at most per model. Default 10000.
    local_optimization: LO-RANSAC on every new best model. Default True.
    seed: int, None or numpy Generator for the sampling; each model's RANSAC gets the same int seed (a Generator
        is drawn from in turn). Default 0.
    min_inliers: fewest inliers for a model to count (``min_num_inliers`` in COLMAP). Default 15.
    min_E_F_inlier_ratio: E must keep at least this share of F's inliers, else the cameras do not fit the matches
        and the pair is UNCALIBRATED. Default 0.95.
    max_H_inlier_ratio: H inliers / E-or-F inliers above which the pair is PLANAR or PANORAMIC. Default 0.8.
    min_triangulation_angle_deg: a planar-looking pair with cameras whose parallax angle (baseline over plane
        distance, ‖t‖/d, which bounds the triangulation angle of the plane's points) is below this, in degrees, is
        PANORAMIC (a pure rotation, or too little baseline to tell). Default 1.5.
    max_depth_baselines: a triangulated point counts as in front only when its depth in both cameras lies in
        (0, this many baselines), so that points at infinity do not vote in the cheirality test. Default 1000.
    """

    max_error_px: float = 1.0
    max_homography_error_px: float = 2.0
    confidence: float = 0.999
    max_iterations: int = 10000
    local_optimization: bool = True
    seed: int | np.random.Generator | None = 0
    min_inliers: int = 15
    min_E_F_inlier_ratio: float = 0.95
    max_H_inlier_ratio: float = 0.8
    min_triangulation_angle_deg: float = 1.5
    max_depth_baselines: float = 1000.0

    def check(self) -> None:
        """Raise ValueError for a value out of range or of the wrong kind."""
        for name in ("max_error_px", "max_homography_error_px", "max_depth_baselines"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if not (is_int(self.min_inliers) and self.min_inliers >= 1):
            raise ValueError(f"min_inliers must be an integer >= 1, got {self.min_inliers!r}")
        for name in ("min_E_F_inlier_ratio", "max_H_inlier_ratio"):
            value = getattr(self, name)
            if not (is_real(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        angle = self.min_triangulation_angle_deg
        if not (is_real(angle) and 0.0 <= angle < 180.0):
            raise ValueError(f"min_triangulation_angle_deg must lie in [0, 180), got {angle!r}")
        # confidence, max_iterations, local_optimization and seed are RANSAC's; let it judge them.
        self.ransac_options(self.max_error_px).check()

    def ransac_options(self, max_error: float) -> RansacOptions:
        """The ``RansacOptions`` for one model with inlier threshold ``max_error`` (pixels)."""
        return RansacOptions(
            max_error=max_error,
            confidence=self.confidence,
            min_iterations=min(10, self.max_iterations) if is_int(self.max_iterations) else 10,
            max_iterations=self.max_iterations,
            local_optimization=self.local_optimization,
            # A model below min_inliers is rejected anyway, which bounds the samples a hopeless pair costs.
            min_inliers=self.min_inliers if is_int(self.min_inliers) and self.min_inliers >= 0 else 0,
            seed=self.seed,
        )


class _RobustFit:
    """Properties shared by the RANSAC results below, which all have ``ransac`` and ``inlier_mask`` fields."""

    @property
    def success(self) -> bool:
        return self.ransac.success

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inlier_mask))


@dataclass(frozen=True, eq=False)
class FundamentalResult(_RobustFit):
    """A robust fundamental matrix: F (3, 3) with x2ᵀ·F·x1 = 0 and ‖F‖_F = 1, or None when RANSAC failed;
    inlier_mask (N,) bool; ransac: the ``RansacResult`` (iterations, score, success, message)."""

    F: np.ndarray | None
    inlier_mask: np.ndarray
    ransac: RansacResult


@dataclass(frozen=True, eq=False)
class EssentialResult(_RobustFit):
    """A robust essential matrix and the pose it gives.

    E (3, 3) with y2ᵀ·E·y1 = 0 on normalised coordinates and singular values (1, 1, 0), or None when RANSAC
    failed; inlier_mask (N,) bool; cam2_from_cam1: the ``Rigid3`` chosen by cheirality on the inliers (‖t‖ = 1), or
    None; in_front (N,) bool: inliers triangulated in front of both cameras under that pose; ransac: the
    ``RansacResult``.
    """

    E: np.ndarray | None
    inlier_mask: np.ndarray
    cam2_from_cam1: Rigid3 | None
    in_front: np.ndarray
    ransac: RansacResult


@dataclass(frozen=True, eq=False)
class HomographyResult(_RobustFit):
    """A robust homography: H (3, 3) with x2 ~ H·x1, or None when RANSAC failed; inlier_mask (N,) bool; ransac."""

    H: np.ndarray | None
    inlier_mask: np.ndarray
    ransac: RansacResult


@dataclass(frozen=True, eq=False)
class RelativePose:
    """The pose of an essential matrix chosen by cheirality, and the two-view triangulation under it.

    cam2_from_cam1: ``Rigid3`` with ‖t‖ = 1 (the baseline is the unit of length). in_front (N,) bool: points of the
    mask triangulated in front of both cameras, at depths below ``max_depth_baselines``. points3d (N, 3): DLT
    triangulation in the camera-1 frame (NaN outside the mask; huge or inf for parallel rays).
    triangulation_angle_deg (N,): angle between the two viewing rays at each point, degrees (0 for points at
    infinity, NaN outside the mask). candidate_counts (4,) int: points in front under each candidate of
    ``decompose_essential``.
    """

    cam2_from_cam1: Rigid3
    in_front: np.ndarray
    points3d: np.ndarray
    triangulation_angle_deg: np.ndarray
    candidate_counts: np.ndarray


class TwoViewConfiguration(enum.Enum):
    """What relates two views (COLMAP's TwoViewGeometry::ConfigurationType, PLANAR_OR_PANORAMIC folded in).

    CALIBRATED: E fits, with a usable baseline. UNCALIBRATED: F fits (no cameras, or E does not fit them).
    PLANAR: H explains most matches of a pair with parallax (a plane; without cameras it may also be a rotation).
    PANORAMIC: H explains most matches and there is no parallax: a pure rotation. DEGENERATE: too few inliers.
    """

    CALIBRATED = "calibrated"
    UNCALIBRATED = "uncalibrated"
    PLANAR = "planar"
    PANORAMIC = "panoramic"
    DEGENERATE = "degenerate"


@dataclass(frozen=True, eq=False)
class TwoViewGeometry:
    """The model chosen for a pair by ``estimate_two_view_geometry``.

    configuration: a ``TwoViewConfiguration``. F, E, H (3, 3) or None: the models with enough support to count
    (E only with cameras). inlier_mask (N,) bool: the matches of the chosen model (all False when DEGENERATE).
    cam2_from_cam1: E's ``Rigid3`` (‖t‖ = 1) for CALIBRATED pairs and for PLANAR pairs whose E fits (for a plane
    it may be the twin of the true pose), the best pure rotation (t = 0) for PANORAMIC ones, else None.
    num_inliers: count of inlier_mask. message: the decision, in words, with the inlier counts.
    median_triangulation_angle_deg: the angle that decided, in degrees: for CALIBRATED the median triangulation
    angle of E's inliers in front, for PLANAR / PANORAMIC with cameras the parallax angle ‖t‖/d; else NaN.
    """

    configuration: TwoViewConfiguration
    F: np.ndarray | None
    E: np.ndarray | None
    H: np.ndarray | None
    inlier_mask: np.ndarray
    cam2_from_cam1: Rigid3 | None
    num_inliers: int
    message: str
    median_triangulation_angle_deg: float = math.nan


# ---------------------------------------------------------------------------------------------------------------
# RANSAC estimators
# ---------------------------------------------------------------------------------------------------------------


@register_estimator("fundamental")
class FundamentalEstimator:
    """RANSAC estimator of F over pixel correspondences x1, x2 (N, 2); residuals: squared Sampson distance, px².

    A ``BatchEstimator``: ``estimate_batch`` / ``residuals_batch`` run the same 7-point and Sampson kernels over a
    block of minimal samples per call.
    """

    min_sample_size = 7

    def __init__(self, x1, x2) -> None:
        self.x1, self.x2 = _check_correspondences(x1, x2)

    def estimate(self, data_indices) -> list[np.ndarray]:
        """F matrices through the indexed correspondences (K,): 7-point for K = 7, 8-point for K ≥ 8."""
        idx = np.asarray(data_indices, dtype=np.intp)
        a, b = self.x1[idx], self.x2[idx]
        try:
            if len(idx) == 7:
                models = _fundamental_7point_checked(a, b)[1]
            elif len(idx) >= 8:
                models = [fundamental_8point(a, b)]
            else:
                return []
        except _SAMPLE_ERRORS:
            return []
        return [F for F in models if np.all(np.isfinite(F))]

    def residuals(self, F) -> np.ndarray:
        """Squared Sampson distance (N,) in px²."""
        return _sampson(F, self.x1, self.x2)  # the data were validated once, in __init__

    def estimate_batch(self, samples) -> tuple[np.ndarray, np.ndarray]:
        """The 7-point F of each minimal sample (B, 7): (F (M, 3, 3), owner (M,)); 1 to 3 per sample, none for a
        degenerate one."""
        return _fundamental_7point_samples(self.x1, self.x2, samples)

    def residuals_batch(self, F) -> np.ndarray:
        """``residuals`` of each F (M, 3, 3): (M, N) in px²."""
        return _sampson_batch(F, self.x1, self.x2)


@register_estimator("essential")
class EssentialEstimator:
    """RANSAC estimator of E over normalised coordinates y1, y2 (N, 2); residuals in px² via focal > 0.

    Residual: ``essential_sampson_error`` × focal², so that RANSAC's threshold is in pixels; focal is the mean focal
    length of the two cameras. ``refine`` runs Levenberg–Marquardt on the Sampson distance of the inliers over the
    pose (rotation and translation direction, 5 degrees of freedom). A ``BatchEstimator``: ``estimate_batch`` /
    ``residuals_batch`` run the same collinearity test, 5-point and Sampson kernels over a block of minimal samples.
    """

    min_sample_size = 5

    def __init__(self, y1, y2, focal: float) -> None:
        self.y1, self.y2 = _check_correspondences(y1, y2, ("y1", "y2"))
        if not (is_real(focal) and math.isfinite(focal) and focal > 0):
            raise ValueError(f"focal must be positive and finite, got {focal!r}")
        self.focal = float(focal)

    def estimate(self, data_indices) -> list[np.ndarray]:
        """E matrices through the indexed correspondences (K,): 5-point for K = 5; 8-point and 5-point least
        squares for K > 5 (only the latter for K < 8). Points all on one line in either image give []."""
        idx = np.asarray(data_indices, dtype=np.intp)
        a, b = self.y1[idx], self.y2[idx]
        if len(idx) < 5 or collinear(a, _COLLINEAR_TOL) or collinear(b, _COLLINEAR_TOL):
            return []
        models: list[np.ndarray] = []
        if len(idx) >= 8:
            try:
                models.append(essential_8point(a, b))
            except _SAMPLE_ERRORS:
                pass
        try:
            models.extend(_essential_5point_checked(a, b))
        except _SAMPLE_ERRORS:
            pass
        return [E for E in models if np.all(np.isfinite(E))]

    def residuals(self, E) -> np.ndarray:
        """Squared Sampson distance (N,) scaled to px² by focal²."""
        return _sampson(E, self.y1, self.y2) * (self.focal * self.focal)

    def estimate_batch(self, samples) -> tuple[np.ndarray, np.ndarray]:
        """The 5-point E of each minimal sample (B, 5): (E (M, 3, 3), owner (M,)); up to 10 per sample, none for a
        degenerate one or one with its points on a line in either image (as in ``estimate``)."""
        return _essential_5point_samples(self.y1, self.y2, samples, _COLLINEAR_TOL)

    def residuals_batch(self, E) -> np.ndarray:
        """``residuals`` of each E (M, 3, 3): (M, N) in px²."""
        return _sampson_batch(E, self.y1, self.y2, self.focal * self.focal)

    def refine(self, E, inlier_indices) -> np.ndarray | None:
        """E refined on the inliers (K,) by Levenberg–Marquardt over the pose; None when it cannot be refined."""
        idx = np.asarray(inlier_indices, dtype=np.intp)
        if len(idx) < 6:
            return None
        try:
            R0, t0 = decompose_essential(E)[0]
        except _SAMPLE_ERRORS:
            return None
        basis = np.ascontiguousarray(np.linalg.svd(t0[None, :])[2][1:])  # (2, 3), orthonormal to t0
        E_out = np.empty((3, 3))
        iterations = _essential_kernels.refine_essential(
            np.ascontiguousarray(R0), np.ascontiguousarray(t0), basis, self.y1[idx], self.y2[idx],
            _REFINE_MAX_ITERATIONS, _REFINE_FUNCTION_TOLERANCE, E_out)
        if iterations < 0 or not np.all(np.isfinite(E_out)):
            return None
        return E_out


@register_estimator("homography")
class HomographyEstimator:
    """RANSAC estimator of H over pixel correspondences x1, x2 (N, 2); residuals: symmetric transfer error, px².

    The minimal solver is the 4-point DLT on coordinates normalised once for all data (H&Z §4.4.4), rejecting
    samples with three collinear points; more points go to ``homography_dlt``. Residuals equal
    ``homography_transfer_error(H, x1, x2, symmetric=True)``, inf for a singular H. A ``BatchEstimator``:
    ``estimate_batch`` / ``residuals_batch`` run the same 4-point and transfer-error kernels over a block of samples.
    """

    min_sample_size = 4

    def __init__(self, x1, x2) -> None:
        self.x1, self.x2 = _check_correspondences(x1, x2)
        try:
            self._n1, self._T1 = normalize_points(self.x1, name="x1")
            self._n2, self._T2 = normalize_points(self.x2, name="x2")
        except ValueError:  # no data, or one image's points coincide: every minimal sample is degenerate anyway
            self._n1, self._T1, self._n2, self._T2 = self.x1.copy(), np.eye(3), self.x2.copy(), np.eye(3)
        self._T2_inv = np.linalg.inv(self._T2)

    def estimate(self, data_indices) -> list[np.ndarray]:
        """H through the indexed correspondences (K ≥ 4,): 4-point DLT for K = 4, ``homography_dlt`` for more."""
        idx = np.asarray(data_indices, dtype=np.intp)
        if len(idx) < 4:
            return []
        if len(idx) == 4:
            H = np.empty((3, 3))
            ok = _homography_kernels.homography_4point(self._n1[idx], self._n2[idx], self._T1, self._T2_inv,
                                                       _COLLINEAR_AREA, H)
            return [H] if ok else []
        try:
            H = homography_dlt(self.x1[idx], self.x2[idx])
        except _SAMPLE_ERRORS:
            return []
        return [H] if np.all(np.isfinite(H)) else []

    def residuals(self, H) -> np.ndarray:
        """‖x2 − H·x1‖² + ‖x1 − H⁻¹·x2‖² (N,) in px²; inf for every datum when H is singular."""
        out = np.empty(len(self.x1))
        _homography_kernels.transfer_errors(np.ascontiguousarray(H, dtype=np.float64), self.x1, self.x2, True, out)
        return out

    def estimate_batch(self, samples) -> tuple[np.ndarray, np.ndarray]:
        """The 4-point H of each minimal sample (B, 4): (H (M, 3, 3), owner (M,)); degenerate samples give none."""
        samples = np.ascontiguousarray(samples, dtype=np.intp)
        H = np.empty((len(samples), 3, 3))
        ok = np.zeros(len(samples), dtype=np.bool_)
        _homography_kernels.homography_4point_batch(self._n1, self._n2, samples, self._T1, self._T2_inv,
                                                    _COLLINEAR_AREA, H, ok)
        return H[ok], np.flatnonzero(ok)

    def residuals_batch(self, H) -> np.ndarray:
        """``residuals`` of each H (M, 3, 3): (M, N) in px²."""
        out = np.empty((len(H), len(self.x1)))
        _homography_kernels.transfer_errors_batch(np.ascontiguousarray(H, dtype=np.float64), self.x1, self.x2, True,
                                                  out)
        return out


# ---------------------------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------------------------


def estimate_fundamental(x1, x2, options: TwoViewOptions | None = None) -> FundamentalResult:
    """Robust F by LO-RANSAC: x1, x2 (N, 2) pixels -> ``FundamentalResult`` (F (3, 3) or None, inlier_mask (N,)).

    Threshold: ``options.max_error_px`` on the Sampson distance. Fewer than 7 correspondences, or no non-degenerate
    sample, gives ``success = False`` with a message. Raises ValueError for bad shapes, non-finite values or
    mismatched lengths.
    """
    opts = _options(options)
    x1, x2 = _check_correspondences(x1, x2)
    result = ransac(FundamentalEstimator(x1, x2), len(x1), opts.ransac_options(opts.max_error_px))
    return FundamentalResult(result.model, result.inlier_mask.copy(), result)


def estimate_homography(x1, x2, options: TwoViewOptions | None = None) -> HomographyResult:
    """Robust H by LO-RANSAC: x1, x2 (N, 2) pixels -> ``HomographyResult`` (H (3, 3) or None, inlier_mask (N,)).

    Threshold: ``options.max_homography_error_px`` on the root of the symmetric transfer error. Fewer than 4
    correspondences, or no non-degenerate sample, gives ``success = False`` with a message. Raises ValueError for
    bad shapes, non-finite values or mismatched lengths.
    """
    opts = _options(options)
    x1, x2 = _check_correspondences(x1, x2)
    return _homography(x1, x2, opts, opts.min_inliers)


def _homography(x1: np.ndarray, x2: np.ndarray, opts: TwoViewOptions, min_inliers: int) -> HomographyResult:
    """``estimate_homography`` on validated input, its RANSAC told that an H below min_inliers is of no use."""
    ransac_options = dataclasses.replace(opts.ransac_options(opts.max_homography_error_px), min_inliers=min_inliers)
    result = ransac(HomographyEstimator(x1, x2), len(x1), ransac_options)
    return HomographyResult(result.model, result.inlier_mask.copy(), result)


def estimate_essential(
    x1, x2, camera1: Camera, camera2: Camera, options: TwoViewOptions | None = None
) -> EssentialResult:
    """Robust E by LO-RANSAC and its pose by cheirality: x1, x2 (N, 2) pixels -> ``EssentialResult``.

    camera1, camera2: the ``Camera`` of each image; pixels are unprojected (distortion removed) to normalised
    coordinates, and the Sampson threshold ``options.max_error_px`` is converted with the mean focal length of the
    two cameras. After RANSAC the pose is the candidate that puts most inliers in front of both cameras. Fewer than
    5 correspondences, or no model, gives ``success = False`` (E and cam2_from_cam1 None) with a message.
    Correspondences that do not unproject to finite coordinates are outliers. Raises ValueError for bad shapes,
    non-finite values or mismatched lengths, TypeError when a camera is not a ``Camera``.
    """
    opts = _options(options)
    x1, x2 = _check_correspondences(x1, x2)
    y1, y2, valid, focal = _normalized(x1, x2, camera1, camera2)
    result, _ = _essential(y1, y2, valid, focal, opts)
    return result


def recover_pose(E, x1, x2, camera1: Camera, camera2: Camera, inlier_mask=None,
                 max_depth_baselines: float = 1000.0) -> RelativePose:
    """The pose cam2_from_cam1 of E with most points in front of both cameras: E (3, 3), x1, x2 (N, 2) pixels.

    E relates normalised coordinates, y2ᵀ·E·y1 = 0 (E = K2ᵀ·F·K1 for pinhole cameras); the cameras unproject
    the pixels. inlier_mask (N,) bool selects the points that vote and are triangulated (default: all). Each of the
    four decompositions triangulates the points; a point is in front when 0 < depth < max_depth_baselines in both
    cameras. Returns ``RelativePose`` (‖t‖ = 1). A pure rotation has no point in front of any candidate: check
    ``in_front.any()``. Raises ValueError for bad shapes or values, DegenerateConfigurationError (a ValueError)
    when rank E < 2, TypeError when a camera is not a ``Camera``.
    """
    E = as_array("E", E, (3, 3))
    x1, x2 = _check_correspondences(x1, x2)
    if not (is_real(max_depth_baselines) and max_depth_baselines > 0):
        raise ValueError(f"max_depth_baselines must be positive, got {max_depth_baselines!r}")
    mask = np.ones(len(x1), dtype=bool) if inlier_mask is None else as_array(
        "inlier_mask", inlier_mask, (len(x1),), dtype=bool)
    y1, y2, valid, _ = _normalized(x1, x2, camera1, camera2)
    return _relative_pose(E, y1, y2, mask & valid, float(max_depth_baselines))


def estimate_two_view_geometry(
    x1, x2, camera1: Camera | None = None, camera2: Camera | None = None, options: TwoViewOptions | None = None
) -> TwoViewGeometry:
    """COLMAP-style model selection for one image pair: x1, x2 (N, 2) pixels -> ``TwoViewGeometry``.

    Fits F and H, and E when both cameras are given (see the module docstring) unless F and H both drew enough
    samples to rule out min_inliers (E's inliers would fit one of them). When F has min_inliers, H is fitted last
    and its RANSAC stops once it has ruled out an H that would make the pair planar-looking (more than
    max_H_inlier_ratio times the inliers of the model chosen below), so its inlier count and matrix are the best
    found rather than the best there is. With n_E, n_F, n_H the inlier counts and
    m = ``options.min_inliers``:
    - cameras, n_E ≥ m and n_E ≥ min_E_F_inlier_ratio·n_F: planar-looking when n_H > max_H_inlier_ratio·n_E, else
      CALIBRATED;
    - otherwise n_F ≥ m: planar-looking when n_H > max_H_inlier_ratio·n_F, else UNCALIBRATED;
    - otherwise n_H ≥ m: planar-looking;
    - otherwise DEGENERATE.
    A planar-looking pair with cameras is PANORAMIC when its parallax angle is below min_triangulation_angle_deg,
    else PLANAR; without cameras it is PLANAR (a plane and a pure rotation then look alike). The parallax angle of
    a planar-looking pair is ‖t‖/d in degrees, baseline over the distance of camera 1 from the plane, which bounds
    the triangulation angle of the plane's points: for the homography Ĥ = R + t·nᵀ/d between normalised
    coordinates, scaled to middle singular value 1, ‖t‖/d = σ1 − σ3. Unlike the triangulation angles under E's
    pose it is the same for both poses that a plane admits (E's two-fold planar ambiguity), and it is 0 for a pure
    rotation, whose E leaves t undetermined. The inlier mask is that of the chosen model (H's for PLANAR /
    PANORAMIC when it has more). cam2_from_cam1 is E's pose for CALIBRATED and PLANAR pairs with cameras (for a
    plane possibly its twin), the best pure rotation (t = 0) of H's inliers for PANORAMIC ones, else None. Raises
    ValueError for bad shapes, non-finite values, mismatched lengths or only one camera; TypeError for a camera
    that is not a ``Camera``.
    """
    opts = _options(options)
    x1, x2 = _check_correspondences(x1, x2)
    if (camera1 is None) != (camera2 is None):
        raise ValueError("give both cameras or neither")
    n = len(x1)
    m, max_h = opts.min_inliers, opts.max_H_inlier_ratio
    f_res = estimate_fundamental(x1, x2, opts)
    n_f = f_res.num_inliers if f_res.success else 0
    e_res, pose, normalized, e_skipped = None, None, None, False
    if camera1 is not None:
        y1, y2, valid, focal = _normalized(x1, x2, camera1, camera2)
        normalized = (y1, y2, valid)
    if n_f >= m:
        # F holds the pair: H now only decides whether it is planar, so its RANSAC need only rule out an H with
        # more than max_H_inlier_ratio times the chosen model's inliers (the floor of RansacOptions.min_inliers).
        # On a forward-facing set (LLFF fern) H drew 645 samples a pair for that; with the floor a few dozen.
        if normalized is not None:
            e_res, pose = _essential(*normalized, focal, opts)
        n_e = e_res.num_inliers if e_res is not None and e_res.success else 0
        n_ref = n_e if n_e >= m and n_e >= opts.min_E_F_inlier_ratio * n_f else n_f
        h_res = _homography(x1, x2, opts, max(m, int(max_h * n_ref) + 1))
    else:
        h_res = estimate_homography(x1, x2, opts)
        e_skipped = normalized is not None and _none_can_have(f_res, h_res, m, opts)
        if normalized is not None and not e_skipped:
            e_res, pose = _essential(*normalized, focal, opts)
    n_h = h_res.num_inliers if h_res.success else 0
    n_e = e_res.num_inliers if e_res is not None and e_res.success else 0
    F = f_res.F if n_f else None
    H = h_res.H if n_h else None
    E = e_res.E if n_e else None
    counts = f"F {n_f}, H {n_h}" + (f", E {n_e}" if e_res is not None else "") + f" inliers of {n}"

    def result(config, mask, cam2_from_cam1, message, angle=math.nan):
        mask = np.zeros(n, dtype=bool) if mask is None else mask.copy()
        return TwoViewGeometry(config, F, E, H, mask, cam2_from_cam1, int(np.count_nonzero(mask)),
                               f"{message} ({counts})", angle)

    def planar_or_panoramic(mask, why: str, pose_if_planar):
        if normalized is None:
            return result(TwoViewConfiguration.PLANAR, mask, None,
                          f"planar or panoramic (no cameras to tell them apart): {why}")
        y1, y2, valid = normalized
        inl = h_res.inlier_mask & valid
        parallax = _plane_parallax_deg(y1[inl], y2[inl], H, camera1, camera2)
        if parallax < opts.min_triangulation_angle_deg:
            rotation = Rigid3(_rotation_from_bearings(y1[inl], y2[inl]), np.zeros(3))
            return result(TwoViewConfiguration.PANORAMIC, mask, rotation,
                          f"panoramic: {why}, and the parallax angle ‖t‖/d = {parallax:.2f}° < "
                          f"{opts.min_triangulation_angle_deg}°", parallax)
        return result(TwoViewConfiguration.PLANAR, mask, pose_if_planar,
                      f"planar: {why}; parallax angle ‖t‖/d = {parallax:.2f}°", parallax)

    if e_res is not None and n_e >= m and n_e >= opts.min_E_F_inlier_ratio * n_f:
        if n_h > max_h * n_e:
            mask = h_res.inlier_mask if n_h > n_e else e_res.inlier_mask
            return planar_or_panoramic(mask, f"H explains {n_h / n_e:.0%} of E's inliers (> {max_h:.0%})",
                                       e_res.cam2_from_cam1)
        angle = _median_angle(pose)
        return result(TwoViewConfiguration.CALIBRATED, e_res.inlier_mask, e_res.cam2_from_cam1,
                      f"calibrated: H explains {n_h / n_e:.0%} of E's inliers; median triangulation angle "
                      f"{angle:.2f}°", angle)
    why_not_e = ""
    if e_res is not None:
        why_not_e = (f"; E has too few inliers ({n_e} < {m})" if n_e < m else
                     f"; E keeps only {n_e / n_f:.0%} of F's inliers (< {opts.min_E_F_inlier_ratio:.0%}), so the "
                     "cameras do not fit the matches")
    if n_f >= m:
        if n_h > max_h * n_f:
            mask = h_res.inlier_mask if n_h > n_f else f_res.inlier_mask
            return planar_or_panoramic(mask, f"H explains {n_h / n_f:.0%} of F's inliers (> {max_h:.0%})"
                                       f"{why_not_e}", None)
        return result(TwoViewConfiguration.UNCALIBRATED, f_res.inlier_mask, None, f"uncalibrated{why_not_e}")
    if n_h >= m:
        return planar_or_panoramic(h_res.inlier_mask, f"only H has enough inliers (F has {n_f} < {m})"
                                   f"{why_not_e}", None)
    return result(TwoViewConfiguration.DEGENERATE, None, None,
                  f"degenerate: no model has min_inliers = {m} inliers; F: {f_res.ransac.message}; "
                  f"H: {h_res.ransac.message}" + (f"; E: {e_res.ransac.message}" if e_res is not None else "")
                  + ("; E not fitted: F and H sampled enough to rule out min_inliers" if e_skipped else ""))


# ---------------------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------------------


def _none_can_have(f_res: FundamentalResult, h_res: HomographyResult, m: int, opts: TwoViewOptions) -> bool:
    """Whether F and H both stopped short of ``max_iterations`` with fewer than m inliers, so that E cannot have m.

    Stopping early means each drew enough samples to find, with probability ``confidence``, a model holding m
    inliers had there been one (``RansacOptions.min_inliers``). E's inliers fit the fundamental matrix
    K2⁻ᵀ·E·K1⁻¹ (the same Sampson distance in pixels), or, for a plane, whose 7-point samples are degenerate for
    F, a homography. So E is not fitted, and a hopeless pair (most pairs of a large unordered set) costs two
    RANSACs instead of three: the 5-point samples are the costliest of all. A RANSAC that ran to max_iterations
    proves nothing (F's 7-point samples at a 20 % inlier ratio need far more than 10,000 draws, where E's 5-point
    ones still find the pose), and E then runs as before."""
    def ruled_out(res) -> bool:
        found = res.num_inliers if res.success else 0
        return found < m and res.ransac.iterations < opts.max_iterations
    return ruled_out(f_res) and ruled_out(h_res)


def _options(options: TwoViewOptions | None) -> TwoViewOptions:
    opts = TwoViewOptions() if options is None else options
    if not isinstance(opts, TwoViewOptions):
        raise TypeError(f"options must be a TwoViewOptions, got {type(opts).__name__}")
    opts.check()
    return opts


def _check_correspondences(x1, x2, names: tuple[str, str] = ("x1", "x2")) -> tuple[np.ndarray, np.ndarray]:
    """Validate two (N, 2) finite arrays of the same length."""
    a = as_array(names[0], x1, (None, 2))
    b = as_array(names[1], x2, (None, 2))
    if len(a) != len(b):
        raise ValueError(f"{names[0]} and {names[1]} must hold the same number of points, got {len(a)} and {len(b)}")
    return a, b


def _mean_focal(camera1: Camera, camera2: Camera) -> float:
    focals = []
    for cam in (camera1, camera2):
        idx = get_camera_model(cam.model).focal_indices()
        focals.append(float(np.mean(np.abs(cam.params[idx]))) if idx else 1.0)
    return float(np.mean(focals))


def _normalized(x1: np.ndarray, x2: np.ndarray, camera1: Camera, camera2: Camera):
    """Unproject validated pixels: (y1 (N, 2), y2 (N, 2), valid (N,) bool, mean focal); invalid rows are 0."""
    for name, cam in (("camera1", camera1), ("camera2", camera2)):
        if not isinstance(cam, Camera):
            raise TypeError(f"{name} must be a raybundle Camera, got {type(cam).__name__}")
    with np.errstate(all="ignore"):
        y1, y2 = unproject(camera1, x1), unproject(camera2, x2)
    valid = np.all(np.isfinite(y1), axis=1) & np.all(np.isfinite(y2), axis=1)
    y1[~valid] = 0.0
    y2[~valid] = 0.0
    return y1, y2, valid, _mean_focal(camera1, camera2)


def _essential(y1, y2, valid, focal, opts: TwoViewOptions) -> tuple[EssentialResult, RelativePose | None]:
    """RANSAC for E on the valid normalised correspondences, then the pose of the winner on its inliers."""
    n = len(y1)
    idx = np.flatnonzero(valid)
    res = ransac(EssentialEstimator(y1[idx], y2[idx], focal), len(idx), opts.ransac_options(opts.max_error_px))
    mask = np.zeros(n, dtype=bool)
    mask[idx] = res.inlier_mask
    if res.inlier_mask.size != n:
        res = RansacResult(res.model, mask.copy(), res.num_inliers, res.score, res.iterations,
                           res.num_inliers / n if n else 0.0, res.success, res.message)
    if res.model is None:
        return EssentialResult(None, mask, None, np.zeros(n, dtype=bool), res), None
    try:
        pose = _relative_pose(res.model, y1, y2, mask, opts.max_depth_baselines)
    except DegenerateConfigurationError:
        return EssentialResult(res.model, mask, None, np.zeros(n, dtype=bool), res), None
    return EssentialResult(res.model, mask, pose.cam2_from_cam1, pose.in_front, res), pose


def _relative_pose(E, y1: np.ndarray, y2: np.ndarray, mask: np.ndarray, max_depth: float) -> RelativePose:
    """Cheirality on the masked normalised correspondences, then triangulation and angles under the winner."""
    n = len(y1)
    chosen = select_pose_by_cheirality(E, y1[mask], y2[mask], max_depth=max_depth)
    R, t = chosen.rotation, chosen.translation
    in_front = np.zeros(n, dtype=bool)
    in_front[mask] = chosen.in_front
    points = np.full((n, 3), np.nan)
    angles = np.full(n, np.nan)
    if np.any(mask):
        X = triangulate_two_view(R, t, y1[mask], y2[mask]).points
        centres = np.vstack([np.zeros(3), -R.T @ t])
        with np.errstate(all="ignore"):
            a = np.degrees(triangulation_angle(centres, X))
        points[mask] = X
        angles[mask] = np.where(np.isfinite(a), a, 0.0)
    return RelativePose(Rigid3(R, t), in_front, points, angles, chosen.counts)


def _median_angle(pose: RelativePose | None) -> float:
    """Median triangulation angle (degrees) of the points in front; 0 when none is (no parallax)."""
    if pose is None or not np.any(pose.in_front):
        return 0.0
    return float(np.median(pose.triangulation_angle_deg[pose.in_front]))


def _bearings(y: np.ndarray) -> np.ndarray:
    h = np.column_stack([y, np.ones(len(y))])
    return h / np.linalg.norm(h, axis=1, keepdims=True)


def _rotation_from_bearings(y1: np.ndarray, y2: np.ndarray) -> np.ndarray:
    """The rotation R (3, 3) minimising Σ‖b2 − R·b1‖² over unit bearings (orthogonal Procrustes / Kabsch)."""
    return nearest_rotation(_bearings(y2).T @ _bearings(y1))


def _plane_parallax_deg(y1: np.ndarray, y2: np.ndarray, H: np.ndarray, camera1: Camera, camera2: Camera) -> float:
    """‖t‖/d in degrees from the homography of normalised coordinates y1, y2 (K, 2) of H's inliers.

    Ĥ = R + t·nᵀ/d scaled to σ2 = 1 has ‖t‖/d = σ1 − σ3 (from ĤᵀĤ's determinant and trace, for a plane on the
    same side of both centres). Ĥ is the DLT of the normalised inliers (so distortion is removed), or K2⁻¹·H·K1
    from the pinhole part of the cameras when those are degenerate.
    """
    try:
        Hn = homography_dlt(y1, y2)
    except (ValueError, np.linalg.LinAlgError):
        K1, K2 = _pinhole_matrix(camera1), _pinhole_matrix(camera2)
        Hn = np.linalg.solve(K2, H @ K1)
    s = np.linalg.svd(Hn, compute_uv=False)
    return math.degrees((s[0] - s[2]) / s[1]) if s[1] > 0 else math.inf


def _pinhole_matrix(camera: Camera) -> np.ndarray:
    fx, fy, cx, cy = (get_camera_model(camera.model).expand @ camera.params)[:4]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
