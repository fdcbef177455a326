"""Iterative closest point (ICP) registration of a source point cloud to a target, with trimming.

Each iteration pairs every source point with its nearest target point (``scipy.spatial.cKDTree``), drops pairs
farther than ``max_correspondence_distance``, keeps the ``trim_fraction`` closest of the rest (Trimmed ICP:
Chetverikov, Svirko, Stepanov & Krsek, "The Trimmed Iterative Closest Point Algorithm", ICPR 2002), and updates
the transform by one of the ``ICP_METHODS``:

- "point_to_point": the closed-form Umeyama fit to the pairs (Besl & McKay, "A Method for Registration of 3-D
  Shapes", TPAMI 1992; with scale, Zinßer, Schmidt & Niemann, "Point set registration with integrated scale
  estimation", PRIP 2005);
- "point_to_plane": linear least squares on the point-to-plane distances n·(T(p) − q) under a small-angle
  linearisation of the update (Chen & Medioni, "Object modelling by registration of multiple range images", IVC
  1992; the linear form of K.-L. Low, "Linear Least-Squares Optimization for Point-to-Plane ICP Surface
  Registration", UNC TR04-004, 2004), with an optional log-scale term about the pairs' centroid. Target normals come
  from PCA over each target point's k nearest neighbours (Hoppe et al., "Surface reconstruction from unorganized
  points", SIGGRAPH 1992).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from raybundle._validation import as_array, is_int
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.registration.umeyama import umeyama

__all__ = ["ICP_METHODS", "ICPMethod", "ICPOptions", "ICPResult", "estimate_normals", "icp"]

_MIN_PAIRS = 6  # fewer pairs than unknowns (6 or 7) leave the update undetermined
# Relative change of the RMS pair distance over two iterations below which the iteration is a 2-cycle.
_CYCLE_TOL = 1e-12
# Point-to-plane estimates the scale only from steps that rotate less than this (see _point_to_plane).
_SCALE_FREE_BELOW_RAD = math.radians(1.0)


def estimate_normals(points, k: int = 10) -> np.ndarray:
    """Unit normals (M, 3) of points (M, 3): the least-variance axis of each point's k nearest neighbours.

    The sign of each normal is arbitrary (point-to-plane ICP does not need it). Needs 3 ≤ k ≤ M. Raises
    ValueError for bad shapes, non-finite values or a bad k.
    """
    x = as_array("points", points, (None, 3))
    if not (isinstance(k, int | np.integer) and 3 <= k <= x.shape[0]):
        raise ValueError(f"k must be an integer in [3, {x.shape[0]}] (the number of points), got {k!r}")
    _, idx = cKDTree(x).query(x, k=int(k))
    nb = x[idx] - x[idx].mean(axis=1, keepdims=True)  # (M, k, 3)
    _, vecs = np.linalg.eigh(np.einsum("mki,mkj->mij", nb, nb))
    return vecs[:, :, 0]  # eigh sorts eigenvalues ascending


def _point_to_point(src: np.ndarray, dst: np.ndarray, normals: np.ndarray | None, with_scale: bool) -> Sim3:
    """The update dst ≈ δ(src) for the current pairs, by Umeyama."""
    return umeyama(src, dst, with_scale)


def _point_to_plane(src: np.ndarray, dst: np.ndarray, normals: np.ndarray, with_scale: bool) -> Sim3:
    """The update δ minimising Σ (n·(δ(p) − q))² linearised: δ(p) ≈ p + σ(p − c) + ω×(p − c) + τ.

    c is the pairs' source centroid, so that ω (rad), σ (log-scale) and τ are similarly conditioned; the normal
    equations are solved in the minimum-norm sense, as a flat target leaves directions free. The scale is freed
    only once the rotation step is below ``_SCALE_FREE_BELOW_RAD``: far from alignment the plane distances favour
    shrinking the source (first steps of σ ≈ −0.2 for a true scale of 1.3 in the tests), which can run on into
    a collapse onto a plane, where every plane distance is zero.
    """
    c = src.mean(axis=0)
    pc = src - c
    A = np.hstack([np.cross(pc, normals), normals, np.einsum("ij,ij->i", normals, pc)[:, None]])
    b = np.einsum("ij,ij->i", normals, dst - src)
    AtA, Atb = A.T @ A, A.T @ b
    sol = np.linalg.lstsq(AtA[:6, :6], Atb[:6], rcond=None)[0]
    scale = 1.0
    if with_scale and np.linalg.norm(sol[:3]) < _SCALE_FREE_BELOW_RAD:
        sol = np.linalg.lstsq(AtA, Atb, rcond=None)[0]
        scale = math.exp(sol[6])  # exp keeps the scale positive for any step
    R = rotvec_to_matrix(sol[:3])
    return Sim3(scale, R, c + sol[3:6] - scale * (R @ c))


class ICPMethod(NamedTuple):
    """An ICP variant: ``update(paired source (K, 3), paired target (K, 3), their target normals (K, 3) or None,
    with_scale) -> Sim3`` maps the moved source towards the target; ``needs_normals``: whether it reads normals."""

    update: Callable[[np.ndarray, np.ndarray, np.ndarray | None, bool], Sim3]
    needs_normals: bool


ICP_METHODS: dict[str, ICPMethod] = {
    "point_to_point": ICPMethod(_point_to_point, needs_normals=False),
    "point_to_plane": ICPMethod(_point_to_plane, needs_normals=True),
}


@dataclass(frozen=True)
class ICPOptions:
    """How ``icp`` pairs points and updates the transform.

    method: a key of ``ICP_METHODS``, "point_to_plane" (default) or "point_to_point".
    with_scale: also estimate a scale (Sim(3)); False keeps the initial scale. Default False.
    max_iterations: iterations at most. Default 100.
    max_correspondence_distance: pairs farther apart than this (target units) are dropped. Default inf.
    trim_fraction: the fraction of the remaining pairs, closest first, that the update uses, in (0, 1]; set it
        to about the expected overlap of source and target. Default 1.0 (no trimming).
    normal_neighbors: k of the PCA normals of the target (point_to_plane only), ≥ 3. Default 10.
    tolerance: converged when the update moves the paired source points by an RMS distance below this times the
        target's RMS radius (or when the trimmed pairs alternate between two sets). Default 1e-6.
    """

    method: str = "point_to_plane"
    with_scale: bool = False
    max_iterations: int = 100
    max_correspondence_distance: float = math.inf
    trim_fraction: float = 1.0
    normal_neighbors: int = 10
    tolerance: float = 1e-6

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        if self.method not in ICP_METHODS:
            raise ValueError(f"method must be one of {sorted(ICP_METHODS)}, got {self.method!r}")
        if not isinstance(self.with_scale, bool | np.bool_):
            raise ValueError(f"with_scale must be a bool, got {self.with_scale!r}")
        for name, low in (("max_iterations", 1), ("normal_neighbors", 3)):
            value = getattr(self, name)
            if not (is_int(value) and value >= low):
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        d = self.max_correspondence_distance
        if not (isinstance(d, int | float | np.number) and d > 0):
            raise ValueError(f"max_correspondence_distance must be positive (inf allowed), got {d!r}")
        if not (isinstance(self.trim_fraction, int | float | np.number) and 0.0 < self.trim_fraction <= 1.0):
            raise ValueError(f"trim_fraction must lie in (0, 1], got {self.trim_fraction!r}")
        if not (isinstance(self.tolerance, int | float | np.number) and 0.0 <= self.tolerance < math.inf):
            raise ValueError(f"tolerance must be finite and >= 0, got {self.tolerance!r}")


@dataclass(frozen=True, eq=False)
class ICPResult:
    """What ``icp`` found.

    transform: target_from_source ``Sim3`` (scale as given by the initial transform when with_scale is False);
    rmse: RMS distance of the final pairs (point-to-point distance for either method; NaN if there are none);
    inlier_mask (N,) bool: source points paired in the final iteration (within the distance and the trim);
    fitness: their fraction of the source points; iterations: updates made; converged: the tolerance was met;
    rmse_history: the RMS pair distance before each update, then at the result (iterations + 1 entries);
    message: why it stopped, in words.
    """

    transform: Sim3
    rmse: float
    inlier_mask: np.ndarray
    fitness: float
    iterations: int
    converged: bool
    rmse_history: list[float] = field(default_factory=list)
    message: str = ""


class _Pairing:
    """Nearest-neighbour pairing with the distance gate and the trim."""

    def __init__(self, target: np.ndarray, options: ICPOptions) -> None:
        self.tree = cKDTree(target)
        self.max_distance = float(options.max_correspondence_distance)
        self.trim = float(options.trim_fraction)

    def __call__(self, moved: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(source mask (N,), target index (N,), distance (N,)) of the kept pairs of moved source points (N, 3)."""
        dist, idx = self.tree.query(moved, distance_upper_bound=self.max_distance)
        ok = np.isfinite(dist)
        keep = math.ceil(self.trim * np.count_nonzero(ok))
        if keep < np.count_nonzero(ok):
            # argpartition on inf-padded distances puts the `keep` smallest finite ones first
            order = np.argpartition(np.where(ok, dist, np.inf), keep - 1)[:keep] if keep else np.zeros(0, int)
            ok = np.zeros_like(ok)
            ok[order] = True
        return ok, idx, dist


def _as_sim3(initial) -> Sim3:
    if initial is None:
        return Sim3.identity()
    if isinstance(initial, Rigid3):
        return Sim3.from_rigid(initial)
    if isinstance(initial, Sim3):
        return initial
    raise TypeError(f"initial must be a Sim3, a Rigid3 or None, got {type(initial).__name__}")


# A cloud whose second principal spread is below this fraction of its first (or whose first is 0) is a point or a
# line: rotations about it are not determined, so any "convergence" would be arbitrary.
_MIN_SPREAD_RATIO = 1e-9


def _check_spread(name: str, points: np.ndarray) -> None:
    """DegenerateConfigurationError when ``points`` (N, 3) are coincident or collinear."""
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if not sv[0] > 0:
        raise DegenerateConfigurationError(f"the {name} points all coincide: ICP has nothing to align")
    if sv[1] <= _MIN_SPREAD_RATIO * sv[0]:
        raise DegenerateConfigurationError(f"the {name} points are collinear: ICP cannot fix the rotation about "
                                           "their line")


def icp(source, target, initial: Sim3 | Rigid3 | None = None, options: ICPOptions | None = None) -> ICPResult:
    """Register source to target by trimmed ICP (see the module docstring); returns target_from_source.

    source (N, 3), target (M, 3) points, N ≥ 6 (M ≥ normal_neighbors for point_to_plane); initial: the starting
    target_from_source transform (identity when None); options: ``ICPOptions`` (defaults when None). Returns an
    ``ICPResult`` with inlier_mask (N,); fewer than 6 pairs in some iteration stops it with converged=False and a
    message. Raises ValueError for bad shapes, non-finite values, too few points or bad options;
    DegenerateConfigurationError (a ValueError) for coincident or collinear source or target points; TypeError for
    an initial or options of the wrong type.
    """
    opts = ICPOptions() if options is None else options
    if not isinstance(opts, ICPOptions):
        raise TypeError(f"options must be an ICPOptions, got {type(opts).__name__}")
    opts.check()
    src = as_array("source", source, (None, 3))
    dst = as_array("target", target, (None, 3))
    T = _as_sim3(initial)
    if src.shape[0] < _MIN_PAIRS or dst.shape[0] < _MIN_PAIRS:
        raise ValueError(f"icp needs at least {_MIN_PAIRS} source and target points, got {src.shape[0]} and "
                         f"{dst.shape[0]}")
    for name, cloud in (("source", src), ("target", dst)):
        _check_spread(name, cloud)
    method, pair = ICP_METHODS[opts.method], _Pairing(dst, opts)
    normals = estimate_normals(dst, opts.normal_neighbors) if method.needs_normals else None
    radius = float(np.sqrt(np.mean(np.sum((dst - dst.mean(axis=0)) ** 2, axis=1)))) or 1.0
    history: list[float] = []
    converged, message, iterations = False, f"max_iterations ({opts.max_iterations}) reached", 0
    while True:
        moved = T.apply(src)
        mask, idx, dist = pair(moved)
        k = int(np.count_nonzero(mask))
        history.append(float(np.sqrt(np.mean(dist[mask] ** 2))) if k else math.nan)
        if not converged and len(history) >= 3 and abs(history[-1] - history[-3]) <= _CYCLE_TOL * history[-1]:
            # the trim swaps a few pairs back and forth: the transform only alternates between two states
            converged, message = True, f"converged after {iterations} iterations (the pairs alternate)"
        if converged or iterations == opts.max_iterations:
            break
        if k < _MIN_PAIRS:
            message = f"only {k} pairs within max_correspondence_distance (need {_MIN_PAIRS})"
            break
        try:
            delta = method.update(moved[mask], dst[idx[mask]], None if normals is None else normals[idx[mask]],
                                  opts.with_scale)
        except DegenerateConfigurationError as exc:
            message = f"degenerate pairs: {exc}"
            break
        T = delta.compose(T)
        iterations += 1
        p = moved[mask]
        step = float(np.sqrt(np.mean(np.sum((delta.apply(p) - p) ** 2, axis=1)))) / radius
        if step <= opts.tolerance:
            converged, message = True, f"converged after {iterations} iterations"
    k = int(np.count_nonzero(mask))
    return ICPResult(transform=T, rmse=history[-1], inlier_mask=mask, fitness=k / src.shape[0],
                     iterations=iterations, converged=converged, rmse_history=history, message=message)

