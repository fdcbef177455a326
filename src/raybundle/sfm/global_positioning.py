"""Global positioning: camera centres and 3D points together from point-to-camera ray directions, once the
rotations are known (GLOMAP: Pan, Baráth, Pollefeys & Schönberger, "Global Structure-from-Motion Revisited",
ECCV 2024, §3.2; BATA: Zhuang, Cheong & Lee, "Baseline Desensitizing in Translation Averaging", CVPR 2018).

Each observation of point j in image i gives the world-frame unit ray d_ij = R_iᵀ·x̂_ij, and the unknown
positions should satisfy X_j − C_i ∥ d_ij. GLOMAP minimises Σ ρ(‖d_ij − s_ij·(X_j − C_i)‖²) over positions and a
scale s_ij ≥ 0 per observation. Here each s_ij is eliminated in closed form (variable projection: the optimal
scale leaves the component of d_ij across u = (X_j − C_i)/‖X_j − C_i‖), and the residual is written in a 2-D
basis B_ij orthogonal to d_ij as r_ij = √(2/(1 + d_ij·u))·B_ij·u, whose norm 2·sin(θ/2) is the chordal distance
between u and d_ij: it equals GLOMAP's ‖d − s·v‖ = sin θ to first order and, unlike it, keeps pulling rays that
point backwards. Two residuals per observation, one 3-vector per camera and per point: raybundle's own
Levenberg–Marquardt with the points eliminated by the Schur complement (``raybundle.optim``) solves it, from
random positions as GLOMAP does. The first camera's centre is held (the translation gauge); the scale is free,
and the damping keeps it put.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from raybundle._threads import thread_limits
from raybundle._validation import as_array, check_indices, is_real
from raybundle.optim.evaluate import Linearization
from raybundle.optim.levenberg_marquardt import levenberg_marquardt
from raybundle.optim.linear import LINEAR_SOLVERS, choose_linear_solver
from raybundle.optim.linear.schur import SchurStructure
from raybundle.optim.minimizer import Timer
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import IterationRecord, Termination
from raybundle.robust.loss import Loss

__all__ = ["PositioningOptions", "PositioningResult", "global_positioning"]

# 1 + d·u is clamped from below here: the residual's direction is undefined for a ray pointing exactly backwards.
_MIN_ONE_PLUS_COS = 1e-6
# Solves with fewer observations run numba on one thread (its parallel regions cost more than they save there;
# ``sfm.adjust`` uses the same bound).
_PARALLEL_MIN_OBSERVATIONS = 50_000
# Half the side of the cube the random starting positions are drawn from (the scale is arbitrary).
_INIT_EXTENT = 1.0


@dataclass(frozen=True)
class PositioningOptions:
    """How ``global_positioning`` runs.

    loss: robust loss on each observation's chordal ray error (about the angle in radians), "NAME:SCALE" with
        NAME in trivial, huber, soft_l1, cauchy ("cauchy:0.1"; GLOMAP uses 0.1 too).
    max_num_iterations: Levenberg–Marquardt iterations (50; the global adjustment that follows does the rest:
        on a 100-image synthetic path, 30 and 100 give the same final model).
    function_tolerance: relative cost change that ends the solve (1e-7).
    initial_trust_region_radius: where the Levenberg–Marquardt damping starts (1e8, μ = 1e-8; Ceres's default
        1e4 holds back the long, weakly constrained bends of a chain of cameras for many iterations: a
        1,000-image synthetic path converged in 6 iterations instead of 13, at the same cost).
    seed: seed of the random starting positions (0).
    """

    loss: str = "cauchy:0.1"
    max_num_iterations: int = 50
    function_tolerance: float = 1e-7
    initial_trust_region_radius: float = 1e8
    seed: int = 0

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        loss = Loss.parse(self.loss)
        if loss.name not in _LOSSES:
            raise ValueError(f"loss must be one of {', '.join(_LOSSES)}, got {loss.name!r}")
        if not (isinstance(self.max_num_iterations, int) and self.max_num_iterations >= 0):
            raise ValueError(f"max_num_iterations must be an integer >= 0, got {self.max_num_iterations!r}")
        if not (math.isfinite(self.function_tolerance) and self.function_tolerance >= 0):
            raise ValueError(f"function_tolerance must be >= 0, got {self.function_tolerance!r}")
        r = self.initial_trust_region_radius
        if not (is_real(r) and math.isfinite(r) and r > 0):
            raise ValueError(f"initial_trust_region_radius must be a finite number > 0, got {r!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")


@dataclass
class PositioningResult:
    """What ``global_positioning`` found.

    centers (I, 3): camera centres in world coordinates (the held image at the origin); points (P, 3);
    errors_deg (M,): each observation's angle between its ray and the direction from its camera to its point.
    termination, message, initial_cost, final_cost, iterations: the Levenberg–Marquardt solve's. seconds: wall
    time.
    """

    centers: np.ndarray
    points: np.ndarray
    errors_deg: np.ndarray
    termination: Termination
    message: str
    initial_cost: float
    final_cost: float
    iterations: list[IterationRecord]
    seconds: float

    def brief_report(self) -> str:
        median = float(np.median(self.errors_deg)) if self.errors_deg.size else float("nan")
        return (f"global positioning: {self.centers.shape[0]} cameras, {self.points.shape[0]} points, "
                f"{self.errors_deg.size} rays, cost {self.initial_cost:.4g} -> {self.final_cost:.4g} in "
                f"{len(self.iterations) - 1} iterations ({self.termination.value}), median ray error "
                f"{median:.3f}°, {self.seconds:.2f} s")


@dataclass
class _State:
    """Parameter values: camera centres (I, 3) and points (P, 3)."""

    centers: np.ndarray
    points: np.ndarray

    def norm(self) -> float:
        return float(np.sqrt(np.sum(self.centers**2) + np.sum(self.points**2)))


class _RayEvaluator:
    """The chordal ray residuals of the observations, in the interface ``levenberg_marquardt`` drives: camera
    blocks of 3 (the centre; none for the held image) and points eliminated by the Schur complement."""

    def __init__(self, num_images: int, obs_image: np.ndarray, obs_point: np.ndarray, directions: np.ndarray,
                 num_points: int, held_image: int, loss: Loss) -> None:
        self.obs_image, self.obs_point, self.d = obs_image, obs_point, directions
        self.loss = loss
        self.basis = _orthonormal_basis(directions)  # (M, 2, 3)
        block = np.full(num_images, 3, dtype=np.int64)
        block[held_image] = 0
        self.structure = SchurStructure.build(block, np.zeros(1, dtype=np.int64), np.zeros(num_images, np.int64),
                                              obs_image, obs_point, np.ones(num_points, dtype=bool))
        self.var_img = np.flatnonzero(block > 0)
        self.pose_index = self.structure.pose_offset[self.var_img, None] + np.arange(3)

    def _raw(self, state: _State):
        v = state.points[self.obs_point] - state.centers[self.obs_image]
        n = np.maximum(np.linalg.norm(v, axis=1), 1e-300)
        u = v / n[:, None]
        w = np.einsum("mkj,mj->mk", self.basis, u)
        one_plus = np.maximum(1.0 + np.einsum("mj,mj->m", self.d, u), _MIN_ONE_PLUS_COS)
        g = np.sqrt(2.0 / one_plus)
        return u, n, w, one_plus, g, g[:, None] * w

    def residuals(self, state: _State, loss: Loss | None = None) -> tuple[float, np.ndarray]:
        """Cost 0.5·Σρ(‖r‖²) and the unrobustified residuals (M, 2)."""
        r = self._raw(state)[-1]
        rho, _ = _robust_weights(self.loss if loss is None else loss, np.sum(r**2, axis=1))
        return 0.5 * float(np.sum(rho)), r

    def linearize(self, state: _State) -> Linearization:
        u, n, w, one_plus, g, r = self._raw(state)
        # ∂r/∂v = (g/n)·(B − w·dᵀ/(2(1 + d·u)))·(I − u·uᵀ) with v = X − C.
        left = self.basis - (w / (2.0 * one_plus[:, None]))[:, :, None] * self.d[:, None, :]
        left_u = np.einsum("mkj,mj->mk", left, u)
        jv = (g / n)[:, None, None] * (left - left_u[:, :, None] * u[:, None, :])
        _, rho1 = _robust_weights(self.loss, np.sum(r**2, axis=1))
        scale = np.sqrt(rho1)
        jp = scale[:, None, None] * jv
        jc = np.zeros((r.shape[0], 2, 6))
        jc[:, :, :3] = -jp
        return Linearization(scale[:, None] * r, jc, jp)

    def plus(self, state: _State, dc: np.ndarray, dp: np.ndarray) -> _State:
        centers = state.centers.copy()
        centers[self.var_img] += dc[self.pose_index]
        return _State(centers, state.points + dp)

    def errors_deg(self, state: _State) -> np.ndarray:
        u = self._raw(state)[0]
        return np.degrees(np.arccos(np.clip(np.einsum("mj,mj->m", self.d, u), -1.0, 1.0)))


def _points_from_rays(centers: np.ndarray, obs_image: np.ndarray, obs_point: np.ndarray, directions: np.ndarray,
                      num_points: int, fallback: np.ndarray) -> np.ndarray:
    """Each point where its rays pass closest (least squares: Σ(I − d·dᵀ)·X = Σ(I − d·dᵀ)·C over its
    observations), from centres (I, 3); ``fallback`` (P, 3) where the rays are near parallel."""
    proj = np.eye(3)[None] - directions[:, :, None] * directions[:, None, :]  # (M, 3, 3)
    pc = np.einsum("mij,mj->mi", proj, centers[obs_image])
    # Per-point sums by bincount, a column at a time: np.add.at is tens of times slower on ~10⁶ observations.
    a = np.stack([np.bincount(obs_point, proj[:, i, j], num_points) for i in range(3) for j in range(3)],
                 axis=1).reshape(num_points, 3, 3)
    b = np.stack([np.bincount(obs_point, pc[:, i], num_points) for i in range(3)], axis=1)
    eig = np.linalg.eigvalsh(a)
    ok = eig[:, 0] > 1e-6 * np.maximum(eig[:, 2], 1e-300)
    out = fallback.copy()
    out[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return out


def global_positioning(num_images: int, obs_image: np.ndarray, obs_point: np.ndarray, directions: np.ndarray,
                       options: PositioningOptions | None = None, held_image: int = 0,
                       num_threads: int | None = None, initial_centers: np.ndarray | None = None
                       ) -> PositioningResult:
    """Camera centres and points from ray directions.

    obs_image (M,), obs_point (M,) int: the image and the point of each observation (points 0..P−1, each seen at
    least twice; every image observes some point); directions (M, 3): unit ray from the camera centre towards
    the point in world coordinates (R_iᵀ·x̂ for the normalised keypoint x̂). held_image: the image whose centre
    is held at the origin. num_threads: numba threads (None: one below 50,000 observations, else numba's
    default). initial_centers (I, 3): starting centres (shifted so that the held image's is at the origin), the
    points starting where their rays pass closest; None: random positions, as GLOMAP starts. Raises ValueError
    for bad shapes, indices or options.
    """
    options = options or PositioningOptions()
    options.check()
    start = time.perf_counter()
    obs_image = as_array("obs_image", obs_image, (None,), dtype=np.int64)
    m = obs_image.shape[0]
    obs_point = as_array("obs_point", obs_point, (m,), dtype=np.int64)
    directions = as_array("directions", directions, (m, 3))
    check_indices("obs_image", obs_image, num_images)
    if not 0 <= held_image < num_images:
        raise ValueError(f"held_image {held_image} out of range [0, {num_images})")
    num_points = int(obs_point.max()) + 1 if m else 0
    check_indices("obs_point", obs_point, max(num_points, 1))
    if num_points and np.any(np.bincount(obs_point, minlength=num_points) < 2):
        raise ValueError("every point needs at least two observations")
    norms = np.linalg.norm(directions, axis=1)
    if np.any(norms < 1e-12):
        raise ValueError("directions must be non-zero")
    directions = directions / norms[:, None]
    rng = np.random.default_rng(options.seed)
    state = _State(rng.uniform(-_INIT_EXTENT, _INIT_EXTENT, (num_images, 3)),
                   rng.uniform(-_INIT_EXTENT, _INIT_EXTENT, (num_points, 3)))
    if initial_centers is not None:
        start_centers = as_array("initial_centers", initial_centers, (num_images, 3))
        start_centers = start_centers - start_centers[held_image]
        state = _State(start_centers.copy(), _points_from_rays(start_centers, obs_image, obs_point, directions,
                                                               num_points, state.points))
    state.centers[held_image] = 0.0
    loss = Loss.parse(options.loss)
    evaluator = _RayEvaluator(num_images, obs_image, obs_point, directions, num_points, held_image, loss)
    solver_options = SolverOptions(max_num_iterations=options.max_num_iterations,
                                   function_tolerance=options.function_tolerance, loss=loss,
                                   initial_trust_region_radius=options.initial_trust_region_radius)
    solver_name = choose_linear_solver(evaluator.structure.n)
    solver = LINEAR_SOLVERS[solver_name](evaluator.structure, solver_options.max_linear_solver_iterations)
    threads = num_threads or (None if m >= _PARALLEL_MIN_OBSERVATIONS else 1)
    # numba's threads do the parallel work; BLAS stays serial beside them (as in ``optim.bundle``).
    with thread_limits(numba_threads=threads, blas_threads=1):
        result = levenberg_marquardt(evaluator, state, solver_options, solver, Timer())
    final = result.state
    initial_cost = result.records[0].cost if result.records else result.cost
    return PositioningResult(final.centers, final.points, evaluator.errors_deg(final), result.termination,
                             result.message, initial_cost, result.cost, result.records,
                             time.perf_counter() - start)


def _orthonormal_basis(d: np.ndarray) -> np.ndarray:
    """(M, 2, 3) rows b1, b2 with (b1, b2, d) orthonormal, for unit vectors d (M, 3)."""
    helper = np.zeros_like(d)
    use_x = np.abs(d[:, 0]) < 0.9
    helper[use_x, 0] = 1.0
    helper[~use_x, 1] = 1.0
    b1 = np.cross(helper, d)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(d, b1)
    return np.stack([b1, b2], axis=1)


def _trivial(s: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
    return s, np.ones_like(s)


def _huber(s: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
    root = np.sqrt(s)
    inside = s <= a * a
    return np.where(inside, s, 2.0 * a * root - a * a), np.where(inside, 1.0, a / np.maximum(root, 1e-300))


def _soft_l1(s: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
    root = np.sqrt(1.0 + s / (a * a))
    return 2.0 * a * a * (root - 1.0), 1.0 / root


def _cauchy(s: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
    return a * a * np.log1p(s / (a * a)), 1.0 / (1.0 + s / (a * a))


# ρ and ρ' of the losses, vectorised (Ceres's definitions, as ``raybundle.robust``). All have ρ'' ≤ 0, so Triggs'
# correction is a plain scaling by √ρ', as in Ceres's Corrector.
_LOSSES = {"trivial": _trivial, "huber": _huber, "soft_l1": _soft_l1, "cauchy": _cauchy}


def _robust_weights(loss: Loss, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ρ(s) and ρ'(s) of squared norms s (M,)."""
    return _LOSSES[loss.name](s, loss.scale)
