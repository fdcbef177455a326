"""Covariance of the camera-side parameters (poses and intrinsics) of a solved ``BundleProblem``.

At a least-squares minimum the Gauss–Newton approximation gives Cov(θ) = σ²·(JᵀJ)⁻¹ (Hartley & Zisserman, 2nd
ed., §5.2.3 and Result 5.12; Triggs et al., "Bundle adjustment — a modern synthesis", 2000, §10), with the a
posteriori variance factor σ² = SSE/(m − n) for m scalar residuals and n variable parameters. The camera-side
block of (JᵀJ)⁻¹ is the inverse of the reduced camera system S = U − W·V⁻¹·Wᵀ (the Schur complement of the point
blocks), so it is formed from the same per-observation Jacobians and point elimination that the solver uses
(``BundleEvaluator.linearize`` and ``optim.linear.schur.assemble``, undamped) and never needs the points' inverse.

Pose entries refer to the solver's local parameterisation: the left-multiplicative rotation update δθ (3, radians)
then the translation δt (3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.optim.config import BundleConfig
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.optim.linear.schur import assemble
from raybundle.robust.loss import Loss
from raybundle.scene.bundle_problem import BundleProblem

__all__ = ["CovarianceOptions", "ParameterCovariance", "parameter_covariance"]


@dataclass
class CovarianceOptions:
    """Options of ``parameter_covariance``.

    scale_by_residual_variance: multiply (JᵀJ)⁻¹ by σ² = SSE/(m − n) estimated from the residuals (True, as
        OpenCV's calibrateCamera and MATLAB do); otherwise trust the observations' sigmas (σ² = 1).
    rcond: S (after scaling its diagonal to 1) counts as singular when its smallest eigenvalue is below rcond
        times its largest (1e-12): a free gauge or a parameter the data do not constrain.
    """

    scale_by_residual_variance: bool = True
    rcond: float = 1e-12

    def check(self) -> None:
        """Raise ValueError for a bad option."""
        if not (np.isfinite(self.rcond) and 0 < self.rcond < 1):
            raise ValueError(f"rcond must lie in (0, 1), got {self.rcond}")


@dataclass
class ParameterCovariance:
    """Covariance of the variable camera-side parameters of a problem.

    covariance (n, n): over the solver's camera-side vector (variable poses and intrinsics, in its layout).
    sigma2: the variance factor applied; sse: the sum of squared (whitened) residuals; num_residuals m (twice the
    observations); num_parameters n_all (camera side plus 3 per variable point); dof = m − n_all.
    pose_offset (I,), intr_offset (C,): where each image's pose (6) and each camera's variable intrinsics start
    in ``covariance``, −1 when constant; intrinsic_masks: per camera (K,) bool, True for variable parameters.
    """

    covariance: np.ndarray
    sigma2: float
    sse: float
    num_residuals: int
    num_parameters: int
    dof: int
    pose_offset: np.ndarray
    intr_offset: np.ndarray
    intrinsic_masks: list[np.ndarray]

    def intrinsics(self, camera: int) -> np.ndarray:
        """Covariance (K, K) of camera ``camera``'s parameters in its model's order; 0 rows/columns where held."""
        mask = self.intrinsic_masks[camera]
        out = np.zeros((mask.size, mask.size))
        if self.intr_offset[camera] >= 0:
            idx = self.intr_offset[camera] + np.arange(int(mask.sum()))
            out[np.ix_(mask, mask)] = self.covariance[np.ix_(idx, idx)]
        return out

    def intrinsic_std(self, camera: int) -> np.ndarray:
        """Standard deviations (K,) of camera ``camera``'s parameters; 0 where held constant."""
        return np.sqrt(np.maximum(np.diag(self.intrinsics(camera)), 0.0))

    def pose(self, image: int) -> np.ndarray | None:
        """Covariance (6, 6) of image ``image``'s pose update (δθ, δt); None when the pose is constant."""
        start = self.pose_offset[image]
        if start < 0:
            return None
        return self.covariance[start:start + 6, start:start + 6].copy()


def parameter_covariance(problem: BundleProblem, config: BundleConfig | None = None,
                         options: CovarianceOptions | None = None) -> ParameterCovariance:
    """σ²·(JᵀJ)⁻¹ restricted to the camera-side parameters of ``problem`` at its current values.

    ``config`` names what is variable, as for ``bundle_adjust``; evaluate at the solution of the same config.
    The residuals are the whitened ones (divided by ``observations.sigma``) without a robust loss. The problem is
    not modified. Raises ValueError when there are no more residuals than parameters, when a variable point is
    not determined by its observations, or when the reduced system is singular (free gauge: hold poses, points
    or use ``Gauge.FIX_FIRST_POSE`` plus a scale, or parameters the data cannot determine).
    """
    config = config or BundleConfig()
    opts = CovarianceOptions() if options is None else options
    opts.check()
    ev = BundleEvaluator(problem, config, Loss())
    st = ev.structure
    m, n_all = 2 * problem.num_observations, ev.num_parameters
    dof = m - n_all
    if dof <= 0:
        raise ValueError(f"the covariance needs more residuals ({m}) than variable parameters ({n_all})")
    lin = ev.linearize(ev.initial_state())
    sse = float(np.sum(lin.r * lin.r))
    if not np.isfinite(sse):
        raise ValueError("the residuals are not finite at the current parameters (a point behind a camera?)")
    system = assemble(st, lin.jc, lin.jp, lin.r, np.zeros(st.n), np.zeros((problem.num_points, 3)))
    if system is None:
        raise ValueError("a variable point is not determined by its observations (seen from too few views)")
    upper = np.triu(system.dense())  # dense() fills the diagonal blocks in full, the rest above the diagonal
    S = upper + np.triu(upper, 1).T
    d = np.diag(S)
    if np.any(d <= 0):
        raise ValueError("a variable parameter has no effect on the residuals, so its covariance is undefined")
    scale = 1.0 / np.sqrt(d)
    Sn = S * scale[:, None] * scale[None, :]
    w, v = np.linalg.eigh(Sn)
    if not w[0] > opts.rcond * w[-1]:
        raise ValueError("the normal equations are singular: the gauge is free or some parameters are not "
                         "determined by the data; hold more parameters constant (BundleConfig)")
    sigma2 = sse / dof if opts.scale_by_residual_variance else 1.0
    inv = (v / w) @ v.T
    cov = sigma2 * inv * scale[:, None] * scale[None, :]
    masks = [config.intrinsic_mask(problem, c) for c in range(problem.num_cameras)]
    return ParameterCovariance(covariance=cov, sigma2=float(sigma2), sse=sse, num_residuals=m,
                               num_parameters=n_all, dof=dof, pose_offset=st.pose_offset.copy(),
                               intr_offset=st.intr_offset.copy(), intrinsic_masks=masks)
