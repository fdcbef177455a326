"""Camera calibration from views of a planar board: Zhang's closed form, then bundle adjustment.

The closed form (``raybundle.calibration.zhang``, Zhang 2000 §3.1–3.3) initialises one OPENCV camera (fx, fy,
cx, cy, k1, k2, p1, p2) shared by all views and one pose per view; ``raybundle.optim.bundle.bundle_adjust`` then
minimises the reprojection error over all of them with the board points held constant (Zhang §3.3, "maximum
likelihood estimation"). This is the objective of OpenCV's ``calibrateCamera`` with ``CALIB_FIX_K3``. The
standard deviations come from σ²·(JᵀJ)⁻¹ (``raybundle.optim.covariance``), as OpenCV's
``calibrateCameraExtended`` reports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raybundle._threads import thread_limits
from raybundle.calibration.zhang import ZhangOptions, check_views, zhang_calibration
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import img_from_cam
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import matrix_to_rotvec
from raybundle.optim.bundle import bundle_adjust
from raybundle.optim.config import BundleConfig
from raybundle.optim.covariance import CovarianceOptions, parameter_covariance
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import BundleSummary, Termination
from raybundle.scene.bundle_problem import BundleProblem, Observations

__all__ = ["CalibrationOptions", "CalibrationResult", "calibrate_camera"]

MODEL = "OPENCV"
PARAM_NAMES = get_camera_model(MODEL).param_names


def _default_solver() -> SolverOptions:
    # Calibration problems are tiny (6 per view + 8), so solve them to convergence: the defaults' function
    # tolerance of 1e-6 would stop a few hundredths of a pixel short in the principal point. One numba thread:
    # on ~1000 observations waking the thread pool costs more than it saves (16 views: 27 ms on one thread,
    # 40-850 ms on two busy cores).
    return SolverOptions(max_num_iterations=200, function_tolerance=1e-14, gradient_tolerance=1e-14,
                         parameter_tolerance=1e-14, num_threads=1)


@dataclass
class CalibrationOptions:
    """Options of ``calibrate_camera``.

    fixed_params: OPENCV parameter names held at their initial value during refinement, e.g. ("p1", "p2") for
        no tangential distortion or ("k1", "k2", "p1", "p2") for a pinhole camera (the distortion starts at 0
        unless ``zhang.estimate_distortion``). Default: none.
    zhang: options of the closed-form initialisation.
    solver: options of the bundle adjustment (default: up to 200 iterations, tolerances 1e-14, one numba thread;
        numba's thread count is restored afterwards).
    covariance: options of the covariance (σ² from the residuals by default).
    """

    fixed_params: tuple[str, ...] = ()
    zhang: ZhangOptions = field(default_factory=ZhangOptions)
    solver: SolverOptions = field(default_factory=_default_solver)
    covariance: CovarianceOptions = field(default_factory=CovarianceOptions)

    def check(self) -> None:
        """Raise ValueError for a bad option."""
        for name in self.fixed_params:
            if name not in PARAM_NAMES:
                raise ValueError(f"fixed_params names {name!r}; the OPENCV parameters are {', '.join(PARAM_NAMES)}")
        if len(set(self.fixed_params)) == len(PARAM_NAMES):
            raise ValueError("fixed_params holds every parameter; nothing would be calibrated")
        self.zhang.check()
        self.solver.check()
        self.covariance.check()


@dataclass
class CalibrationResult:
    """A calibrated camera and what was measured on the way.

    camera: ``Camera("OPENCV", (fx, fy, cx, cy, k1, k2, p1, p2), width, height)``.
    cam_from_board: one ``Rigid3`` per view (x_cam = R·X_board + t, in the board's unit).
    rms: RMS reprojection error in pixels over all corners, sqrt(Σ‖e‖² / N) as OpenCV reports it;
    per_view_rms (V,): the same per view.
    std: standard deviation of each camera parameter by name (0 for held parameters);
    covariance (8, 8): their covariance in the model's order.
    initial_K (3, 3), initial_distortion (2,): Zhang's closed-form K and k1, k2.
    summary: the bundle adjuster's summary.
    """

    camera: Camera
    cam_from_board: list[Rigid3]
    rms: float
    per_view_rms: np.ndarray
    std: dict[str, float]
    covariance: np.ndarray
    initial_K: np.ndarray
    initial_distortion: np.ndarray
    summary: BundleSummary

    @property
    def K(self) -> np.ndarray:
        """The refined intrinsic matrix (3, 3)."""
        fx, fy, cx, cy = self.camera.params[:4]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """(k1, k2, p1, p2) (4,), OpenCV's distCoeffs without k3."""
        return self.camera.params[4:].copy()


def _check_image_size(image_size) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
    if width < 1 or height < 1 or (width, height) != tuple(image_size):
        raise ValueError(f"image_size must be two positive integers (width, height), got {image_size!r}")
    return width, height


def calibrate_camera(corners, board, image_size, options: CalibrationOptions | None = None) -> CalibrationResult:
    """Calibrate one camera from V ≥ 3 views of a planar board.

    corners: V arrays (N, 2) of detected pixels (e.g. from ``detect_chessboard``); board (N, 3): the board points
    with z = 0 in the same order (``board_points``); image_size: (width, height) in pixels.
    Raises ValueError for bad input, DegenerateConfigurationError (a ValueError) when the views do not determine
    the intrinsics, and RuntimeError when the refinement fails.
    """
    opts = CalibrationOptions() if options is None else options
    opts.check()
    width, height = _check_image_size(image_size)
    views, b = check_views(corners, board, opts.zhang.min_views)
    init = zhang_calibration(views, b, opts.zhang)
    K = init.K
    params = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *init.distortion, 0.0, 0.0])
    n_views, n_pts = len(views), b.shape[0]
    poses = np.array([np.r_[matrix_to_rotvec(p.rotation), p.translation] for p in init.cam_from_board])
    obs = Observations(image=np.repeat(np.arange(n_views), n_pts), point=np.tile(np.arange(n_pts), n_views),
                       xy=np.concatenate(views))
    problem = BundleProblem([Camera(MODEL, params, width, height)], np.zeros(n_views, dtype=np.int64), poses,
                            b.copy(), obs)
    config = BundleConfig(constant_points=set(range(n_pts)), constant_intrinsics={0: list(opts.fixed_params)})
    # The covariance's eigendecomposition is of a ~100×100 matrix: a BLAS thread pool only adds wake-ups (seen: 28 ms
    # instead of 1 ms on two busy cores), as bundle_adjust notes for its own solves. Its kernels run on the solver's
    # numba threads.
    with thread_limits(numba_threads=opts.solver.num_threads, blas_threads=1):
        summary = bundle_adjust(problem, config, opts.solver)
        if summary.termination is Termination.FAILURE or not np.isfinite(summary.final_cost):
            raise RuntimeError(f"calibration refinement failed: {summary.message}")
        cov = parameter_covariance(problem, config, opts.covariance)
    camera = problem.cameras[0]
    intr_cov = cov.intrinsics(0)
    std = dict(zip(PARAM_NAMES, (float(s) for s in np.sqrt(np.maximum(np.diag(intr_cov), 0.0))), strict=True))
    cam_from_board = [Rigid3.from_rotvec(p[:3], p[3:]) for p in problem.cam_from_world]
    sq = np.zeros(n_views)
    for v, pose in enumerate(cam_from_board):
        uv = img_from_cam(camera, pose.apply(b)).uv
        sq[v] = np.sum((uv - views[v]) ** 2)
    return CalibrationResult(
        camera=Camera(MODEL, camera.params, width, height),
        cam_from_board=cam_from_board,
        rms=float(np.sqrt(sq.sum() / (n_views * n_pts))),
        per_view_rms=np.sqrt(sq / n_pts),
        std=std,
        covariance=intr_cov,
        initial_K=K,
        initial_distortion=init.distortion.copy(),
        summary=summary,
    )
