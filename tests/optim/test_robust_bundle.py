"""Robust losses in bundle adjustment: 10% gross outliers, and the inliers still reach the noise floor."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle import BundleConfig, Loss, SolverOptions, bundle_adjust
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.synthetic.bundle import make_problem


def inlier_rms(problem, inliers) -> float:
    ev = BundleEvaluator(problem, BundleConfig(), Loss())
    _, r = ev.residuals(ev.initial_state())
    return float(np.sqrt(np.mean(np.sum(r[inliers] ** 2, axis=1))))


@pytest.fixture(scope="module")
def scene_with_outliers():
    return make_problem(num_cameras=15, num_points=800, noise_px=1.0, outlier_fraction=0.1, seed=21)


def solve(problem, loss: str):
    return bundle_adjust(problem, options=SolverOptions(loss=Loss.parse(loss), max_num_iterations=100))


@pytest.mark.parametrize("loss", ["cauchy:2", "cauchy:1", "arctan:4"])
def test_redescending_loss_recovers_noise_level_on_inliers(scene_with_outliers, loss):
    scene = scene_with_outliers
    inliers = ~scene.outlier_mask
    assert 0.09 < scene.outlier_mask.mean() < 0.11
    truth = inlier_rms(scene.ground_truth, inliers)  # ≈ √2 px: the noise itself
    problem = scene.problem.copy()
    assert solve(problem, loss).converged
    assert inlier_rms(problem, inliers) < 1.05 * truth


def test_tukey_from_a_cauchy_start_reaches_noise_level(scene_with_outliers):
    """Tukey ignores residuals beyond its scale, so it needs a start inside the basin (as in IRLS practice)."""
    scene = scene_with_outliers
    inliers = ~scene.outlier_mask
    problem = scene.problem.copy()
    solve(problem, "cauchy:2")
    assert solve(problem, "tukey:5").converged
    assert inlier_rms(problem, inliers) < 1.05 * inlier_rms(scene.ground_truth, inliers)


@pytest.mark.parametrize("loss", ["huber:2", "soft_l1:2"])
def test_convex_robust_loss_bounds_the_outliers_pull(scene_with_outliers, loss):
    """Huber and soft-L1 keep a constant pull per outlier: far better than least squares, not the noise floor."""
    scene = scene_with_outliers
    inliers = ~scene.outlier_mask
    plain, robust = scene.problem.copy(), scene.problem.copy()
    solve(plain, "trivial")
    assert solve(robust, loss).converged
    assert inlier_rms(robust, inliers) < 0.5 * inlier_rms(plain, inliers)


def test_without_a_robust_loss_outliers_spoil_the_inliers(scene_with_outliers):
    scene = scene_with_outliers
    inliers = ~scene.outlier_mask
    truth = inlier_rms(scene.ground_truth, inliers)
    problem = scene.problem.copy()
    bundle_adjust(problem, options=SolverOptions(max_num_iterations=100))
    assert inlier_rms(problem, inliers) > 1.5 * truth
