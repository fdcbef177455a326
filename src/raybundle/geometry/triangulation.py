"""Triangulation of 3D points seen by two or more calibrated views, vectorised over points.

- ``triangulate_dlt``: the homogeneous linear (DLT) method of Hartley & Zisserman, 2nd ed., §12.2. Each view's
  image points are first normalised by a similarity (centroid at 0, mean distance √2; H&Z §4.4.4) and the world
  frame by the cameras' centroid and spread, so that the batched SVD of the (2V × 4) systems is well conditioned.
- ``triangulate_midpoint``: the point with the least sum of squared distances to the rays (the mid-point method;
  Hartley & Sturm, "Triangulation", CVIU 68(2), 1997), from the 3 × 3 normal equations Σ (I − d·dᵀ)(X − C) = 0.
- ``refine_points``: minimises the reprojection error (H&Z §12.3, the geometric error) of every point by
  Levenberg–Marquardt on its own 3 × 3 normal equations, all points in one vectorised step per iteration, with
  Marquardt's diagonal damping and Nielsen's damping schedule (Madsen, Nielsen & Tingleff, "Methods for non-linear
  least squares problems", 2004, §3.2).
- ``triangulation_angle``: the largest angle between two viewing rays of a point, the quantity COLMAP thresholds
  (Schönberger & Frahm, "Structure-from-Motion Revisited", CVPR 2016); ``cheirality`` and ``reprojection_errors``.

Views follow the package conventions: cam_from_world x_cam = R·x_world + t, camera centre C = −Rᵀt, pixels with
(0, 0) at the centre of the top-left pixel. A missing observation is NaN in both image coordinates.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle.geometry import _triangulation_kernels

__all__ = [
    "PointRefinementOptions",
    "TriangulationResult",
    "cheirality",
    "largest_ray_angles",
    "refine_points",
    "reprojection_errors",
    "triangulate_dlt",
    "triangulate_midpoint",
    "triangulation_angle",
]

# A DLT solution whose homogeneous weight (in the normalised world frame) is below this is a point at infinity.
_MIN_HOMOGENEOUS_WEIGHT = 1e-10
# Mid-point normal equations whose eigenvalue ratio is below this come from parallel rays.
_MIN_RAY_CONDITION = 1e-12
# Marquardt's damping scales diag(JᵀJ) clamped to this range (Ceres's min_lm_diagonal, max_lm_diagonal).
_LM_DIAGONAL = (1e-6, 1e32)
# A step is accepted when the actual decrease is at least this fraction of the predicted one (Ceres's default).
_MIN_RELATIVE_DECREASE = 1e-3


def _observations(name: str, value, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Validate observations with NaN for missing entries; returns (array, seen mask of shape[:-1]).

    Infinite values, and entries with some but not all coordinates NaN, raise ValueError.
    """
    x = as_array(name, value, shape, finite=False)
    if np.any(np.isinf(x)):
        bad = np.argwhere(np.isinf(x))[0]
        raise ValueError(f"{name} has an infinite value at index {tuple(int(i) for i in bad)}")
    nan = np.isnan(x)
    seen = ~nan[..., 0]
    partial = np.any(nan != nan[..., :1], axis=-1)
    if np.any(partial):
        bad = np.argwhere(partial)[0]
        raise ValueError(
            f"{name}{list(int(i) for i in bad)} is partly NaN; mark a missing observation with NaN in every coordinate"
        )
    return x, seen


def _poses(R, t) -> tuple[np.ndarray, np.ndarray]:
    """R (V, 3, 3), t (V, 3) validated together."""
    Rv = as_array("R", R, (None, 3, 3))
    tv = as_array("t", t, (Rv.shape[0], 3))
    return Rv, tv


def _view_similarities(x: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(V, 3, 3) similarities moving each view's observed points to centroid 0 and mean distance √2."""
    V = x.shape[0]
    T = np.tile(np.eye(3), (V, 1, 1))
    count = seen.sum(axis=1)
    xs = np.where(seen[..., None], x, 0.0)
    centroid = xs.sum(axis=1) / np.maximum(count, 1)[:, None]
    dist = np.where(seen, np.linalg.norm(x - centroid[:, None, :], axis=-1), 0.0)
    mean_dist = dist.sum(axis=1) / np.maximum(count, 1)
    scale = np.where(mean_dist > 0.0, np.sqrt(2.0) / np.where(mean_dist > 0.0, mean_dist, 1.0), 1.0)
    T[:, 0, 0] = T[:, 1, 1] = scale
    T[:, :2, 2] = -scale[:, None] * centroid
    return T


def _world_normalisation(P: np.ndarray) -> np.ndarray:
    """(4, 4) map from a normalised world frame to the world: cameras' centroid at 0, RMS distance 1.

    Falls back to the identity when the camera centres are not finite (affine cameras) or coincide.
    """
    _, _, vh = np.linalg.svd(P)
    Ch = vh[:, -1, :]
    U = np.eye(4)
    if np.any(np.abs(Ch[:, 3]) < 1e-12):
        return U
    C = Ch[:, :3] / Ch[:, 3:]
    centroid = C.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((C - centroid) ** 2, axis=1))))
    if not np.isfinite(spread) or spread <= 0.0:
        return U
    U[:3, :3] *= spread
    U[:3, 3] = centroid
    return U


def triangulate_dlt(projections, points2d) -> np.ndarray:
    """Linear (DLT) triangulation from two or more views (Hartley & Zisserman §12.2), batched over points.

    projections (V, 3, 4): camera matrices P = K·[R | t] (or [R | t] for normalised coordinates), V ≥ 2.
    points2d (V, N, 2): image points under each P, NaN in both coordinates where a view misses a point.
    Returns X (N, 3); rows are NaN for points seen in fewer than two views or triangulated at infinity.
    Raises ValueError for bad shapes, non-finite projections, or infinite / partly-NaN observations.
    """
    P = as_array("projections", projections, (None, 3, 4))
    V = P.shape[0]
    if V < 2:
        raise ValueError(f"triangulation needs at least 2 views, got {V}")
    x, seen = _observations("points2d", points2d, (V, None, 2))
    N = x.shape[1]
    T = _view_similarities(x, seen)
    U = _world_normalisation(P)
    Pn = T @ P @ U
    Pn /= np.linalg.norm(Pn, axis=(1, 2), keepdims=True)
    xn = np.einsum("vij,vnj->vni", T[:, :2, :2], np.where(seen[..., None], x, 0.0)) + T[:, None, :2, 2]
    # Rows x·P₃ − P₁ and y·P₃ − P₂ of each view (H&Z eq. 12.1 after the cross product), zero where unseen.
    A = np.empty((N, V, 2, 4))
    A[:, :, 0, :] = xn[..., 0].T[..., None] * Pn[None, :, 2, :] - Pn[None, :, 0, :]
    A[:, :, 1, :] = xn[..., 1].T[..., None] * Pn[None, :, 2, :] - Pn[None, :, 1, :]
    A *= seen.T[:, :, None, None]
    if N == 0:
        return np.empty((0, 3))
    _, _, vh = np.linalg.svd(A.reshape(N, 2 * V, 4), full_matrices=False)
    Xh = vh[:, -1, :] @ U.T
    w = vh[:, -1, 3]
    ok = (seen.sum(axis=0) >= 2) & (np.abs(w) > _MIN_HOMOGENEOUS_WEIGHT)
    X = np.full((N, 3), np.nan)
    X[ok] = Xh[ok, :3] / Xh[ok, 3:]
    return X


def triangulate_midpoint(centers, directions) -> np.ndarray:
    """Least-squares mid-point of two or more rays per point, batched over points.

    centers (V, 3): ray origins (camera centres C = −Rᵀt) in the world frame.
    directions (V, N, 3): ray directions in the world frame (any length > 0; NaN where a view misses a point).
    Returns X (N, 3) minimising Σ_v dist(X, ray_v)²; rows are NaN for points on fewer than two rays or on
    parallel rays. Raises ValueError for bad shapes, non-finite centres or zero-length directions.
    """
    C = as_array("centers", centers, (None, 3))
    V = C.shape[0]
    if V < 2:
        raise ValueError(f"triangulation needs at least 2 views, got {V}")
    d, seen = _observations("directions", directions, (V, None, 3))
    norm = np.linalg.norm(np.where(seen[..., None], d, 1.0), axis=-1)
    if np.any(norm == 0.0):
        bad = np.argwhere(norm == 0.0)[0]
        raise ValueError(f"directions[{int(bad[0])}, {int(bad[1])}] has zero length")
    u = np.where(seen[..., None], d, 0.0) / norm[..., None]
    origin = C.mean(axis=0)
    Cc = C - origin
    count = seen.sum(axis=0).astype(np.float64)
    A = count[:, None, None] * np.eye(3) - np.einsum("vni,vnj->nij", u, u)
    b = np.einsum("vn,vi->ni", seen.astype(np.float64), Cc) - np.einsum("vni,vn->ni", u, np.einsum("vni,vi->vn", u, Cc))
    X = np.full((d.shape[1], 3), np.nan)
    if d.shape[1] == 0:
        return X
    ev = np.linalg.eigvalsh(A)
    ok = (count >= 2) & (ev[:, 0] > _MIN_RAY_CONDITION * np.maximum(ev[:, 2], 1e-300))
    if np.any(ok):
        X[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0] + origin
    return X


def cheirality(R, t, X) -> np.ndarray:
    """Whether each point lies in front of each camera: R (V, 3, 3), t (V, 3), X (N, 3) -> (V, N) bool.

    True where the depth (R·X + t)_z is positive; False for NaN points.
    """
    Rv, tv = _poses(R, t)
    Xv = as_array("X", X, (None, 3), finite=False)
    depth = Xv @ Rv[:, 2, :].T + tv[:, 2]  # (N, V)
    with np.errstate(invalid="ignore"):
        return (depth > 0.0).T


def _camera_matrices(R, t, K) -> tuple[np.ndarray, np.ndarray]:
    """Validated M = K·R (V, 3, 3) and p = K·t (V, 3), so that the homogeneous pixel of X is M·X + p."""
    Rv, tv = _poses(R, t)
    Kv = as_array("K", K, (Rv.shape[0], 3, 3))
    return Kv @ Rv, np.einsum("vij,vj->vi", Kv, tv)


def _project(M: np.ndarray, p: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (V, n, 2) and homogeneous depth (V, n) of points X (n, 3); pixels are NaN where the depth is 0."""
    u = np.einsum("vij,nj->vni", M, X) + p[:, None, :]
    z = u[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = u[..., :2] / np.where(z == 0.0, np.nan, z)[..., None]
    return pix, z


def reprojection_errors(R, t, K, X, x) -> np.ndarray:
    """Pixel distances between observations and projected points: -> (V, N), NaN where missing.

    R (V, 3, 3), t (V, 3) cam_from_world; K (V, 3, 3) intrinsic matrices; X (N, 3) points (NaN allowed);
    x (V, N, 2) observed pixels, NaN where a view misses a point.
    """
    M, p = _camera_matrices(R, t, K)
    Xv = as_array("X", X, (None, 3), finite=False)
    obs, seen = _observations("x", x, (M.shape[0], Xv.shape[0], 2))
    pix, _ = _project(M, p, Xv)
    err = np.linalg.norm(pix - obs, axis=-1)
    return np.where(seen, err, np.nan)


def triangulation_angle(centers, X, observed=None) -> np.ndarray:
    """Largest angle in radians, in [0, π], between two viewing rays of each point.

    centers (V, 3) camera centres; X (N, 3) points; observed (V, N) bool, which views see which point (default:
    all). Returns (N,); 0 for points seen in fewer than two views, NaN for NaN points. The angle of the chosen
    pair is 2·atan2(‖a − b‖, ‖a + b‖) of the unit rays a, b, accurate near 0 and π. Only the observed pairs are
    compared (``largest_ray_angles``), so the cost grows with the observations, not with V²·N.
    """
    C = as_array("centers", centers, (None, 3))
    V = C.shape[0]
    Xv = as_array("X", X, (None, 3), finite=False)
    N = Xv.shape[0]
    seen = np.ones((V, N), dtype=bool) if observed is None else as_array("observed", observed, (V, N), dtype=bool)
    point_of, view_of = np.nonzero(seen.T)
    finite = np.all(np.isfinite(Xv), axis=1)
    angle = largest_ray_angles(C[view_of], np.where(finite[:, None], Xv, 0.0), point_of)
    return np.where(finite, angle, np.nan)


def largest_ray_angles(centers: np.ndarray, X: np.ndarray, point_index: np.ndarray) -> np.ndarray:
    """Largest angle in radians between two viewing rays of each point, from its observations only.

    centers (M, 3): the camera centre of each observation; X (N, 3): the points; point_index (M,): the point of
    each observation (finite). Returns (N,), 0 for points seen fewer than twice: per point, 2·atan2(‖a − b‖,
    ‖a + b‖) of the unit rays a, b of its pair of observations with the smallest cosine, over Σ L(L − 1)/2 pairs
    of its own L observations, so that the cost does not grow with the size of the model.
    """
    n = X.shape[0]
    order = np.argsort(point_index, kind="stable")
    cols = point_index[order]
    rays = X[cols] - centers[order]
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-300)
    ptr = np.searchsorted(cols, np.arange(n + 1))
    angle = np.empty(n)
    _triangulation_kernels.widest_ray_angles(np.ascontiguousarray(rays), ptr.astype(np.int64), angle)
    return angle


@dataclass
class PointRefinementOptions:
    """How ``refine_points`` minimises each point's reprojection error (names follow Ceres).

    max_num_iterations: Levenberg–Marquardt iterations, each one step for every point not yet converged (10).
    function_tolerance: a point converges when an accepted step lowers its cost by at most this fraction (1e-10).
    gradient_tolerance: ... or when ‖Jᵀr‖∞ ≤ gradient_tolerance, in px²/world unit (1e-10).
    parameter_tolerance: ... or when ‖δX‖ ≤ parameter_tolerance·(‖X‖ + parameter_tolerance) (1e-10).
    initial_damping: the first λ in (JᵀJ + λ·diag(JᵀJ))·δ = −Jᵀr (1e-4, Ceres's 1 / initial trust radius).
    """

    max_num_iterations: int = 10
    function_tolerance: float = 1e-10
    gradient_tolerance: float = 1e-10
    parameter_tolerance: float = 1e-10
    initial_damping: float = 1e-4

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        if not isinstance(self.max_num_iterations, int | np.integer) or self.max_num_iterations < 0:
            raise ValueError(f"max_num_iterations must be an int >= 0, got {self.max_num_iterations!r}")
        for name in ("function_tolerance", "gradient_tolerance", "parameter_tolerance"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not (np.isfinite(self.initial_damping) and self.initial_damping > 0.0):
            raise ValueError(f"initial_damping must be finite and > 0, got {self.initial_damping}")


@dataclass
class TriangulationResult:
    """Refined points and their fit.

    points (N, 3); reprojection_error (N,) RMS pixel distance over each point's observations (NaN without any);
    initial_reprojection_error (N,) the same at the starting points; converged (N,) bool, True where a tolerance
    of ``PointRefinementOptions`` was met (False for points with fewer than two observations, left unchanged);
    num_observations (N,) int.
    """

    points: np.ndarray
    reprojection_error: np.ndarray
    initial_reprojection_error: np.ndarray
    converged: np.ndarray
    num_observations: np.ndarray


def _rms(err2: np.ndarray, count: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(err2 / np.where(count > 0, count, np.nan))


def refine_points(
    R, t, K, X0, x, iterations: int | None = None, options: PointRefinementOptions | None = None
) -> TriangulationResult:
    """Refine points by minimising their reprojection error (H&Z §12.3), each point on its own, all at once.

    R (V, 3, 3), t (V, 3) cam_from_world; K (V, 3, 3) intrinsic matrices (pixels = K·(R·X + t), dehomogenised);
    X0 (N, 3) starting points, e.g. from ``triangulate_dlt`` (NaN rows are left as they are);
    x (V, N, 2) observed pixels, NaN where a view misses a point.
    iterations overrides ``options.max_num_iterations`` when given.
    Steps that would put a point on or behind the image plane of a view that sees it are rejected.
    Returns a ``TriangulationResult``. Raises ValueError for bad shapes or options.
    """
    opts = PointRefinementOptions() if options is None else options
    if iterations is not None:
        opts = dataclasses.replace(opts, max_num_iterations=iterations)
    opts.check()
    M, p = _camera_matrices(R, t, K)
    V = M.shape[0]
    X = as_array("X0", X0, (None, 3), finite=False).copy()
    N = X.shape[0]
    obs, seen = _observations("x", x, (V, N, 2))
    num_obs = seen.sum(axis=0)
    # Each point's observations as a compressed list (by point, then view): the kernel visits only those.
    point_of, view_of = np.nonzero(seen.T)
    starts = np.zeros(N + 1, dtype=np.int64)
    np.cumsum(num_obs, out=starts[1:])
    initial_sq, final_sq = np.empty(N), np.empty(N)
    converged = np.empty(N, dtype=np.bool_)
    _triangulation_kernels.refine_points_lm(
        np.ascontiguousarray(M), np.ascontiguousarray(p), starts, view_of.astype(np.int64),
        np.ascontiguousarray(obs[view_of, point_of]), X, int(opts.max_num_iterations), float(opts.initial_damping),
        float(opts.gradient_tolerance), float(opts.parameter_tolerance), float(opts.function_tolerance),
        _MIN_RELATIVE_DECREASE, *_LM_DIAGONAL, initial_sq, final_sq, converged)
    initial, final = _rms(initial_sq, num_obs), _rms(final_sq, num_obs)
    return TriangulationResult(
        points=X,
        reprojection_error=final,
        initial_reprojection_error=initial,
        converged=converged,
        num_observations=num_obs,
    )


# --- calibrated views with camera models -------------------------------------------------------------------------

__all__ += ["TriangulatedPoints", "triangulate_points"]


@dataclass
class TriangulatedPoints(TriangulationResult):
    """A ``TriangulationResult`` from ``triangulate_points``, with the measures SfM filters points on.

    Its reprojection errors are RMS distances in pixels of the (distorted) images. triangulation_angle (N,): the
    largest angle in radians between two of a point's viewing rays (0 when seen once, NaN for untriangulated
    points); in_front (V, N) bool: the point lies in front of view v (positive depth; False for NaN points);
    observed (V, N) bool: which views see which point.
    """

    triangulation_angle: np.ndarray
    in_front: np.ndarray
    observed: np.ndarray

    @property
    def cheirality_ok(self) -> np.ndarray:
        """(N,) bool: the point is triangulated and lies in front of every view that observes it."""
        return np.all(self.in_front | ~self.observed, axis=0) & np.all(np.isfinite(self.points), axis=1)


def triangulate_points(
    cams_from_world, cameras, points2d, refine: bool = True, options: PointRefinementOptions | None = None
) -> TriangulatedPoints:
    """Triangulate points seen in V ≥ 2 calibrated views with any camera model (distortion included).

    cams_from_world: V ``Rigid3`` poses (x_cam = R·x_world + t); cameras: V ``Camera`` intrinsics;
    points2d (V, N, 2): observed pixels, NaN in both coordinates where a view misses a point. Observations are
    undistorted with ``raybundle.camera.unproject``, triangulated by ``triangulate_dlt`` in normalised coordinates
    (P = [R | t]) and, when ``refine``, refined by ``refine_points`` on undistorted pixels with each camera's
    pinhole K (the observed pixels themselves for cameras without distortion), ``options`` controlling it.
    Returns ``TriangulatedPoints`` (N rows); rows seen in fewer than two views, or at infinity, are NaN.
    Raises TypeError for a pose that is not a Rigid3 or a camera that is not a Camera, and ValueError for fewer
    than two views, mismatched lengths, bad shapes, infinite or partly-NaN observations, or bad options.
    """
    from raybundle.camera.camera import Camera
    from raybundle.camera.models import get_camera_model
    from raybundle.camera.projection import img_from_cam, unproject
    from raybundle.geometry.rigid import Rigid3

    poses, cams = list(cams_from_world), list(cameras)
    for i, pose in enumerate(poses):
        if not isinstance(pose, Rigid3):
            raise TypeError(f"cams_from_world[{i}] must be a Rigid3, got {type(pose).__name__}")
    for i, cam in enumerate(cams):
        if not isinstance(cam, Camera):
            raise TypeError(f"cameras[{i}] must be a Camera, got {type(cam).__name__}")
    V = len(poses)
    if V < 2:
        raise ValueError(f"triangulation needs at least 2 views, got {V}")
    if len(cams) != V:
        raise ValueError(f"cams_from_world and cameras must have the same length, got {V} and {len(cams)}")
    if options is not None:
        options.check()
    x, seen = _observations("points2d", points2d, (V, None, 2))
    N = x.shape[1]
    R = np.stack([p.rotation for p in poses])
    t = np.stack([p.translation for p in poses])

    K = np.tile(np.eye(3), (V, 1, 1))
    normalized = np.full_like(x, np.nan)
    undistorted = x.copy()
    for v, cam in enumerate(cams):
        g = get_camera_model(cam.model).expand @ cam.params  # fx, fy, cx, cy, k1, k2, p1, p2
        K[v, 0, 0], K[v, 1, 1], K[v, 0, 2], K[v, 1, 2] = g[:4]
        normalized[v, seen[v]] = unproject(cam, x[v, seen[v]])
        if np.any(g[4:] != 0.0):
            undistorted[v, seen[v]] = normalized[v, seen[v]] * g[:2] + g[2:4]

    X0 = triangulate_dlt(np.concatenate([R, t[:, :, None]], axis=2), normalized)
    if refine:
        refined = refine_points(R, t, K, X0, undistorted, options=options)
        X, converged = refined.points, refined.converged
    else:
        X, converged = X0, np.zeros(N, dtype=bool)

    num_obs = seen.sum(axis=0)

    def pixel_rms(points: np.ndarray) -> np.ndarray:
        ok = np.all(np.isfinite(points), axis=1)
        err2 = np.zeros(N)
        for v, cam in enumerate(cams):
            use = ok & seen[v]
            if np.any(use):
                d = img_from_cam(cam, points[use] @ R[v].T + t[v]).uv - x[v, use]
                err2[use] += np.einsum("ij,ij->i", d, d)
        return np.where(ok, _rms(err2, num_obs), np.nan)

    angle = triangulation_angle(-np.einsum("vji,vj->vi", R, t), X, observed=seen)
    return TriangulatedPoints(
        points=X,
        reprojection_error=pixel_rms(X),
        initial_reprojection_error=pixel_rms(X0),
        converged=converged,
        num_observations=num_obs,
        triangulation_angle=angle,
        in_front=cheirality(R, t, X),
        observed=seen,
    )
