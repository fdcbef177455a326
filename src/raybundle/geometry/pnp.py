"""Camera pose from 3D–2D correspondences (perspective-n-point): linear, minimal and refined.

- ``pnp_dlt``: camera resection by the normalised DLT of Hartley & Zisserman, 2nd ed., §7.1 (points in both
  spaces normalised as in §4.4.4), on normalised image coordinates, so that P ~ [R | t]. The left 3 × 3 block is
  projected onto SO(3) by SVD, the sign is chosen so that the points lie in front, and t is re-solved by linear
  least squares from x × (R·X + t) = 0 given R.
- ``p3p``: the minimal three-point problem after Lambda Twist (M. Persson & K. Nordberg, "Lambda Twist: An Accurate
  Fast Robust Perspective Three Point (P3P) Solver", ECCV 2018). The depths Λ satisfy two homogeneous quadrics
  D1, D2 (differences of the distance constraints); a degenerate member D0 = D1 + γ·D2 of their pencil (a root
  of the cubic det(D1 + γ·D2) = 0) factors into two planes through the origin; intersecting each plane with D2
  gives up to four depth vectors, which are scaled by the distance constraints, polished by Gauss–Newton, and
  turned into poses by aligning the camera-frame and world-frame triangles. ``p3p_batch`` solves many samples in
  one call; both run as numba kernels (``_p3p_kernels``).
- ``refine_pose``: Levenberg–Marquardt on the reprojection error (Nielsen's damping schedule; Madsen, Nielsen &
  Tingleff 2004, §3.2) with the analytic Jacobians of ``raybundle.camera.img_from_cam``, the left-multiplicative
  rotation update R ← exp([δθ]×)·R, t ← t + δt of the bundle adjuster, optionally also the focal length.

Poses are cam_from_world: x_cam = R·x_world + t, camera centre C = −Rᵀt.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from raybundle._validation import as_array
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _p3p_kernels, _pose_kernels
from raybundle.geometry.point_sets import normalize_points
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import nearest_rotation, skew
from raybundle.geometry.triangulation import PointRefinementOptions

__all__ = [
    "P3PBatch",
    "Pose",
    "PoseRefinement",
    "PoseRefinementOptions",
    "ResectionOptions",
    "p3p",
    "p3p_batch",
    "pnp_dlt",
    "refine_pose",
]

# Marquardt's damping scales diag(JᵀJ) clamped to this range (Ceres's min_lm_diagonal, max_lm_diagonal).
_LM_DIAGONAL = (1e-6, 1e32)
# The most poses P3P returns: two planes of the degenerate conic, each meeting the other quadric twice.
_MAX_P3P_SOLUTIONS = 4
_REFINE_MESSAGES = {
    _pose_kernels.MAX_ITERATIONS: "maximum number of iterations reached",
    _pose_kernels.GRADIENT_TOLERANCE: "gradient tolerance reached",
    _pose_kernels.PARAMETER_TOLERANCE: "parameter tolerance reached",
    _pose_kernels.FUNCTION_TOLERANCE: "function tolerance reached",
}


class Pose(NamedTuple):
    """A cam_from_world pose, x_cam = R·x_world + t: R (3, 3) rotation, t (3,). Unpacks as ``R, t = pose``."""

    R: np.ndarray
    t: np.ndarray

    @property
    def center(self) -> np.ndarray:
        """Camera centre (3,) in the world frame, −Rᵀt."""
        return -self.R.T @ self.t

    def to_rigid(self) -> Rigid3:
        """The pose as a ``Rigid3`` cam_from_world."""
        return Rigid3(self.R, self.t)


class P3PBatch(NamedTuple):
    """Poses of ``p3p_batch``: R (S, 4, 3, 3), t (S, 4, 3), of which [s, :counts[s]] are set; counts (S,) int."""

    R: np.ndarray
    t: np.ndarray
    counts: np.ndarray


@dataclass
class ResectionOptions:
    """How ``pnp_dlt`` recognises degenerate input.

    degeneracy_tolerance: the 2N × 12 system has no unique solution (e.g. coplanar points) when its
        second-smallest singular value is below this fraction of the largest (1e-8).
    """

    degeneracy_tolerance: float = 1e-8

    def check(self) -> None:
        """Raise ValueError for a bad tolerance."""
        if not (np.isfinite(self.degeneracy_tolerance) and self.degeneracy_tolerance >= 0.0):
            raise ValueError(f"degeneracy_tolerance must be finite and >= 0, got {self.degeneracy_tolerance}")


def pnp_dlt(points3d, points2d, options: ResectionOptions | None = None) -> Pose:
    """Linear pose from N ≥ 6 correspondences by the normalised DLT (Hartley & Zisserman §7.1).

    points3d (N, 3) world points; points2d (N, 2) normalised image coordinates (x/z, y/z in the camera frame,
    e.g. from ``raybundle.camera.unproject``). Returns the ``Pose`` (R, t). Raises ValueError for bad shapes,
    N < 6 or non-finite values, and DegenerateConfigurationError (a ValueError) when the points do not determine
    the camera matrix (e.g. all 3D points coplanar or collinear).
    """
    opts = ResectionOptions() if options is None else options
    opts.check()
    X = as_array("points3d", points3d, (None, 3))
    x = as_array("points2d", points2d, (X.shape[0], 2))
    n = X.shape[0]
    if n < 6:
        raise ValueError(f"pnp_dlt needs at least 6 correspondences, got {n}")
    Xn, U = normalize_points(X, 3, "points3d")
    xn, T = normalize_points(x, 2, "points2d")
    Xh = np.column_stack([Xn, np.ones(n)])
    # Two rows of x × P·X = 0 per point (H&Z eq. 7.2).
    A = np.zeros((2 * n, 12))
    A[0::2, 4:8] = -Xh
    A[0::2, 8:12] = xn[:, 1:2] * Xh
    A[1::2, 0:4] = Xh
    A[1::2, 8:12] = -xn[:, 0:1] * Xh
    _, s, vh = np.linalg.svd(A, full_matrices=False)
    if s[-2] < opts.degeneracy_tolerance * s[0]:
        raise DegenerateConfigurationError(
            "the 3D points do not determine the camera matrix (coplanar or collinear?); "
            "use a homography-based or minimal solver instead"
        )
    P = np.linalg.solve(T, vh[-1].reshape(3, 4) @ U)
    Xw = np.column_stack([X, np.ones(n)])
    if np.sum(Xw @ P[2]) < 0.0:
        P = -P
    R = nearest_rotation(P[:, :3])
    # Given R, t solves [x]×·t = −[x]×·R·X in least squares.
    S = skew(np.column_stack([x, np.ones(n)]))  # (N, 3, 3)
    rhs = -np.einsum("nij,nj->ni", S, X @ R.T)
    t, *_ = np.linalg.lstsq(S.reshape(3 * n, 3), rhs.reshape(3 * n), rcond=None)
    return Pose(R, t)


def p3p(points3d, bearings) -> list[Pose]:
    """All poses (up to four) that map three world points onto three bearing rays (Lambda Twist, ECCV 2018).

    points3d (3, 3) world points, one per row; bearings (3, 3) camera-frame ray directions, one per row (unit
    vectors; others are normalised). Returns a list of ``Pose`` (R, t) with every point at positive depth along
    its ray; empty when no real solution exists. Raises ValueError for bad shapes or non-finite values, and
    DegenerateConfigurationError (a ValueError) for collinear or coincident world points or parallel bearings.
    """
    X = as_array("points3d", points3d, (3, 3))
    y = as_array("bearings", bearings, (3, 3))
    R = np.empty((_MAX_P3P_SOLUTIONS, 3, 3))
    t = np.empty((_MAX_P3P_SOLUTIONS, 3))
    status, index, count = _p3p_kernels.p3p(np.ascontiguousarray(X), np.ascontiguousarray(y), R, t)
    if status == _p3p_kernels.ZERO_BEARING:
        raise ValueError(f"bearings[{index}] has zero length")
    if status == _p3p_kernels.COLLINEAR:
        raise DegenerateConfigurationError("the three world points are collinear or coincide")
    if status == _p3p_kernels.PARALLEL:
        raise DegenerateConfigurationError("two bearings are parallel")
    return [Pose(R[k], t[k]) for k in range(count)]


def p3p_batch(points3d, bearings) -> P3PBatch:
    """``p3p`` on S samples at once: points3d (S, 3, 3) world points, bearings (S, 3, 3) rays, one per row.

    Returns ``P3PBatch(R (S, 4, 3, 3), t (S, 4, 3), counts (S,) int)``: sample s has the poses (R[s, k], t[s, k])
    for k < counts[s] (the rest is unset). A degenerate sample (collinear points, parallel bearings) gets
    counts[s] = 0 instead of raising. Raises ValueError for bad shapes, non-finite values or a zero-length bearing.
    """
    X = as_array("points3d", points3d, (None, 3, 3))
    y = as_array("bearings", bearings, X.shape)
    zero = np.argwhere(np.all(y == 0.0, axis=2))
    if len(zero):
        raise ValueError(f"bearings[{int(zero[0, 0])}, {int(zero[0, 1])}] has zero length")
    R = np.empty((len(X), _MAX_P3P_SOLUTIONS, 3, 3))
    t = np.empty((len(X), _MAX_P3P_SOLUTIONS, 3))
    counts = np.zeros(len(X), dtype=np.int64)
    _p3p_kernels.p3p_batch(np.ascontiguousarray(X), np.ascontiguousarray(y), R, t, counts)
    return P3PBatch(R, t, counts)


@dataclass
class PoseRefinementOptions(PointRefinementOptions):
    """How ``refine_pose`` minimises the reprojection error (names and meanings follow Ceres).

    max_num_iterations: Levenberg–Marquardt iterations (steps tried, accepted or not) (20).
    function_tolerance: stop when an accepted step lowers the cost by at most this fraction (1e-10).
    gradient_tolerance: stop when ‖Jᵀr‖∞ ≤ gradient_tolerance (1e-10).
    parameter_tolerance: stop when ‖δ‖ ≤ parameter_tolerance·(‖x‖ + parameter_tolerance), x = (rotation
        vector, t, focal) (1e-10).
    initial_damping: the first λ in (JᵀJ + λ·diag(JᵀJ))·δ = −Jᵀr (1e-4, Ceres's 1 / initial trust radius).
    min_relative_decrease: a step is accepted when the cost falls by at least this fraction of the decrease
        predicted by the linear model (1e-3).
    """

    max_num_iterations: int = 20
    min_relative_decrease: float = 1e-3

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        super().check()
        if not (np.isfinite(self.min_relative_decrease) and self.min_relative_decrease >= 0.0):
            raise ValueError(f"min_relative_decrease must be finite and >= 0, got {self.min_relative_decrease}")


@dataclass
class PoseRefinement:
    """What ``refine_pose`` found.

    R (3, 3), t (3,): the refined cam_from_world pose; focal: the refined focal length (the model's ``f``, or
    ``fx`` with fy/fx kept) or None when it was held fixed; camera: the camera with that focal (the input camera
    when it was fixed); rms_px, initial_rms_px: RMS pixel distance of the observations after and before;
    iterations: LM iterations run; converged: whether a tolerance was met; message: why it stopped.
    """

    R: np.ndarray
    t: np.ndarray
    focal: float | None
    rms_px: float
    initial_rms_px: float
    iterations: int
    converged: bool
    camera: Camera
    message: str

    @property
    def pose(self) -> Pose:
        return Pose(self.R, self.t)


def refine_pose(
    R,
    t,
    points3d,
    points2d,
    camera: Camera,
    refine_focal: bool = False,
    iterations: int | None = None,
    options: PoseRefinementOptions | None = None,
) -> PoseRefinement:
    """Refine a pose by Levenberg–Marquardt on the reprojection error of 3D–2D correspondences.

    R (3, 3), t (3,) the starting cam_from_world pose; points3d (N, 3) world points; points2d (N, 2) observed
    pixels; camera the intrinsics (any model of ``raybundle.camera.CAMERA_MODELS``). The rotation is updated on
    the left, R ← exp([δθ]×)·R, and t ← t + δt. refine_focal also refines the focal length: the model's ``f``,
    or fx and fy together with their ratio kept. iterations overrides ``options.max_num_iterations``.
    Needs N ≥ 3 (N ≥ 4 with refine_focal). Returns a ``PoseRefinement``. Raises ValueError for bad shapes,
    non-finite values, a non-rotation R, too few points, bad options, or refine_focal with a model that has no
    focal length.
    """
    opts = PoseRefinementOptions() if options is None else options
    if iterations is not None:
        opts = dataclasses.replace(opts, max_num_iterations=iterations)
    opts.check()
    start = Rigid3(R, t)
    X = as_array("points3d", points3d, (None, 3))
    obs = as_array("points2d", points2d, (X.shape[0], 2))
    need = 4 if refine_focal else 3
    if X.shape[0] < need:
        raise ValueError(f"refine_pose needs at least {need} correspondences, got {X.shape[0]}")
    spec = get_camera_model(camera.model)
    focal_idx = spec.focal_indices()
    if refine_focal and not focal_idx:
        raise ValueError(f"camera model {camera.model} has no focal length to refine")
    params0 = camera.params.copy()
    f0 = float(params0[focal_idx[0]]) if focal_idx else 0.0
    if refine_focal and not f0 > 0.0:
        raise ValueError(f"the focal length must be positive to refine it, got {f0}")
    ratios = params0[focal_idx] / f0 if refine_focal else np.zeros(0)

    def camera_with(f: float) -> Camera:
        if not refine_focal:
            return camera
        params = params0.copy()
        params[focal_idx] = f * ratios
        return Camera(camera.model, params, camera.width, camera.height)

    expand = spec.expand
    g0 = expand @ params0
    # (fx, fy) of the general model per unit focal: refining f keeps fy/fx, as the numpy models define f.
    focal_ratio = g0[:2] / f0 if refine_focal else np.ones(2)
    Rm, tv = start.rotation.copy(), start.translation.copy()
    settings = np.array([opts.max_num_iterations, opts.function_tolerance, opts.gradient_tolerance,
                         opts.parameter_tolerance, opts.initial_damping, opts.min_relative_decrease], dtype=float)
    info = np.empty(5)
    _pose_kernels.refine_pose_lm(g0, focal_ratio, refine_focal, np.ascontiguousarray(X), np.ascontiguousarray(obs),
                                 Rm, tv, settings, info)
    f, cost0, cost, it, status = float(info[0]), info[1], info[2], int(info[3]), int(info[4])
    if status == _pose_kernels.BAD_START:
        raise ValueError("some points lie on the camera plane (depth 0) at the starting pose")
    n_obs = X.shape[0]
    initial_rms = float(np.sqrt(2.0 * cost0 / n_obs))
    converged = status != _pose_kernels.MAX_ITERATIONS
    message = _REFINE_MESSAGES[status]
    return PoseRefinement(
        R=Rm,
        t=tv,
        focal=float(f) if refine_focal else None,
        rms_px=float(np.sqrt(2.0 * cost / n_obs)),
        initial_rms_px=initial_rms,
        iterations=it,
        converged=converged,
        camera=camera_with(f),
        message=message,
    )
