"""Affine structure from motion by factorization of the measurement matrix.

Tomasi & Kanade, "Shape and motion from image streams under orthography: a factorization method", IJCV 9(2), 1992:
register each frame on its centroid, take the rank-3 SVD W ≈ M̂ Ŝ, then find the 3×3 Q that makes every frame's
rows of M = M̂ Q orthonormal (the metric upgrade, solved linearly for L = Q Qᵀ). Scaled orthography (weak
perspective) only asks the two rows of a frame to be orthogonal and of equal length (Poelman & Kanade, PAMI 19(3),
1997, Sec. 3). Missing entries are handled by alternating least squares on [M | t] and [S; 1] (Buchanan &
Fitzgibbon, CVPR 2005, review the method and its slow convergence), started from the SVD of the mean-filled matrix.

Layout: ``W (2F, P)`` stacks the u (x) coordinates of frames 0..F−1 in rows 0..F−1 and their v (y) coordinates in
rows F..2F−1, as Tomasi & Kanade's W = [U; V] and the ``[Xs; Ys]`` of the MATLAB track files. The model is
``u[f, p] = i_f · X_p + t_f[0]`` and ``v[f, p] = j_f · X_p + t_f[1]``. The shape is defined up to a rotation
(fixed here by the rotation that best maps frame 0's i_0, j_0 onto (1, 0, 0), (0, 1, 0): exactly for noise-free
data, so the world axes are frame 0's camera axes, x right, y down, z forward) and, under orthography, a
reflection through the image plane (the depth reversal ambiguity), which no method can resolve from the images.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from raybundle._threads import thread_limits
from raybundle._validation import as_array
from raybundle.geometry.rotation import nearest_rotation

logger = logging.getLogger(__name__)

MIN_FRAMES, MIN_POINTS = 3, 4


def _sym_row(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows g with g · vech(L) = aᵀ L b for symmetric L, vech(L) = (L00, L01, L02, L11, L12, L22); a, b (F, 3)."""
    return np.stack([a[:, 0] * b[:, 0], a[:, 0] * b[:, 1] + a[:, 1] * b[:, 0], a[:, 0] * b[:, 2] + a[:, 2] * b[:, 0],
                     a[:, 1] * b[:, 1], a[:, 1] * b[:, 2] + a[:, 2] * b[:, 1], a[:, 2] * b[:, 2]], axis=1)


def _orthographic(i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|i_f|² = |j_f|² = 1 and i_f · j_f = 0 for every frame."""
    f = i.shape[0]
    return (np.vstack([_sym_row(i, i), _sym_row(j, j), _sym_row(i, j)]),
            np.concatenate([np.ones(2 * f), np.zeros(f)]))


def _scaled_orthographic(i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|i_f|² = |j_f|² and i_f · j_f = 0; |i_0|² = 1 fixes the overall scale (otherwise L = 0 would do)."""
    f = i.shape[0]
    return (np.vstack([_sym_row(i, i) - _sym_row(j, j), _sym_row(i, j), _sym_row(i[:1], i[:1])]),
            np.concatenate([np.zeros(2 * f), [1.0]]))


# Camera model name -> the linear metric constraints (G, c) with G · vech(L) = c on the rows of M̂.
METRIC_CONSTRAINTS: dict[str, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]] = {
    "orthographic": _orthographic,
    "scaled_orthographic": _scaled_orthographic,
}


@dataclass
class FactorizationOptions:
    """Options of ``factorize`` and ``factorize_missing``.

    camera: a key of ``METRIC_CONSTRAINTS`` ("orthographic": unit, orthogonal rows; "scaled_orthographic": a
      free scale per frame). Default "orthographic".
    rank_tolerance: data whose third singular value is below ``rank_tolerance`` times the first are rejected as
      rank-deficient (planar scene, or no rotation). Default 1e-6.
    pd_floor: when noise makes L = QQᵀ indefinite, its eigenvalues are clipped up to ``pd_floor`` times the
      largest one (the nearest positive-definite matrix, up to that floor). Default 1e-6.
    max_num_iterations: ALS sweeps of ``factorize_missing`` (one sweep solves the points, then the frames).
      Default 500.
    function_tolerance: ``factorize_missing`` stops when a sweep lowers the sum of squared residuals by less than
      this fraction. Default 1e-10.
    """

    camera: str = "orthographic"
    rank_tolerance: float = 1e-6
    pd_floor: float = 1e-6
    max_num_iterations: int = 500
    function_tolerance: float = 1e-10

    def check(self) -> None:
        if self.camera not in METRIC_CONSTRAINTS:
            raise ValueError(f"camera must be one of {sorted(METRIC_CONSTRAINTS)}, got {self.camera!r}")
        if not 0 < self.rank_tolerance < 1:
            raise ValueError(f"rank_tolerance must lie in (0, 1), got {self.rank_tolerance}")
        if not 0 < self.pd_floor < 1:
            raise ValueError(f"pd_floor must lie in (0, 1), got {self.pd_floor}")
        if int(self.max_num_iterations) != self.max_num_iterations or self.max_num_iterations < 1:
            raise ValueError(f"max_num_iterations must be a positive integer, got {self.max_num_iterations}")
        if not self.function_tolerance >= 0:
            raise ValueError(f"function_tolerance must be >= 0, got {self.function_tolerance}")


@dataclass
class Factorization:
    """Motion and shape of an affine factorization of W (2F, P).

    rows_i, rows_j (F, 3): the camera axes i_f, j_f in world coordinates (unit and orthogonal up to noise under
    orthography); translation (F, 2): the image of the world origin (the shape's centroid) in each frame;
    shape (P, 3): the points X_p; residual_rms_px: sqrt(mean over observations of |x − x̂|²), the RMS 2D distance
    between measured and reprojected points; singular_values (min(2F, P),): of the registered W (of the
    ALS-completed one for missing data); used_pd_fallback: L = QQᵀ was not positive definite and was clipped;
    iterations / converged: ALS sweeps and whether the tolerance was met (0 / True for ``factorize``).
    """

    rows_i: np.ndarray
    rows_j: np.ndarray
    translation: np.ndarray
    shape: np.ndarray
    residual_rms_px: float
    singular_values: np.ndarray
    used_pd_fallback: bool
    iterations: int = 0
    converged: bool = True

    @property
    def num_frames(self) -> int:
        return int(self.rows_i.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.shape.shape[0])

    @property
    def scales(self) -> np.ndarray:
        """(F,) mean length of i_f and j_f: the weak-perspective scale (1 under orthography, up to noise)."""
        return 0.5 * (np.linalg.norm(self.rows_i, axis=1) + np.linalg.norm(self.rows_j, axis=1))

    def reproject(self) -> np.ndarray:
        """(2F, P) the model M S + t in the layout of W."""
        motion = np.vstack([self.rows_i, self.rows_j])
        return motion @ self.shape.T + np.concatenate([self.translation[:, 0], self.translation[:, 1]])[:, None]


def _check_w(w, name: str = "W") -> np.ndarray:
    w = as_array(name, w, (None, None), finite=False)
    if w.shape[0] % 2:
        raise ValueError(f"{name} must have shape (2F, P) with u rows then v rows, got an odd row count {w.shape}")
    f, p = w.shape[0] // 2, w.shape[1]
    if f < MIN_FRAMES or p < MIN_POINTS:
        raise ValueError(f"{name} needs at least {MIN_FRAMES} frames and {MIN_POINTS} points, got {f} and {p}")
    return w


def _metric_upgrade(m_hat: np.ndarray, s_hat: np.ndarray, options: FactorizationOptions):
    """M = M̂ Q, S = Q⁻¹ Ŝ with L = QQᵀ from the linear constraints; then rotate frame 0 onto the world axes."""
    f = m_hat.shape[0] // 2
    g, c = METRIC_CONSTRAINTS[options.camera](m_hat[:f], m_hat[f:])
    sv = np.linalg.svd(g, compute_uv=False)
    if sv[-1] <= 1e-10 * sv[0]:
        raise ValueError("the motion is degenerate: the metric constraints do not determine L = QQᵀ "
                         "(too little rotation between the frames)")
    vech = np.linalg.lstsq(g, c, rcond=None)[0]
    ell = np.array([[vech[0], vech[1], vech[2]], [vech[1], vech[3], vech[4]], [vech[2], vech[4], vech[5]]])
    evals, evecs = np.linalg.eigh(ell)
    fallback = bool(evals[0] <= options.pd_floor * abs(evals[-1]))
    if evals[-1] <= 0:
        raise ValueError("the metric upgrade failed: L = QQᵀ has no positive eigenvalue")
    if fallback:
        logger.info("metric upgrade: L has eigenvalues %s; clipped to the nearest positive-definite matrix", evals)
        ell = (evecs * np.maximum(evals, options.pd_floor * evals[-1])) @ evecs.T
    q = np.linalg.cholesky(ell)
    m, s = m_hat @ q, np.linalg.solve(q, s_hat)  # s (3, P)
    # Gauge: the rotation that best maps frame 0's axes onto x and y (polar factor, so noise keeps it orthogonal).
    r = nearest_rotation(np.vstack([m[0], m[f], np.cross(m[0], m[f])]))
    return m @ r.T, (r @ s).T, fallback


def _finish(w, obs, m_hat, s_hat, t, singular_values, options, iterations=0, converged=True) -> Factorization:
    m, s, fallback = _metric_upgrade(m_hat, s_hat, options)
    f = w.shape[0] // 2
    res = Factorization(m[:f], m[f:], np.stack([t[:f], t[f:]], axis=1), s, 0.0, singular_values, fallback,
                        iterations, converged)
    err = np.where(obs, w - res.reproject(), 0.0)
    n_obs = np.count_nonzero(obs) // 2
    res.residual_rms_px = float(np.sqrt(np.sum(err**2) / n_obs))
    return res


def _check_rank(sv: np.ndarray, options: FactorizationOptions) -> None:
    if sv.size < 3 or sv[2] <= options.rank_tolerance * sv[0]:
        raise ValueError(f"W is rank-deficient: singular values {sv[:3]} (a planar scene or no rotation); "
                         "the factorization needs rank 3")


def factorize(w, options: FactorizationOptions | None = None) -> Factorization:
    """Tomasi–Kanade factorization of a complete measurement matrix.

    w (2F, P): u rows of frames 0..F−1, then their v rows; F >= 3, P >= 4, finite (use ``factorize_missing`` for
    incomplete tracks). Returns a ``Factorization``. Raises ValueError for a bad shape, a non-finite entry,
    rank-deficient data or degenerate motion.
    """
    options = options or FactorizationOptions()
    options.check()
    w = _check_w(w)
    if not np.all(np.isfinite(w)):
        bad = tuple(int(k) for k in np.argwhere(~np.isfinite(w))[0])
        raise ValueError(f"W has a non-finite value at index {bad}; pass a mask of the observed entries to "
                         "factorize_missing for incomplete tracks")
    t = w.mean(axis=1)
    u, sv, vt = np.linalg.svd(w - t[:, None], full_matrices=False)
    _check_rank(sv, options)
    # Split the singular values evenly between motion and shape, as Tomasi & Kanade do; Q absorbs the difference.
    root = np.sqrt(sv[:3])
    return _finish(w, np.ones(w.shape, bool), u[:, :3] * root, root[:, None] * vt[:3], t, sv, options)


def _expand_mask(mask, w: np.ndarray) -> np.ndarray:
    f, p = w.shape[0] // 2, w.shape[1]
    mask = np.asarray(mask)
    if mask.dtype != bool:
        raise ValueError(f"mask must be boolean, got dtype {mask.dtype}")
    if mask.shape == (f, p):
        return np.vstack([mask, mask])
    if mask.shape != (2 * f, p):
        raise ValueError(f"mask must have shape ({f}, {p}) or ({2 * f}, {p}), got {mask.shape}")
    if np.any(mask[:f] != mask[f:]):
        raise ValueError("mask: a point's u and v must be observed together (rows f and F + f differ)")
    return mask


def _als(wz: np.ndarray, wt: np.ndarray, a: np.ndarray, options: FactorizationOptions):
    """ALS sweeps from a (2F, 4) = [M | t]; wz (2F, P) the data with gaps zeroed, wt (2F, P) 1 where observed.

    Returns [M | t] (2F, 4), [S | 1] (P, 4), the number of sweeps and whether the tolerance was met.
    """
    cost = np.inf
    converged, it = False, 0
    for it in range(1, int(options.max_num_iterations) + 1):  # noqa: B007 (it is reported)
        # Points: min over X_p of Σ_r obs (w_rp − m_r·X_p − t_r)²  — one 3×3 normal system per point.
        m, tr = a[:, :3], a[:, 3]
        h = (wt.T @ (m[:, :, None] * m[:, None, :]).reshape(-1, 9)).reshape(-1, 3, 3)
        s = np.linalg.solve(h, ((wz - wt * tr[:, None]).T @ m)[..., None])[..., 0]
        # Rows: min over [m_r, t_r] of Σ_p obs (w_rp − m_r·X_p − t_r)²  — one 4×4 normal system per row.
        b = np.column_stack([s, np.ones(s.shape[0])])  # (P, 4)
        h = (wt @ (b[:, :, None] * b[:, None, :]).reshape(-1, 16)).reshape(-1, 4, 4)
        a = np.linalg.solve(h, (wz @ b)[..., None])[..., 0]
        new_cost = float(np.sum((wt * (wz - a @ b.T)) ** 2))
        if np.isfinite(cost) and cost - new_cost <= options.function_tolerance * cost:
            converged = True
            break
        cost = new_cost
    return a, b, it, converged


def factorize_missing(w, mask, options: FactorizationOptions | None = None) -> Factorization:
    """Factorization of a measurement matrix with missing entries, by alternating least squares.

    w (2F, P): layout as in ``factorize``; entries where ``mask`` is False are ignored (may be NaN).
    mask (F, P) or (2F, P) bool: True where observed. Every point must be seen in >= 2 frames and every frame must
    see >= 4 points. The ALS alternates between the points X_p and each row's [m_r, t_r]; it starts from the
    rank-3 SVD of the matrix with the missing entries filled by their row means. Returns a ``Factorization``.
    """
    options = options or FactorizationOptions()
    options.check()
    w = _check_w(w)
    obs = _expand_mask(mask, w)
    f = w.shape[0] // 2
    if not np.all(np.isfinite(w[obs])):
        raise ValueError("W has a non-finite value at an observed entry")
    if (short := np.flatnonzero(obs[:f].sum(axis=0) < 2)).size:
        raise ValueError(f"point {int(short[0])} is seen in fewer than 2 frames ({short.size} such points)")
    if (short := np.flatnonzero(obs[:f].sum(axis=1) < MIN_POINTS)).size:
        raise ValueError(f"frame {int(short[0])} sees fewer than {MIN_POINTS} points")
    wz, wt = np.where(obs, w, 0.0), obs.astype(np.float64)
    t = wz.sum(axis=1) / wt.sum(axis=1)
    filled = np.where(obs, w, t[:, None])
    u, sv, _ = np.linalg.svd(filled - t[:, None], full_matrices=False)
    _check_rank(sv, options)
    a = np.column_stack([u[:, :3] * sv[:3], t])  # (2F, 4) = [M | t]
    # Each sweep is a handful of small BLAS calls; on shared cores a BLAS thread pool waking for each of them costs
    # far more than the work (hotel, 30% missing: 0.03 s serial, 2.7 s with 2 threads under load), as in bundle.py.
    with thread_limits(blas_threads=1):
        a, b, it, converged = _als(wz, wt, a, options)
    if not converged:
        logger.warning("factorize_missing: no convergence after %d sweeps", it)
    # Centre the shape so that t is the image of its centroid, then upgrade the 3-column block as for complete data.
    s = b[:, :3]
    centroid = s.mean(axis=0)
    m, t = a[:, :3], a[:, 3] + a[:, :3] @ centroid
    # Singular values of W with its gaps filled by the model: the observed entries keep their residual structure.
    completed = np.where(obs, w, m @ (s - centroid).T + t[:, None])
    sv = np.linalg.svd(completed - completed.mean(axis=1, keepdims=True), compute_uv=False)
    _check_rank(sv, options)
    return _finish(w, obs, m, (s - centroid).T, t, sv, options, it, converged)
