"""Zhang's closed-form calibration from views of a plane (Z. Zhang, "A flexible new technique for camera
calibration", IEEE TPAMI 22(11), 2000).

Each view gives the homography H = λ·K·[r1 r2 t] from board (X, Y) to pixels (normalised DLT, Hartley &
Zisserman Alg. 4.2, from ``raybundle.geometry.homography``). Since r1, r2 are orthonormal, h1ᵀBh2 = 0 and
h1ᵀBh1 = h2ᵀBh2 for B = K⁻ᵀK⁻¹ (Zhang §3.1, eq. 8: v12ᵀb = 0, (v11 − v22)ᵀb = 0). With zero skew B12 = 0, so b
has five entries and the stacked system is solved by SVD; K follows from B by Zhang's Appendix B. Each view's
pose is r1 = λK⁻¹h1, r2 = λK⁻¹h2, r3 = r1 × r2, t = λK⁻¹h3 with R projected onto SO(3) by an SVD (Zhang App. C),
and, on request, k1, k2 from the linear least squares of Zhang §3.3 (eq. 13).

The pixels are moved by a similarity to centroid 0 and mean distance √2 before B is formed, because the entries
of B span many orders of magnitude in raw pixels and the system would be badly conditioned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.homography import HomographyOptions, homography_dlt
from raybundle.geometry.point_sets import normalize_points
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import nearest_rotation

__all__ = ["ZhangOptions", "ZhangResult", "check_views", "zhang_calibration"]


@dataclass
class ZhangOptions:
    """Options of ``zhang_calibration``.

    min_views: fewest views accepted (3: two already determine a zero-skew K, but leave nothing to check it).
    degeneracy_tolerance: the views are degenerate (boards parallel to each other, or too few distinct
        orientations) when the second-smallest singular value of the stacked constraint system is below this
        fraction of the largest (1e-9).
    estimate_distortion: also estimate k1, k2 linearly (Zhang §3.3, eq. 13); otherwise they are 0 (default).
        Off by default: K and the poses come from homographies fitted to the distorted corners, which absorb much
        of the distortion, and when the boards cover only the middle of the image the regression then gives k1 of
        the wrong sign (seen on OpenCV's sample boards: +0.02 against −0.31 after refinement).
    homography: options of the per-view ``homography_dlt``.
    """

    min_views: int = 3
    degeneracy_tolerance: float = 1e-9
    estimate_distortion: bool = False
    homography: HomographyOptions = field(default_factory=HomographyOptions)

    def check(self) -> None:
        """Raise ValueError for a bad option."""
        if int(self.min_views) != self.min_views or self.min_views < 2:
            raise ValueError(f"min_views must be an integer >= 2, got {self.min_views}")
        if not (np.isfinite(self.degeneracy_tolerance) and self.degeneracy_tolerance >= 0):
            raise ValueError(f"degeneracy_tolerance must be finite and >= 0, got {self.degeneracy_tolerance}")
        self.homography.check()


@dataclass
class ZhangResult:
    """Closed-form calibration: K (3, 3) with zero skew, distortion (2,) k1, k2, homographies (V, 3, 3)
    board → pixels, and cam_from_board: one ``Rigid3`` per view (x_cam = R·X_board + t)."""

    K: np.ndarray
    distortion: np.ndarray
    homographies: np.ndarray
    cam_from_board: list[Rigid3]


def check_views(corners, board, min_views: int = 3) -> tuple[list[np.ndarray], np.ndarray]:
    """Validate ``corners`` (a list of V arrays (N, 2)) against ``board`` (N, 3) planar points with z = 0.

    Returns float64 copies. Raises ValueError for too few views, bad shapes, non-finite values, or a board that
    does not lie in the plane z = 0.
    """
    b = as_array("board", board, (None, 3))
    if b.shape[0] < 4:
        raise ValueError(f"board must have at least 4 points, got {b.shape[0]}")
    if np.any(np.abs(b[:, 2]) > 1e-12 * max(1.0, float(np.abs(b).max()))):
        raise ValueError("board points must lie in the plane z = 0")
    if isinstance(corners, np.ndarray) and corners.ndim == 2:
        raise ValueError("corners must be a list of (N, 2) arrays, one per view; got a single (N, 2) array")
    views = [as_array(f"corners[{i}]", c, (b.shape[0], 2)) for i, c in enumerate(corners)]
    if len(views) < min_views:
        raise ValueError(f"calibration needs at least {min_views} views of the board, got {len(views)}")
    return views, b


def _v(H: np.ndarray, i: int, j: int) -> np.ndarray:
    """Zhang's v_ij (eq. 7) without the B12 entry: hᵢᵀBhⱼ = v_ijᵀ·(B11, B22, B13, B23, B33) when B12 = 0."""
    hi, hj = H[:, i], H[:, j]
    return np.array([hi[0] * hj[0], hi[1] * hj[1], hi[2] * hj[0] + hi[0] * hj[2],
                     hi[2] * hj[1] + hi[1] * hj[2], hi[2] * hj[2]])


def _intrinsics_from_b(b: np.ndarray) -> np.ndarray:
    """K (3, 3) from B = K⁻ᵀK⁻¹ up to scale (Zhang App. B with B12 = γ = 0)."""
    b11, b22, b13, b23, b33 = b if b[0] > 0 else -b
    if not (b11 > 0 and b22 > 0):
        raise DegenerateConfigurationError("the views do not determine a positive-definite B = K^-T K^-1; "
                                           "are the boards seen at enough different orientations?")
    v0 = -b23 / b22
    lam = b33 - (b13 * b13 / b11 + v0 * v0 * b22)
    if not lam > 0:
        raise DegenerateConfigurationError("the views do not determine a positive-definite B = K^-T K^-1; "
                                           "are the boards seen at enough different orientations?")
    alpha = np.sqrt(lam / b11)
    beta = np.sqrt(lam / b22)
    u0 = -b13 * alpha * alpha / lam
    return np.array([[alpha, 0.0, u0], [0.0, beta, v0], [0.0, 0.0, 1.0]])


def _pose_from_homography(K_inv: np.ndarray, H: np.ndarray) -> Rigid3:
    A = K_inv @ H
    lam = 2.0 / (np.linalg.norm(A[:, 0]) + np.linalg.norm(A[:, 1]))
    if A[2, 2] < 0:  # the board must lie in front of the camera (t_z > 0)
        lam = -lam
    r1, r2, t = lam * A[:, 0], lam * A[:, 1], lam * A[:, 2]
    return Rigid3(nearest_rotation(np.column_stack([r1, r2, np.cross(r1, r2)])), t)


def _radial_distortion(K: np.ndarray, poses: list[Rigid3], board: np.ndarray, views: list[np.ndarray]):
    """k1, k2 (2,) by the linear least squares of Zhang eq. 13 (pixel residuals of the undistorted model)."""
    rows, rhs = [], []
    for pose, obs in zip(poses, views, strict=True):
        xc = pose.apply(board)
        xy = xc[:, :2] / xc[:, 2:]
        ideal = xy @ K[:2, :2].T + K[:2, 2]
        r2 = np.sum(xy * xy, axis=1)
        d = ideal - K[:2, 2]
        rows.append(np.stack([d * r2[:, None], d * (r2 * r2)[:, None]], axis=-1).reshape(-1, 2))
        rhs.append((obs - ideal).reshape(-1))
    A, y = np.concatenate(rows), np.concatenate(rhs)
    k, *_ = np.linalg.lstsq(A, y, rcond=None)
    return k


def zhang_calibration(corners, board, options: ZhangOptions | None = None) -> ZhangResult:
    """Closed-form intrinsics K (zero skew), k1, k2 and per-view poses from V views of a planar board.

    corners: V arrays (N, 2) of pixels, one per view; board (N, 3): the board points, z = 0, in the same order.
    Raises ValueError for bad input or fewer than ``options.min_views`` views, and DegenerateConfigurationError
    (a ValueError) when the views do not determine K (e.g. boards all parallel to each other).
    """
    opts = ZhangOptions() if options is None else options
    opts.check()
    views, b = check_views(corners, board, opts.min_views)
    T = normalize_points(np.concatenate(views), name="corners")[1]
    Hs = np.stack([homography_dlt(b[:, :2], x, opts.homography) for x in views])
    rows = []
    for H in Hs:
        Hn = T @ H
        Hn = Hn / np.linalg.norm(Hn)
        rows.append(_v(Hn, 0, 1))
        rows.append(_v(Hn, 0, 0) - _v(Hn, 1, 1))
    _, s, vt = np.linalg.svd(np.array(rows))
    if s[-2] < opts.degeneracy_tolerance * s[0]:
        raise DegenerateConfigurationError(
            "the board views do not determine the intrinsics: the boards are (nearly) parallel to each other; "
            "tilt the board to different orientations"
        )
    K = np.linalg.solve(T, _intrinsics_from_b(vt[-1]))
    K /= K[2, 2]
    K_inv = np.linalg.inv(K)
    poses = [_pose_from_homography(K_inv, H) for H in Hs]
    dist = _radial_distortion(K, poses, b, views) if opts.estimate_distortion else np.zeros(2)
    return ZhangResult(K=K, distortion=dist, homographies=Hs, cam_from_board=poses)
