"""The Schur-complement step against the damped normal equations solved densely with numpy."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle import BundleConfig, SolverOptions
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.optim.linear import LINEAR_SOLVERS, choose_linear_solver
from raybundle.optim.linear.iterative_schur import conjugate_gradients
from raybundle.optim.linear.schur import assemble
from raybundle.optim.minimizer import Linearized, Timer, compute_step
from raybundle.robust.loss import Loss
from raybundle.synthetic.bundle import make_problem

CONFIGS = {
    "free": BundleConfig(),
    "constant_pose_and_points": BundleConfig(constant_poses={0, 2}, constant_points={1, 5, 7}),
    "focal_only": BundleConfig(constant_intrinsics={"*": ["k1", "k2"]}),
}


def setup(config, shared=False, model="BAL"):
    scene = make_problem(num_cameras=5, num_points=40, camera_model=model, shared_intrinsics=shared, seed=11)
    ev = BundleEvaluator(scene.problem, config, Loss())
    lz = Linearized(ev, ev.linearize(ev.initial_state()), SolverOptions())
    return ev, lz


def dense_step(ev, lz, mu, dense_jacobian):
    jac = dense_jacobian(ev, lz.lin)
    n = ev.structure.n
    var = np.concatenate([np.ones(n, bool), np.repeat(ev.point_var, 3)])
    jac = jac[:, var]
    damping = np.concatenate([lz.damping_cameras, lz.damping_points[ev.point_var].ravel()])
    lhs = jac.T @ jac + mu * np.diag(damping)
    delta = np.linalg.solve(lhs, -jac.T @ lz.lin.r.ravel())
    return delta[:n], delta[n:].reshape(-1, 3), jac


@pytest.mark.parametrize("config_name", sorted(CONFIGS))
@pytest.mark.parametrize("linear_solver", sorted(LINEAR_SOLVERS))
@pytest.mark.parametrize("shared", [False, True])
def test_schur_step_equals_dense_normal_equations(config_name, linear_solver, shared, dense_jacobian):
    ev, lz = setup(CONFIGS[config_name], shared=shared)
    mu = 1e-3
    solver = LINEAR_SOLVERS[linear_solver](ev.structure, 500)
    step = compute_step(ev, lz, mu, solver, 1e-12, Timer())
    dc, dp, jac = dense_step(ev, lz, mu, dense_jacobian)
    np.testing.assert_allclose(step.dc, dc, rtol=1e-6, atol=1e-9 * np.abs(dc).max())
    np.testing.assert_allclose(step.dp[ev.point_var], dp, rtol=1e-6, atol=1e-9 * np.abs(dp).max())
    assert np.all(step.dp[~ev.point_var] == 0)
    predicted = 0.5 * np.sum(lz.lin.r**2) - 0.5 * np.sum((lz.lin.r.ravel() + jac @ np.concatenate([dc, dp.ravel()]))**2)
    assert step.model_cost_change == pytest.approx(predicted, rel=1e-8)


def test_reduced_matrix_is_the_schur_complement(dense_jacobian):
    ev, lz = setup(BundleConfig(), shared=True, model="SIMPLE_RADIAL")
    mu = 0.1
    system = assemble(ev.structure, lz.lin.jc, lz.lin.jp, lz.lin.r, mu * lz.damping_cameras, mu * lz.damping_points)
    jac = dense_jacobian(ev, lz.lin)
    n = ev.structure.n
    h = jac.T @ jac + mu * np.diag(np.concatenate([lz.damping_cameras, lz.damping_points.ravel()]))
    g = jac.T @ lz.lin.r.ravel()
    s_ref = h[:n, :n] - h[:n, n:] @ np.linalg.solve(h[n:, n:], h[n:, :n])
    rhs_ref = -g[:n] + h[:n, n:] @ np.linalg.solve(h[n:, n:], g[n:])
    dense = system.dense()
    upper = np.triu_indices(n)
    np.testing.assert_allclose(dense[upper], s_ref[upper], rtol=1e-8, atol=1e-8 * np.abs(s_ref).max())
    np.testing.assert_allclose(system.rhs, rhs_ref, rtol=1e-8, atol=1e-10 * np.abs(rhs_ref).max())
    np.testing.assert_allclose(system.gradient_cameras, g[:n], rtol=1e-10, atol=1e-12 * np.abs(g).max())


def test_own_camera_shares_the_pose_block():
    ev, _ = setup(BundleConfig())
    st = ev.structure
    assert st.num_blocks == 5 and np.all(st.bsize == 9)  # pose (6) + f, k1, k2 per image
    assert np.all(st.obs_blocks[:, 1] == -1)
    ev_shared, _ = setup(BundleConfig(), shared=True)
    assert ev_shared.structure.num_blocks == 6 and sorted(ev_shared.structure.bsize) == [3, 6, 6, 6, 6, 6]


def test_conjugate_gradients_solves_spd_system():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30))
    a = a @ a.T + 30 * np.eye(30)
    b = rng.normal(size=30)
    x, iterations, ok = conjugate_gradients(a.__matmul__, lambda r: r / np.diag(a), b, 1e-12, 200)
    assert ok and iterations <= 30
    np.testing.assert_allclose(a @ x, b, atol=1e-9)
    x0, it0, ok0 = conjugate_gradients(a.__matmul__, lambda r: r, np.zeros(30), 1e-6, 10)
    assert ok0 and it0 == 0 and np.all(x0 == 0)


def test_dense_solver_reports_indefinite_system():
    ev, lz = setup(BundleConfig())
    system = assemble(ev.structure, lz.lin.jc, lz.lin.jp, lz.lin.r, lz.damping_cameras, lz.damping_points)
    system.data[ev.structure.diag_index[0]] = -1e6
    assert not LINEAR_SOLVERS["dense_schur"](ev.structure, 1).solve(system, 0.0).ok


def test_auto_choice_by_size():
    assert choose_linear_solver(441) == "dense_schur"
    assert choose_linear_solver(9000) == "sparse_schur"
