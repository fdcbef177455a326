"""Residuals and Jacobians of the bundle objective against finite differences, for every model and loss."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle import BundleConfig
from raybundle.camera import CAMERA_MODELS
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.robust.loss import LOSSES, Loss
from raybundle.synthetic.bundle import make_problem

EPS = 1e-6


def numeric_jacobian(ev: BundleEvaluator, state) -> np.ndarray:
    n, num_points = ev.structure.n, ev.problem.num_points
    cols = []
    for k in range(n + 3 * num_points):
        step = np.zeros(n + 3 * num_points)
        step[k] = EPS
        r = []
        for sign in (1, -1):
            moved = ev.plus(state, sign * step[:n], sign * step[n:].reshape(-1, 3))
            r.append(ev.residuals(moved)[1].ravel())
        cols.append((r[0] - r[1]) / (2 * EPS))
    return np.column_stack(cols)


@pytest.mark.parametrize("model", sorted(CAMERA_MODELS))
def test_jacobian_matches_finite_differences(model, dense_jacobian):
    scene = make_problem(num_cameras=3, num_points=12, camera_model=model, seed=1)
    ev = BundleEvaluator(scene.problem, BundleConfig(), Loss())
    state = ev.initial_state()
    lin = ev.linearize(state)
    np.testing.assert_allclose(lin.r.ravel(), ev.residuals(state)[1].ravel(), rtol=0, atol=1e-12)
    analytic = dense_jacobian(ev, lin)
    numeric = numeric_jacobian(ev, state)
    scale = np.abs(numeric).max(axis=0) + 1e-9
    assert np.max(np.abs(analytic - numeric) / scale) < 1e-5


def test_jacobian_with_shared_camera_and_partial_intrinsics(dense_jacobian):
    scene = make_problem(num_cameras=4, num_points=15, camera_model="OPENCV", shared_intrinsics=True, seed=2)
    config = BundleConfig(constant_intrinsics={"*": ["cx", "cy", "p2"]}, constant_poses={1})
    ev = BundleEvaluator(scene.problem, config, Loss())
    assert ev.structure.n == 6 * 3 + 5  # three variable poses, one shared camera with 5 variable parameters
    state = ev.initial_state()
    analytic = dense_jacobian(ev, ev.linearize(state))
    numeric = numeric_jacobian(ev, state)
    scale = np.abs(numeric).max(axis=0) + 1e-9
    assert np.max(np.abs(analytic - numeric) / scale) < 1e-5


@pytest.mark.parametrize("name", sorted(set(LOSSES) - {"trivial"}))
def test_robust_gradient_is_the_gradient_of_the_robust_cost(name, dense_jacobian):
    """Triggs' correction rescales r and J so that J̃ᵀ·r̃ = ∇ 0.5·Σρ(‖r‖²): the step is an IRLS step."""
    scene = make_problem(num_cameras=3, num_points=10, outlier_fraction=0.2, seed=3)
    loss = Loss(name, 2.0)
    ev = BundleEvaluator(scene.problem, BundleConfig(), loss)
    state = ev.initial_state()
    lin = ev.linearize(state)
    gradient = dense_jacobian(ev, lin).T @ lin.r.ravel()
    n, num_points = ev.structure.n, ev.problem.num_points
    numeric = np.empty_like(gradient)
    for k in range(gradient.size):
        step = np.zeros(gradient.size)
        step[k] = EPS
        costs = [ev.residuals(ev.plus(state, s * step[:n], s * step[n:].reshape(num_points, 3)))[0]
                 for s in (1, -1)]
        numeric[k] = (costs[0] - costs[1]) / (2 * EPS)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


def test_cost_is_half_sum_of_loss():
    scene = make_problem(num_cameras=3, num_points=10, outlier_fraction=0.2, seed=4)
    ev = BundleEvaluator(scene.problem, BundleConfig(), Loss("cauchy", 1.5))
    state = ev.initial_state()
    cost, r = ev.residuals(state)
    rho, _, _ = Loss("cauchy", 1.5).evaluate(np.sum(r**2, axis=1))
    assert cost == pytest.approx(0.5 * rho.sum(), rel=1e-12)


def test_sigma_whitens_residuals():
    scene = make_problem(num_cameras=3, num_points=10, seed=5)
    problem = scene.problem
    unit = BundleEvaluator(problem, BundleConfig(), Loss()).residuals(
        BundleEvaluator(problem, BundleConfig(), Loss()).initial_state())[1]
    problem.observations.sigma = np.full(problem.num_observations, 2.0)
    ev = BundleEvaluator(problem, BundleConfig(), Loss())
    np.testing.assert_allclose(ev.residuals(ev.initial_state())[1], unit / 2.0)
