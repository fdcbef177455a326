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
  turned into poses by aligning the camera-frame and world-frame triangles.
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
from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import img_from_cam
from raybundle.geometry.epipolar import DegenerateConfigurationError
from raybundle.geometry.homography import isotropic_normalization
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix, skew
from raybundle.types import Camera

__all__ = [
    "Pose",
    "PoseRefinement",
    "PoseRefinementOptions",
    "ResectionOptions",
    "p3p",
    "pnp_dlt",
    "refine_pose",
]

# Marquardt's damping scales diag(JᵀJ) clamped to this range (Ceres's min_lm_diagonal, max_lm_diagonal).
_LM_DIAGONAL = (1e-6, 1e32)
# Gauss–Newton polish of the P3P depths.
_P3P_REFINE_ITERATIONS = 5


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


def _nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation (det +1) nearest to M (3, 3) in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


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
    U = isotropic_normalization(X)
    T = isotropic_normalization(x)
    Xh = np.column_stack([X @ U[:3, :3].T + U[:3, 3], np.ones(n)])
    xn = x @ T[:2, :2].T + T[:2, 2]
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
    R = _nearest_rotation(P[:, :3])
    # Given R, t solves [x]×·t = −[x]×·R·X in least squares.
    S = skew(np.column_stack([x, np.ones(n)]))  # (N, 3, 3)
    rhs = -np.einsum("nij,nj->ni", S, X @ R.T)
    t, *_ = np.linalg.lstsq(S.reshape(3 * n, 3), rhs.reshape(3 * n), rcond=None)
    return Pose(R, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two (3,) vectors (np.cross costs tens of microseconds per call at this size)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _adjugate(M: np.ndarray) -> np.ndarray:
    """adj(M) of a 3 × 3 matrix: columns r1 × r2, r2 × r0, r0 × r1 of its rows r0, r1, r2."""
    return np.column_stack([_cross(M[1], M[2]), _cross(M[2], M[0]), _cross(M[0], M[1])])


def _pencil_roots(D1: np.ndarray, D2: np.ndarray) -> list[np.ndarray]:
    """Degenerate members D0 = D1 + γ·D2 (real γ, plus D2 itself when det D2 ≈ 0), each scaled to ‖D0‖ = 1."""
    # det(A + γB) = det A + γ·tr(adj(A)·B) + γ²·tr(adj(B)·A) + γ³·det B for 3 × 3 matrices.
    c = np.array([np.linalg.det(D2), np.trace(_adjugate(D2) @ D1), np.trace(_adjugate(D1) @ D2), np.linalg.det(D1)])
    members = []
    if abs(c[0]) <= 1e-12 * np.max(np.abs(c)):
        members.append(D2)
    for root in np.roots(c) if np.any(c) else []:
        if abs(root.imag) > 1e-6 * max(1.0, abs(root)):
            continue
        g = root.real
        for _ in range(3):  # Newton polish on the cubic
            dp = (3.0 * c[0] * g + 2.0 * c[1]) * g + c[2]
            if dp == 0.0:
                break
            g -= (((c[0] * g + c[1]) * g + c[2]) * g + c[3]) / dp
        members.append(D1 + g * D2)
    return [m / np.linalg.norm(m) for m in members if np.linalg.norm(m) > 0.0]


def _split_planes(D0: np.ndarray) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]] | None:
    """The two planes of a degenerate indefinite quadric D0 (3, 3) as orthonormal bases (e0, m) of each plane.

    Returns (how clearly indefinite, bases), or None when D0 is semi-definite (no real plane pair).
    """
    sigma, E = np.linalg.eigh(D0)
    k = int(np.argmin(np.abs(sigma)))
    others = [i for i in range(3) if i != k]
    sp, sn = max(others, key=lambda i: sigma[i]), min(others, key=lambda i: sigma[i])
    if not (sigma[sp] > 0.0 > sigma[sn]):
        return None
    e0 = E[:, k]
    bases = []
    for sign in (1.0, -1.0):
        normal = np.sqrt(sigma[sp]) * E[:, sp] - sign * np.sqrt(-sigma[sn]) * E[:, sn]
        m = _cross(e0, normal)
        bases.append((e0, m / np.linalg.norm(m)))
    return min(sigma[sp], -sigma[sn]), bases


def _homogeneous_quadratic_roots(A: float, B: float, C: float) -> list[tuple[float, float]]:
    """Real (α, β) ≠ 0 up to scale with A·α² + 2B·αβ + C·β² = 0."""
    scale = max(abs(A), abs(B), abs(C))
    if scale == 0.0:
        return []
    A, B, C = A / scale, B / scale, C / scale
    disc = B * B - A * C
    if disc < -1e-12:
        return []
    root = np.sqrt(max(disc, 0.0))
    q = -(B + (root if B >= 0.0 else -root))
    if A == 0.0 and C == 0.0:  # 2B·αβ = 0
        return [(1.0, 0.0), (0.0, 1.0)]
    if q == 0.0:  # B = 0 and A·C = 0: a double root on an axis
        return [(1.0, 0.0)] if abs(A) < abs(C) else [(0.0, 1.0)]
    if abs(A) >= abs(C):  # t = α/β from A·t² + 2B·t + C = 0
        return [(q / A, 1.0), (C / q, 1.0)]
    return [(1.0, q / C), (1.0, A / q)]  # u = β/α from C·u² + 2B·u + A = 0


def p3p(points3d, bearings) -> list[Pose]:
    """All poses (up to four) that map three world points onto three bearing rays (Lambda Twist, ECCV 2018).

    points3d (3, 3) world points, one per row; bearings (3, 3) camera-frame ray directions, one per row (unit
    vectors; others are normalised). Returns a list of ``Pose`` (R, t) with every point at positive depth along
    its ray; empty when no real solution exists. Raises ValueError for bad shapes or non-finite values, and
    DegenerateConfigurationError (a ValueError) for collinear or coincident world points or parallel bearings.
    """
    X = as_array("points3d", points3d, (3, 3))
    y = as_array("bearings", bearings, (3, 3))
    norms = np.linalg.norm(y, axis=1)
    if np.any(norms == 0.0):
        raise ValueError(f"bearings[{int(np.argmin(norms))}] has zero length")
    y = y / norms[:, None]
    d12, d13 = X[0] - X[1], X[0] - X[2]
    cross = _cross(d12, d13)
    if np.linalg.norm(cross) <= 1e-12 * np.linalg.norm(d12) * np.linalg.norm(d13) or not np.any(cross):
        raise DegenerateConfigurationError("the three world points are collinear or coincide")
    pairs = ((0, 1), (0, 2), (1, 2))
    cosines = np.array([y[i] @ y[j] for i, j in pairs])
    if np.any(np.abs(cosines) >= 1.0 - 1e-15):
        raise DegenerateConfigurationError("two bearings are parallel")
    a = np.array([np.sum((X[i] - X[j]) ** 2) for i, j in pairs])
    # Λᵀ·M_ij·Λ = λi² + λj² − 2·cos_ij·λi·λj = a_ij.
    Ms = []
    for (i, j), c in zip(pairs, cosines, strict=True):
        M = np.zeros((3, 3))
        M[i, i] = M[j, j] = 1.0
        M[i, j] = M[j, i] = -c
        Ms.append(M)
    M12, M13, M23 = Ms
    D1 = a[2] * M12 - a[0] * M23
    D2 = a[2] * M13 - a[1] * M23
    D1 /= np.linalg.norm(D1)
    D2 /= np.linalg.norm(D2)
    best = None
    for D0 in _pencil_roots(D1, D2):
        split = _split_planes(D0)
        if split is not None and (best is None or split[0] > best[0]):
            best = split
    if best is None:
        return []
    M_sum = M12 + M13 + M23
    depths: list[np.ndarray] = []
    for e0, m in best[1]:
        A_ = e0 @ D2 @ e0
        B_ = e0 @ D2 @ m
        C_ = m @ D2 @ m
        for alpha, beta in _homogeneous_quadratic_roots(A_, B_, C_):
            lam = alpha * e0 + beta * m
            denom = lam @ M_sum @ lam
            if not denom > 0.0:
                continue
            lam *= np.sqrt(a.sum() / denom)
            if lam.sum() < 0.0:
                lam = -lam
            lam = _refine_depths(lam, Ms, a)
            if np.all(lam > 0.0) and not any(np.allclose(lam, other, rtol=1e-9, atol=0.0) for other in depths):
                depths.append(lam)
    Xm = np.column_stack([d12, d13, cross])
    poses = []
    for lam in depths:
        P = lam[:, None] * y
        e12, e13 = P[0] - P[1], P[0] - P[2]
        R = _nearest_rotation(np.column_stack([e12, e13, _cross(e12, e13)]) @ np.linalg.inv(Xm))
        poses.append(Pose(R, P.mean(axis=0) - R @ X.mean(axis=0)))
    return poses


def _refine_depths(lam: np.ndarray, Ms: list[np.ndarray], a: np.ndarray) -> np.ndarray:
    """Gauss–Newton on the three distance constraints Λᵀ·M_ij·Λ = a_ij, keeping only improving steps."""

    def residual(v: np.ndarray) -> np.ndarray:
        return np.array([v @ M @ v for M in Ms]) - a

    r = residual(lam)
    for _ in range(_P3P_REFINE_ITERATIONS):
        J = 2.0 * np.stack([M @ lam for M in Ms])
        try:
            step = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            break
        cand = lam - step
        r_cand = residual(cand)
        if not np.sum(r_cand**2) < np.sum(r**2):
            break
        lam, r = cand, r_cand
    return lam


@dataclass
class PoseRefinementOptions:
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
    function_tolerance: float = 1e-10
    gradient_tolerance: float = 1e-10
    parameter_tolerance: float = 1e-10
    initial_damping: float = 1e-4
    min_relative_decrease: float = 1e-3

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        if not isinstance(self.max_num_iterations, int | np.integer) or self.max_num_iterations < 0:
            raise ValueError(f"max_num_iterations must be an int >= 0, got {self.max_num_iterations!r}")
        for name in ("function_tolerance", "gradient_tolerance", "parameter_tolerance", "min_relative_decrease"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not (np.isfinite(self.initial_damping) and self.initial_damping > 0.0):
            raise ValueError(f"initial_damping must be finite and > 0, got {self.initial_damping}")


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
    n_params = 7 if refine_focal else 6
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

    def evaluate(Rm: np.ndarray, tv: np.ndarray, f: float):
        rotated = X @ Rm.T
        proj = img_from_cam(camera_with(f), rotated + tv)
        r = (proj.uv - obs).ravel()
        return r, proj, rotated

    def jacobian(proj, rotated: np.ndarray) -> np.ndarray:
        Jp = proj.d_uv_d_point  # (N, 2, 3)
        blocks = [Jp @ -skew(rotated), Jp]  # d pc / d δθ = −[R·X]×, d pc / d δt = I
        if refine_focal:
            blocks.append((proj.d_uv_d_params[:, :, focal_idx] @ ratios)[..., None])
        return np.concatenate(blocks, axis=2).reshape(-1, n_params)

    Rm, tv, f = start.rotation.copy(), start.translation.copy(), f0
    r, proj, rotated = evaluate(Rm, tv, f)
    if not np.all(np.isfinite(r)):
        raise ValueError("some points lie on the camera plane (depth 0) at the starting pose")
    n_obs = X.shape[0]
    cost = 0.5 * float(r @ r)
    initial_rms = float(np.sqrt(2.0 * cost / n_obs))
    lam, nu = opts.initial_damping, 2.0
    J = jacobian(proj, rotated)
    converged, message, it = False, "maximum number of iterations reached", 0
    while it < opts.max_num_iterations:
        g = J.T @ r
        if np.max(np.abs(g)) <= opts.gradient_tolerance:
            converged, message = True, "gradient tolerance reached"
            break
        H = J.T @ J
        D = np.clip(np.diag(H), *_LM_DIAGONAL)
        it += 1
        step = -np.linalg.solve(H + lam * np.diag(D), g)
        x_norm = np.linalg.norm(np.concatenate([matrix_to_rotvec(Rm), tv, [f] if refine_focal else []]))
        if np.linalg.norm(step) <= opts.parameter_tolerance * (x_norm + opts.parameter_tolerance):
            converged, message = True, "parameter tolerance reached"
            break
        R_new = rotvec_to_matrix(step[:3]) @ Rm
        t_new = tv + step[3:6]
        f_new = f + step[6] if refine_focal else f
        accepted = False
        if f_new > 0.0 or not refine_focal:
            r_new, proj_new, rotated_new = evaluate(R_new, t_new, f_new)
            cost_new = 0.5 * float(r_new @ r_new) if np.all(np.isfinite(r_new)) else np.inf
            predicted = 0.5 * float(step @ (lam * D * step - g))
            rho = (cost - cost_new) / predicted if predicted > 0.0 else -np.inf
            accepted = bool(np.isfinite(cost_new) and rho > opts.min_relative_decrease)
        if accepted:
            decrease = cost - cost_new
            Rm, tv, f, r, cost = R_new, t_new, f_new, r_new, cost_new
            J = jacobian(proj_new, rotated_new)
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if decrease <= opts.function_tolerance * (cost + decrease):
                converged, message = True, "function tolerance reached"
                break
        else:
            lam *= nu
            nu *= 2.0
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
