"""The shared solver suite: every linear solver × camera model × minimiser reaches the noise floor."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from raybundle import BundleConfig, SolverOptions, Termination, bundle_adjust
from raybundle.camera import CAMERA_MODELS
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.robust.loss import Loss
from raybundle.synthetic.bundle import make_problem

LINEAR_SOLVERS = ["dense_schur", "sparse_schur", "iterative_schur"]
SIGMA = 1.0


def expected_rms(num_residuals: int, num_parameters: int, gauge: int = 7) -> float:
    """RMS of the 2D reprojection error at the least-squares optimum under Gaussian noise σ per coordinate.

    E‖r*‖² = σ²·(m − p_eff), with p_eff the parameters the data determine (the 7 gauge directions excluded).
    """
    return SIGMA * np.sqrt(2.0 * (num_residuals - (num_parameters - gauge)) / num_residuals)


def cost_at(problem) -> float:
    return BundleEvaluator(problem, BundleConfig(), Loss()).residuals(
        BundleEvaluator(problem, BundleConfig(), Loss()).initial_state())[0]


@pytest.mark.parametrize("model", sorted(CAMERA_MODELS))
@pytest.mark.parametrize("linear_solver", LINEAR_SOLVERS)
def test_converges_to_noise_floor(model, linear_solver):
    scene = make_problem(num_cameras=12, num_points=500, camera_model=model, noise_px=SIGMA, seed=3)
    problem = scene.problem
    options = SolverOptions(linear_solver_type=linear_solver, max_num_iterations=100)
    summary = bundle_adjust(problem, options=options)
    assert summary.termination is Termination.CONVERGENCE, summary.message
    assert summary.linear_solver_type == linear_solver
    m = 2 * problem.num_observations
    floor = expected_rms(m, summary.num_parameters)
    assert summary.final_rms_px == pytest.approx(floor, rel=0.05)
    assert summary.initial_rms_px > 5 * floor
    # The ground truth is not the least-squares optimum, so a converged solve ends at or below its cost.
    assert summary.final_cost <= cost_at(scene.ground_truth) * (1 + 1e-6)


@pytest.mark.parametrize("linear_solver", LINEAR_SOLVERS)
def test_linear_solvers_agree(linear_solver):
    reference = make_problem(num_cameras=10, num_points=400, seed=5).problem
    problem = reference.copy()
    dense = bundle_adjust(reference, options=SolverOptions(linear_solver_type="dense_schur"))
    other = bundle_adjust(problem, options=SolverOptions(linear_solver_type=linear_solver))
    assert other.final_cost == pytest.approx(dense.final_cost, rel=1e-6)


def test_gauss_newton_line_search_reaches_noise_floor():
    scene = make_problem(num_cameras=12, num_points=500, seed=4)
    summary = bundle_adjust(scene.problem, options=SolverOptions(minimizer="gauss_newton_line_search"))
    assert summary.termination is Termination.CONVERGENCE, summary.message
    floor = expected_rms(2 * scene.problem.num_observations, summary.num_parameters)
    assert summary.final_rms_px == pytest.approx(floor, rel=0.05)


def test_self_calibration_with_shared_camera_recovers_focal_length():
    scene = make_problem(num_cameras=15, num_points=800, camera_model="SIMPLE_RADIAL", shared_intrinsics=True,
                         intrinsic_noise=0.03, seed=6)
    assert scene.problem.num_cameras == 1
    true_f = scene.ground_truth.cameras[0].params[0]
    start_f = scene.problem.cameras[0].params[0]
    summary = bundle_adjust(scene.problem, options=SolverOptions(max_num_iterations=100))
    assert summary.termination is Termination.CONVERGENCE, summary.message
    refined_f = scene.problem.cameras[0].params[0]
    assert abs(refined_f - true_f) < 0.2 * abs(start_f - true_f)
    assert abs(refined_f - true_f) / true_f < 0.01


def test_summary_records_and_timings():
    scene = make_problem(num_cameras=8, num_points=300, seed=7)
    summary = bundle_adjust(scene.problem)
    recs = summary.iterations
    assert recs[0].iteration == 0 and recs[0].cost == summary.initial_cost
    assert [r.iteration for r in recs] == list(range(len(recs)))
    accepted = [r.cost for r in recs if r.step_is_successful]
    assert all(b <= a for a, b in itertools.pairwise(accepted))
    assert recs[-1].cost == pytest.approx(summary.final_cost)
    elapsed = [r.elapsed_seconds for r in recs]
    assert elapsed == sorted(elapsed)
    t = summary.times
    parts = [t.evaluation, t.jacobian, t.schur, t.linear_solve, t.other]
    assert min(parts) >= 0 and sum(parts) == pytest.approx(summary.total_seconds, rel=0.05, abs=1e-3)
    report = summary.to_dict()
    assert report["termination"] == "CONVERGENCE" and report["num_iterations"] == summary.num_iterations
    assert "CONVERGENCE" in summary.brief_report()


def test_iteration_limit_and_zero_iterations():
    scene = make_problem(num_cameras=8, num_points=300, seed=8)
    problem = scene.problem.copy()
    capped = bundle_adjust(problem, options=SolverOptions(max_num_iterations=2))
    assert capped.termination is Termination.NO_CONVERGENCE
    assert capped.num_iterations == 2
    untouched = scene.problem.copy()
    zero = bundle_adjust(untouched, options=SolverOptions(max_num_iterations=0))
    assert zero.num_iterations == 0 and zero.final_cost == zero.initial_cost
    np.testing.assert_array_equal(untouched.points, scene.problem.points)


def test_callbacks_see_every_iteration():
    seen = []
    scene = make_problem(num_cameras=8, num_points=300, seed=9)
    summary = bundle_adjust(scene.problem, options=SolverOptions(callbacks=[seen.append]))
    assert [r.iteration for r in seen] == [r.iteration for r in summary.iterations]


def test_initial_point_on_camera_plane_fails_cleanly():
    scene = make_problem(num_cameras=6, num_points=200, seed=10)
    problem = scene.problem
    img = problem.observations.image[np.flatnonzero(problem.observations.point == 0)[0]]
    problem.cam_from_world[img, :3] = 0.0  # identity rotation, so the camera centre is exactly −t
    problem.points[0] = -problem.cam_from_world[img, 3:]
    before = problem.points.copy()
    summary = bundle_adjust(problem)
    assert summary.termination is Termination.FAILURE
    assert "not finite" in summary.message
    np.testing.assert_array_equal(problem.points, before)


def test_nan_in_problem_is_rejected():
    problem = make_problem(num_cameras=6, num_points=200, seed=10).problem
    problem.points[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"points has a non-finite value at index \(3, 1\)"):
        bundle_adjust(problem)


def test_bundle_adjust_leaves_numbas_thread_count_unchanged():
    import numba

    before = numba.get_num_threads()
    problem = make_problem(num_cameras=4, num_points=40, noise_px=SIGMA, seed=5).problem
    others = [n for n in range(1, numba.config.NUMBA_NUM_THREADS + 1) if n != before] or [before]
    for threads in (others[0], None):
        bundle_adjust(problem.copy(), options=SolverOptions(max_num_iterations=3, num_threads=threads))
        assert numba.get_num_threads() == before


@pytest.mark.parametrize(("cameras", "points", "track"), [(4, 20000, (2, 2)), (10, 2000, (3, 5)), (20, 600, (8, 12))])
def test_the_memory_estimate_errs_high_but_not_wildly(cameras, points, track):
    """The estimate that ``raybundle ba`` checks against the free memory, against the solver's traced peak."""
    import tracemalloc

    from raybundle.optim import estimate_memory_mb
    from raybundle.synthetic.bundle import make_problem

    problem = make_problem(num_cameras=cameras, num_points=points, min_track=track[0], max_track=track[1],
                           camera_model="BAL", seed=2).problem
    estimate = estimate_memory_mb(problem)
    tracemalloc.start()
    try:
        bundle_adjust(problem, options=SolverOptions(max_num_iterations=2))
        peak = tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()
    assert peak <= estimate <= 4 * peak + 8, (peak, estimate)


def test_a_pose_and_a_camera_that_no_observation_touches_stay_put():
    # A registered image whose points were all filtered away (seen in the mapper on CMU's hotel): its variable
    # pose, and its own camera, had no block in the reduced camera system (an IndexError in the Schur assembly).
    scene = make_problem(num_cameras=6, num_points=300, camera_model="SIMPLE_RADIAL", shared_intrinsics=False,
                         seed=3)
    problem = scene.problem
    obs = problem.observations
    keep = obs.image != 4
    obs.image, obs.point, obs.xy = obs.image[keep], obs.point[keep], obs.xy[keep]
    pose, params = problem.cam_from_world[4].copy(), problem.cameras[problem.image_camera[4]].params.copy()
    summary = bundle_adjust(problem, options=SolverOptions(max_num_iterations=30))
    assert summary.final_cost < summary.initial_cost
    np.testing.assert_array_equal(problem.cam_from_world[4], pose)
    np.testing.assert_array_equal(problem.cameras[problem.image_camera[4]].params, params)
