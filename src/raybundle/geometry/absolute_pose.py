"""Robust absolute camera pose (camera resection) from 2D–3D correspondences with outliers.

``estimate_absolute_pose`` runs LO-RANSAC (``raybundle.robust.ransac``) over ``AbsolutePoseEstimator``: minimal
samples are solved by P3P on unit bearing vectors (Lambda Twist; Persson & Nordberg, ECCV 2018), non-minimal
samples by the normalised DLT on normalised image coordinates (Hartley & Zisserman, 2nd ed., §7.1) followed by a
few Gauss–Newton steps on the pixel reprojection error, and hypotheses are scored by the squared reprojection error
in pixels. The winner is refined by Levenberg–Marquardt on its inliers (``raybundle.geometry.pnp.refine_pose``),
optionally together with the focal length, and its inliers are re-classified under the refined pose until they no
longer change, as COLMAP's ``EstimateAbsolutePose`` / ``RefineAbsolutePose`` pair does (Schönberger & Frahm,
"Structure-from-Motion Revisited", CVPR 2016).

Poses are cam_from_world: x_cam = R·x_world + t, camera centre C = −Rᵀt; pixels have (0, 0) at the centre of the
top-left pixel. Distortion is handled through the camera model: bearings come from ``raybundle.camera.unproject``
and residuals from ``raybundle.camera.img_from_cam``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from raybundle._validation import as_array, is_int
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import unproject
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _pose_kernels
from raybundle.geometry.pnp import Pose, PoseRefinement, PoseRefinementOptions, p3p, pnp_dlt, refine_pose
from raybundle.geometry.rigid import Rigid3
from raybundle.robust.ransac import RansacOptions, RansacResult, ransac, register_estimator

__all__ = [
    "AbsolutePoseEstimator",
    "AbsolutePoseOptions",
    "AbsolutePoseRefinement",
    "AbsolutePoseResult",
    "estimate_absolute_pose",
    "refine_absolute_pose",
]

# Gauss–Newton (LM with small damping) steps that polish a non-minimal linear estimate.
_NONMINIMAL_STEPS = 3
# pnp_dlt needs this many correspondences; smaller non-minimal samples use P3P on a spread-out triple.
_DLT_MIN_POINTS = 6
# Levenberg–Marquardt iterations when RANSAC's local optimisation refines a new best pose.
_LO_REFINE_ITERATIONS = 5
# ... on at most this many of its inliers.
_LO_REFINE_MAX_POINTS = 100
# Refine / re-classify rounds after RANSAC; each stops early when the inlier set no longer changes.
_REFINE_ROUNDS = 4
# Fewer correspondences than this leave the pose ambiguous (P3P has up to four solutions).
_MIN_CORRESPONDENCES = 4


def _squared_errors(pose: Pose, points3d: np.ndarray, points2d: np.ndarray, camera: Camera) -> np.ndarray:
    """Squared pixel distances (N,) between observations and projections; +inf for points not in front (z ≤ 0).

    pose (R, t) cam_from_world; points3d (N, 3) world points; points2d (N, 2) pixels; camera any model. The inputs
    are not re-validated (this is the inner loop of RANSAC); use ``estimate_absolute_pose`` for checked input.
    """
    return _general_squared_errors(pose, points3d, points2d, get_camera_model(camera.model).expand @ camera.params)


def _general_squared_errors(pose: Pose, points3d: np.ndarray, points2d: np.ndarray, general: np.ndarray):
    """``_squared_errors`` with the camera given by its general parameters (8,); inputs C-contiguous float64."""
    out = np.empty(points3d.shape[0])
    R, t = pose
    _pose_kernels.pose_squared_errors(general, np.ascontiguousarray(R, dtype=float),
                                      np.ascontiguousarray(t, dtype=float), points3d, points2d, out)
    return out


@register_estimator("absolute_pose")
class AbsolutePoseEstimator:
    """RANSAC ``Estimator`` (with ``refine``) of a cam_from_world ``Pose`` from N 2D–3D correspondences.

    points3d (N, 3) world points; points2d (N, 2) observed pixels; camera the intrinsics (any model of
    ``raybundle.camera.CAMERA_MODELS``, distortion included). Models are ``raybundle.geometry.pnp.Pose``.

    - minimal (4 indices): P3P on the first three unit bearings, keeping the pose that best fits the fourth;
    - non-minimal (K > 4): ``pnp_dlt`` on normalised coordinates when K ≥ 6 and the points are not coplanar,
      otherwise P3P on a well-spread triple of them (the solution that best fits all K), then a few Gauss–Newton
      steps on the pixel error of all K;
    - residuals: squared reprojection error in px (N,), +inf behind the camera;
    - refine: Levenberg–Marquardt (``refine_pose``) on the inliers.

    Degenerate samples (collinear points, parallel bearings, coplanar points for the DLT) give no model. A
    ``BatchEstimator``: ``estimate_batch`` / ``residuals_batch`` solve and score blocks of minimal samples in numba,
    with poses as [R | t] (3, 4) arrays. Raises ValueError for bad shapes or non-finite values.
    """

    min_sample_size = 4

    def __init__(self, points3d, points2d, camera: Camera) -> None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
        self.points3d = as_array("points3d", points3d, (None, 3))
        self.points2d = as_array("points2d", points2d, (self.points3d.shape[0], 2))
        self.camera = camera
        self.general = get_camera_model(camera.model).expand @ camera.params
        self._lo_settings = _kernel_settings(PoseRefinementOptions(max_num_iterations=_LO_REFINE_ITERATIONS))
        self._converge_settings = _kernel_settings(PoseRefinementOptions())
        self._p3p_R, self._p3p_t = np.empty((4, 3, 3)), np.empty((4, 3))  # scratch for the P3P kernel
        self.normalized = unproject(camera, self.points2d)
        rays = np.column_stack([self.normalized, np.ones(self.points3d.shape[0])])
        with np.errstate(invalid="ignore"):
            self.bearings = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        # Pixels whose undistortion failed (outside the model's valid domain) never enter a sample's fit.
        self.usable = np.all(np.isfinite(self.bearings), axis=1)

    @property
    def num_data(self) -> int:
        return int(self.points3d.shape[0])

    def estimate(self, data_indices: np.ndarray) -> list[Pose]:
        """Poses fitted to the indexed correspondences (K,) int, K ≥ 4; [] for a degenerate sample."""
        idx = np.asarray(data_indices, dtype=np.intp)
        idx = idx[self.usable[idx]]
        if idx.size < self.min_sample_size:
            return []
        try:
            if idx.size == self.min_sample_size:
                return self._minimal(idx)
            return self._nonminimal(idx)
        except DegenerateConfigurationError:
            return []

    def _minimal(self, idx: np.ndarray) -> list[Pose]:
        """P3P on the first three, and of its up to four poses the one that best fits the fourth point: RANSAC then
        scores one pose per sample instead of four (as OpenCV's SOLVEPNP_P3P does). The batch kernel on one
        sample: the data were validated once, and a degenerate sample just gives no pose."""
        models, _ = self.estimate_batch(idx[None, :])
        return [_as_pose(m) for m in models]

    def _nonminimal(self, idx: np.ndarray) -> list[Pose]:
        X, uv = self.points3d[idx], self.points2d[idx]
        pose = None
        if idx.size >= _DLT_MIN_POINTS:
            try:
                pose = pnp_dlt(X, self.normalized[idx])
            except DegenerateConfigurationError:
                pose = None  # e.g. a planar scene: fall back to P3P below
        if pose is None:
            triple = _spread_triple(X)
            candidates = p3p(X[triple], self.bearings[idx[triple]])
            if not candidates:
                return []
            costs = [float(np.sum(_general_squared_errors(p, X, uv, self.general))) for p in candidates]
            pose = candidates[int(np.argmin(costs))]
        if not np.all(np.isfinite(_general_squared_errors(pose, X, uv, self.general))):
            return [pose]  # some points behind the camera: LM cannot start here, let scoring judge the pose
        try:
            return [refine_pose(pose.R, pose.t, X, uv, self.camera, iterations=_NONMINIMAL_STEPS).pose]
        except ValueError:
            return [pose]

    def residuals(self, model: Pose) -> np.ndarray:
        """Squared reprojection errors (N,) in px² of every correspondence under ``model``; +inf behind it."""
        return _general_squared_errors(_as_pose(model), self.points3d, self.points2d, self.general)

    def estimate_batch(self, samples) -> tuple[np.ndarray, np.ndarray]:
        """``estimate`` on a block of minimal samples (B, 4): poses as [R | t] (M, 3, 4) and their samples (M,)."""
        samples = np.ascontiguousarray(samples, dtype=np.intp)
        R = np.empty((len(samples), 3, 3))
        t = np.empty((len(samples), 3))
        ok = np.zeros(len(samples), dtype=np.bool_)
        _pose_kernels.p3p_fourth_batch(self.points3d, self.bearings, self.points2d, self.usable, samples,
                                       self.general, R, t, ok)
        return np.concatenate([R[ok], t[ok, :, None]], axis=2), np.flatnonzero(ok)

    def residuals_batch(self, models) -> np.ndarray:
        """``residuals`` of M poses [R | t] (M, 3, 4): (M, N) in px²."""
        models = np.asarray(models, dtype=float)
        out = np.empty((len(models), self.num_data))
        _pose_kernels.pose_squared_errors_batch(self.general, np.ascontiguousarray(models[:, :, :3]),
                                                np.ascontiguousarray(models[:, :, 3]), self.points3d,
                                                self.points2d, out)
        return out

    def refine(self, model: Pose, inlier_indices: np.ndarray, converge: bool = False) -> Pose | None:
        """``model`` refined by Levenberg–Marquardt on the inliers (K,) int; None when that is not possible.

        RANSAC refines every new best model, so this calls the kernel directly (the data were validated once) and
        stops after a few iterations unless ``converge`` (``PoseRefinementOptions``' defaults).
        """
        idx = np.asarray(inlier_indices, dtype=np.intp)
        if idx.size < self.min_sample_size:
            return None
        if not converge and idx.size > _LO_REFINE_MAX_POINTS:
            # An evenly spread subset fixes six parameters as well as all inliers do, at a fraction of the cost.
            idx = idx[np.linspace(0, idx.size - 1, _LO_REFINE_MAX_POINTS).astype(np.intp)]
        model = _as_pose(model)
        R, t = np.array(model.R, dtype=float), np.array(model.t, dtype=float)
        info = np.empty(5)
        _pose_kernels.refine_pose_lm(self.general, np.ones(2), False, self.points3d[idx], self.points2d[idx], R, t,
                                     self._converge_settings if converge else self._lo_settings, info)
        if int(info[4]) == _pose_kernels.BAD_START or not np.isfinite(info[2]):
            return None
        return Pose(R, t)


def _as_pose(model) -> Pose:
    """A ``Pose`` from a Pose or from RANSAC's batch form, an [R | t] (3, 4) array."""
    if isinstance(model, Pose):
        return model
    m = np.asarray(model, dtype=float)
    return Pose(m[:, :3].copy(), m[:, 3].copy())


def _kernel_settings(o: PoseRefinementOptions) -> np.ndarray:
    return np.array([o.max_num_iterations, o.function_tolerance, o.gradient_tolerance, o.parameter_tolerance,
                     o.initial_damping, o.min_relative_decrease], dtype=float)


def _spread_triple(X: np.ndarray) -> np.ndarray:
    """Indices (3,) of a well-spread, non-collinear triple of X (K, 3): farthest pair, then largest triangle."""
    centroid = X.mean(axis=0)
    i = int(np.argmax(np.sum((X - centroid) ** 2, axis=1)))
    j = int(np.argmax(np.sum((X - X[i]) ** 2, axis=1)))
    area = np.linalg.norm(np.cross(X[j] - X[i], X - X[i]), axis=1)
    return np.array([i, j, int(np.argmax(area))])


@dataclass(frozen=True)
class AbsolutePoseOptions:
    """How ``estimate_absolute_pose`` samples, scores and refines.

    max_error_px: inlier threshold on the reprojection error, in pixels. Default 4.0.
    confidence: RANSAC's probability of drawing at least one all-inlier sample, in (0, 1). Default 0.999.
    max_iterations: RANSAC samples drawn at most. Default 10000.
    min_iterations: RANSAC samples drawn at least. Default 0, as COLMAP's ``min_num_trials``: the adaptive count
        at the given confidence is the stopping rule.
    min_inliers: fewer inliers than this (≥ 4) is a failure. Default 6.
    seed: an int, None (fresh entropy) or a ``numpy.random.Generator`` for the sampling. Default 0: reproducible.
    local_optimization: run LO-RANSAC on every new best model. Default True.
    refine: refine the winner by Levenberg–Marquardt on its inliers and re-classify them. Default True.
    refine_focal: also refine the focal length (the model's ``f``, or fx and fy with their ratio kept); needs
        ``refine``. Default False.
    """

    max_error_px: float = 4.0
    confidence: float = 0.999
    max_iterations: int = 10000
    min_iterations: int = 0
    min_inliers: int = 6
    seed: int | np.random.Generator | None = 0
    local_optimization: bool = True
    refine: bool = True
    refine_focal: bool = False

    def ransac_options(self) -> RansacOptions:
        """The ``RansacOptions`` these options imply."""
        return RansacOptions(
            max_error=self.max_error_px,
            confidence=self.confidence,
            max_iterations=self.max_iterations,
            min_iterations=self.min_iterations,
            local_optimization=self.local_optimization,
            min_inliers=self.min_inliers if isinstance(self.min_inliers, int) and self.min_inliers >= 0 else 0,
            # A refined P3P hypothesis beats a DLT fit on the inliers, and one LM refinement costs ~0.1 ms.
            lo_refit=False,
            seed=self.seed,
        )

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        self.ransac_options().check()
        if not is_int(self.min_inliers):
            raise ValueError(f"min_inliers must be an integer, got {self.min_inliers!r}")
        if self.min_inliers < _MIN_CORRESPONDENCES:
            raise ValueError(f"min_inliers must be >= {_MIN_CORRESPONDENCES}, got {self.min_inliers}")
        for name in ("refine", "refine_focal"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.refine_focal and not self.refine:
            raise ValueError("refine_focal needs refine=True")


@dataclass(frozen=True, eq=False)
class AbsolutePoseResult:
    """What ``estimate_absolute_pose`` found.

    cam_from_world: the pose (None on failure); inlier_mask (N,) bool: correspondences within max_error_px of the
    final pose (all False on failure); num_inliers: their count; rms_px: RMS reprojection error over the inliers
    (NaN on failure); ransac: the underlying ``RansacResult`` (before refinement); success; message: what happened,
    in words; focal: the refined focal length when refine_focal was set (else None).
    """

    cam_from_world: Rigid3 | None
    inlier_mask: np.ndarray
    num_inliers: int
    rms_px: float
    ransac: RansacResult
    success: bool
    message: str
    focal: float | None = None


@dataclass
class AbsolutePoseRefinement(PoseRefinement):
    """A ``PoseRefinement`` (R, t, focal, camera, rms_px, ...) that also gives the pose as a ``Rigid3``."""

    @property
    def cam_from_world(self) -> Rigid3:
        """The refined pose x_cam = R·x_world + t."""
        return Rigid3(self.R, self.t)


def refine_absolute_pose(
    cam_from_world: Rigid3,
    points3d,
    points2d,
    camera: Camera,
    refine_focal: bool = False,
    options: PoseRefinementOptions | None = None,
) -> AbsolutePoseRefinement:
    """Refine a pose by Levenberg–Marquardt on the reprojection error (``raybundle.geometry.pnp.refine_pose``).

    cam_from_world: the starting pose; points3d (N, 3) world points; points2d (N, 2) observed pixels (inliers
    only: the cost is not robust); camera: the intrinsics; refine_focal: also refine the focal length (then the
    result's ``camera`` carries it). Needs N ≥ 3 (N ≥ 4 with refine_focal). Returns an ``AbsolutePoseRefinement``
    (its ``cam_from_world`` is the refined Rigid3). Raises TypeError when cam_from_world is not a Rigid3 and
    ValueError for bad shapes, non-finite values, too few points, points on the camera plane or bad options.
    """
    if not isinstance(cam_from_world, Rigid3):
        raise TypeError(f"cam_from_world must be a Rigid3, got {type(cam_from_world).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    res = refine_pose(
        cam_from_world.rotation,
        cam_from_world.translation,
        points3d,
        points2d,
        camera,
        refine_focal=refine_focal,
        options=options,
    )
    return AbsolutePoseRefinement(**{f.name: getattr(res, f.name) for f in fields(PoseRefinement)})


def _failed(num_data: int, ransac_result: RansacResult, message: str) -> AbsolutePoseResult:
    return AbsolutePoseResult(
        cam_from_world=None,
        inlier_mask=np.zeros(num_data, dtype=bool),
        num_inliers=0,
        rms_px=math.nan,
        ransac=ransac_result,
        success=False,
        message=message,
    )


def estimate_absolute_pose(
    points3d, points2d, camera: Camera, options: AbsolutePoseOptions | None = None
) -> AbsolutePoseResult:
    """Robust cam_from_world pose from N 2D–3D correspondences with outliers (see the module docstring).

    points3d (N, 3) world points; points2d (N, 2) observed pixels; camera: the intrinsics (any model, distortion
    included); options: ``AbsolutePoseOptions`` (defaults when None). Returns an ``AbsolutePoseResult`` with
    inlier_mask (N,). Fewer than 4 correspondences, no model from RANSAC or fewer than ``min_inliers`` inliers
    give success=False with a message, not an error. Raises ValueError for bad shapes, mismatched lengths,
    NaN / inf values, bad options or refine_focal with a model without a focal length; TypeError when camera or
    options is of the wrong type.
    """
    opts = AbsolutePoseOptions() if options is None else options
    if not isinstance(opts, AbsolutePoseOptions):
        raise TypeError(f"options must be an AbsolutePoseOptions, got {type(opts).__name__}")
    opts.check()
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    X = as_array("points3d", points3d, (None, 3))
    uv = as_array("points2d", points2d, (None, 2))
    if uv.shape[0] != X.shape[0]:
        raise ValueError(f"points3d and points2d must have the same length, got {X.shape[0]} and {uv.shape[0]}")
    if opts.refine_focal and not get_camera_model(camera.model).focal_indices():
        raise ValueError(f"camera model {camera.model} has no focal length to refine")
    n = X.shape[0]
    if n < _MIN_CORRESPONDENCES:
        none = RansacResult(None, np.zeros(n, dtype=bool), 0, math.inf, 0, 0.0, False, "not run")
        return _failed(n, none, f"need at least {_MIN_CORRESPONDENCES} correspondences, got {n}")

    estimator = AbsolutePoseEstimator(X, uv, camera)
    rr = ransac(estimator, n, opts.ransac_options())
    if rr.model is None or not rr.success:
        return _failed(n, rr, f"RANSAC found no pose: {rr.message}")

    threshold_sq = float(opts.max_error_px) ** 2
    pose, cam, mask = _as_pose(rr.model), camera, rr.inlier_mask
    if opts.refine and np.count_nonzero(mask) >= _MIN_CORRESPONDENCES:
        for _ in range(_REFINE_ROUNDS):
            if opts.refine_focal:
                ref = refine_pose(pose.R, pose.t, X[mask], uv[mask], cam, refine_focal=True)
                pose, cam = ref.pose, ref.camera
            else:  # the same Levenberg–Marquardt without refine_pose's per-call checks (the data are checked)
                pose = estimator.refine(pose, np.flatnonzero(mask), converge=True) or pose
            new_mask = _squared_errors(pose, X, uv, cam) <= threshold_sq
            if np.array_equal(new_mask, mask) or np.count_nonzero(new_mask) < _MIN_CORRESPONDENCES:
                break
            mask = new_mask
    sq = _squared_errors(pose, X, uv, cam)
    mask = sq <= threshold_sq
    k = int(np.count_nonzero(mask))
    if k < opts.min_inliers:
        return _failed(n, rr, f"the best pose has {k} inliers of {n}, fewer than min_inliers = {opts.min_inliers}")
    focal = None
    if opts.refine_focal:
        spec = get_camera_model(cam.model)
        focal = float(cam.params[spec.focal_indices()[0]])
    rms = float(np.sqrt(np.mean(sq[mask])))
    refined = " after refinement" if opts.refine else ""
    return AbsolutePoseResult(
        cam_from_world=Rigid3(pose.R, pose.t),
        inlier_mask=mask,
        num_inliers=k,
        rms_px=rms,
        ransac=rr,
        success=True,
        message=f"{k} of {n} correspondences are inliers ({k / n:.1%}), RMS {rms:.3g} px{refined}; "
        f"RANSAC: {rr.iterations} samples",
        focal=focal,
    )
