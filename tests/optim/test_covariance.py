"""parameter_covariance against σ²·(JᵀJ)⁻¹ formed densely from the full Jacobian, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.optim.bundle import bundle_adjust
from raybundle.optim.config import BundleConfig, Gauge
from raybundle.optim.covariance import CovarianceOptions, ParameterCovariance, parameter_covariance
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.robust.loss import Loss
from raybundle.synthetic.bundle import make_problem


def _dense_reference(problem, config, dense_jacobian):
    ev = BundleEvaluator(problem, config, Loss())
    lin = ev.linearize(ev.initial_state())
    J = dense_jacobian(ev, lin)
    keep = np.r_[np.ones(ev.structure.n, bool), np.repeat(ev.point_var, 3)]
    J = J[:, keep]
    r = lin.r.ravel()
    sigma2 = r @ r / (J.shape[0] - J.shape[1])
    return sigma2 * np.linalg.inv(J.T @ J)[: ev.structure.n, : ev.structure.n], ev


@pytest.mark.parametrize("shared", [True, False], ids=["shared_camera", "camera_per_image"])
def test_matches_dense_inverse_with_variable_points(shared, dense_jacobian):
    scene = make_problem(num_cameras=5, num_points=40, camera_model="OPENCV", shared_intrinsics=shared,
                         noise_px=0.5, seed=4)
    problem = scene.problem
    config = BundleConfig(constant_poses={0, 1}, constant_intrinsics={"*": ["p1", "p2"]})
    bundle_adjust(problem, config)
    ref, ev = _dense_reference(problem, config, dense_jacobian)
    cov = parameter_covariance(problem, config)
    assert isinstance(cov, ParameterCovariance)
    assert cov.covariance.shape == (ev.structure.n, ev.structure.n)
    np.testing.assert_allclose(cov.covariance, ref, rtol=1e-6, atol=1e-12 * np.abs(ref).max())
    assert cov.num_residuals == 2 * problem.num_observations
    assert cov.dof == cov.num_residuals - cov.num_parameters
    assert cov.pose(0) is None and cov.pose(2).shape == (6, 6)
    c0 = cov.intrinsics(0)
    assert c0.shape == (8, 8) and np.all(c0[6:] == 0) and np.all(cov.intrinsic_std(0)[:6] > 0)


def test_constant_points_and_sigmas(dense_jacobian):
    scene = make_problem(num_cameras=4, num_points=30, camera_model="PINHOLE", shared_intrinsics=True, seed=5)
    problem = scene.problem
    problem.observations.sigma = np.random.default_rng(0).uniform(0.5, 2.0, problem.num_observations)
    config = BundleConfig(constant_points=set(range(problem.num_points)))
    ref, _ = _dense_reference(problem, config, dense_jacobian)
    cov = parameter_covariance(problem, config)
    np.testing.assert_allclose(cov.covariance, ref, rtol=1e-6, atol=1e-12 * np.abs(ref).max())
    unscaled = parameter_covariance(problem, config, CovarianceOptions(scale_by_residual_variance=False))
    assert unscaled.sigma2 == 1.0
    np.testing.assert_allclose(unscaled.covariance * cov.sigma2, cov.covariance, rtol=1e-10)


def test_refusals():
    scene = make_problem(num_cameras=4, num_points=30, camera_model="PINHOLE", shared_intrinsics=True, seed=6)
    with pytest.raises(ValueError, match="singular"):
        parameter_covariance(scene.problem, BundleConfig(gauge=Gauge.FREE))  # 7 free gauge directions
    tiny = make_problem(num_cameras=2, num_points=2, camera_model="PINHOLE", seed=6).problem
    with pytest.raises(ValueError, match="more residuals"):
        parameter_covariance(tiny, BundleConfig())
    with pytest.raises(ValueError, match="rcond"):
        CovarianceOptions(rcond=0.0).check()
