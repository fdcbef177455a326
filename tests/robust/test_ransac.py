"""Tests for raybundle.robust.ransac: RansacOptions, ransac, required_iterations and the estimator registry.

The estimator under test fits 2D lines n·x + c = 0 (‖n‖ = 1): a 2-point minimal solver and a total-least-squares
non-minimal one, on seeded points with Gaussian noise σ = 0.5 and uniform outliers kept at least 4 from the line.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from raybundle.robust.ransac import (
    ESTIMATORS,
    RansacOptions,
    RansacResult,
    ransac,
    register_estimator,
    required_iterations,
)

THETA = 0.3
NORMAL = np.array([math.cos(THETA), math.sin(THETA)])
OFFSET = -2.0
SIGMA = 0.5
THRESHOLD = 3.0 * SIGMA
NUM_POINTS = 300
OUTLIER_RATIOS = [0.0, 0.3, 0.5, 0.7]


def make_line_data(outlier_ratio: float, seed: int = 0, num: int = NUM_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Points (num, 2) around the line NORMAL·x + OFFSET = 0 and the true inlier mask (num,)."""
    rng = np.random.default_rng(seed)
    num_out = round(num * outlier_ratio)
    num_in = num - num_out
    direction = np.array([-NORMAL[1], NORMAL[0]])
    t = rng.uniform(-50.0, 50.0, num_in)
    inliers = -OFFSET * NORMAL + t[:, None] * direction + rng.normal(0.0, SIGMA, (num_in, 2))
    outliers = np.zeros((0, 2))
    while len(outliers) < num_out:
        cand = rng.uniform(-60.0, 60.0, (2 * num_out, 2))
        outliers = np.vstack([outliers, cand[np.abs(cand @ NORMAL + OFFSET) > 4.0]])
    points = np.vstack([inliers, outliers[:num_out]])
    mask = np.arange(num) < num_in
    order = rng.permutation(num)
    return points[order], mask[order]


class LineEstimator:
    """Lines (3,) = (n_x, n_y, c) with ‖n‖ = 1; the residual is the squared point-to-line distance."""

    min_sample_size = 2

    def __init__(self, points: np.ndarray) -> None:
        self.points = points
        self.estimate_calls = 0
        self.samples: list[np.ndarray] = []

    def estimate(self, data_indices: np.ndarray) -> list[np.ndarray]:
        self.estimate_calls += 1
        if data_indices.size == self.min_sample_size:
            self.samples.append(np.array(data_indices))
        p = self.points[data_indices]
        centroid = p.mean(axis=0)
        _, sv, vt = np.linalg.svd(p - centroid)
        if sv[0] < 1e-9:  # coincident points: degenerate
            return []
        normal = vt[-1]
        return [np.array([normal[0], normal[1], -normal @ centroid])]

    def residuals(self, model: np.ndarray) -> np.ndarray:
        return (self.points @ model[:2] + model[2]) ** 2


class RefiningLineEstimator(LineEstimator):
    """Adds ``refine``: a total-least-squares refit on the given inliers, counting its calls."""

    def __init__(self, points: np.ndarray) -> None:
        super().__init__(points)
        self.refine_calls = 0

    def refine(self, model: np.ndarray, inlier_indices: np.ndarray) -> np.ndarray | None:
        self.refine_calls += 1
        models = self.estimate(inlier_indices)
        return models[0] if models else None


def line_errors(model: np.ndarray) -> tuple[float, float]:
    """Angle (rad) between the model's normal and the true one, and the offset error, up to the sign of (n, c)."""
    n, c = model[:2] / np.linalg.norm(model[:2]), model[2] / np.linalg.norm(model[:2])
    if n @ NORMAL < 0:
        n, c = -n, -c
    angle = math.atan2(abs(n[0] * NORMAL[1] - n[1] * NORMAL[0]), float(n @ NORMAL))
    return angle, abs(c - OFFSET)


def fit(outlier_ratio: float, data_seed: int = 0, estimator_cls=RefiningLineEstimator, **options):
    points, truth = make_line_data(outlier_ratio, data_seed)
    estimator = estimator_cls(points)
    result = ransac(estimator, len(points), RansacOptions(max_error=THRESHOLD, **options))
    return result, truth, estimator


# --- correctness -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("outlier_ratio", OUTLIER_RATIOS)
def test_recovers_line_and_inliers(outlier_ratio):
    result, truth, estimator = fit(outlier_ratio)
    assert isinstance(result, RansacResult)
    assert result.success, result.message
    angle, offset = line_errors(result.model)
    assert angle < 0.01
    assert offset < 0.3
    mask = result.inlier_mask
    assert mask.shape == (NUM_POINTS,) and mask.dtype == bool
    tp = np.count_nonzero(mask & truth)
    assert tp / np.count_nonzero(mask) > 0.95  # precision
    assert tp / np.count_nonzero(truth) > 0.95  # recall
    assert result.num_inliers == np.count_nonzero(mask)
    assert result.inlier_ratio == pytest.approx(result.num_inliers / NUM_POINTS)
    sq = estimator.residuals(result.model)
    np.testing.assert_array_equal(mask, sq <= THRESHOLD**2)
    assert result.score == pytest.approx(np.minimum(sq, THRESHOLD**2).sum(), rel=1e-12)
    assert estimator.refine_calls > 0
    assert 10 <= result.iterations <= 10000


def test_estimator_without_refine():
    result, _, _ = fit(0.5, estimator_cls=LineEstimator)
    assert result.success
    angle, offset = line_errors(result.model)
    assert angle < 0.01 and offset < 0.3


def test_iterations_shrink_as_inlier_ratio_grows():
    iterations = [fit(ratio)[0].iterations for ratio in sorted(OUTLIER_RATIOS, reverse=True)]
    assert all(a >= b for a, b in itertools.pairwise(iterations)), iterations
    assert iterations[0] > iterations[-1]
    # 70 % outliers, s = 2, p = 0.999: N = log(0.001) / log(1 − 0.3²) ≈ 73.
    assert 40 <= iterations[0] <= 150
    assert iterations[-1] == 10  # no outliers: the adaptive count falls below min_iterations


def test_max_iterations_caps_the_samples():
    result, _, _ = fit(0.7, min_iterations=3, max_iterations=5)
    assert result.iterations == 5
    assert "max_iterations" in result.message


def test_local_optimization_never_worse_than_plain():
    # Both runs draw the same minimal samples (LO has its own random stream) and end with re-fits on all inliers, so
    # both stop at a fixed point of "fit the inliers, re-select the inliers". Those fixed points may differ by one
    # point at the threshold, in either direction (seen: at most 4e-4 of the score), hence the small tolerance.
    for outlier_ratio in OUTLIER_RATIOS:
        for seed in range(5):
            lo, _, _ = fit(outlier_ratio, data_seed=seed, seed=seed, local_optimization=True)
            plain, _, _ = fit(outlier_ratio, data_seed=seed, seed=seed, local_optimization=False)
            assert lo.score <= plain.score * (1.0 + 1e-3), (outlier_ratio, seed, lo.score, plain.score)
            assert lo.iterations <= plain.iterations + 2, (outlier_ratio, seed)


def test_local_optimization_helps_with_few_samples():
    # Starved of samples (3 at 50 % outliers, so about half the runs see an all-inlier sample), LO's re-fits climb
    # from rough hypotheses to the line more often, and its total MSAC cost over the seeds is lower.
    found = {True: 0, False: 0}
    total = {True: 0.0, False: 0.0}
    for seed in range(40):
        for lo in (True, False):
            result, _, _ = fit(
                0.5, data_seed=seed, seed=seed, min_iterations=3, max_iterations=3, local_optimization=lo
            )
            angle, offset = line_errors(result.model)
            found[lo] += angle < 0.01 and offset < 0.3
            total[lo] += result.score
    assert found[True] > found[False], found
    assert total[True] < total[False], total


def test_lo_without_refit_only_refines():
    """lo_refit=False: every estimate() call is a minimal sample; LO refines each new best and nothing else."""
    result, truth, est = fit(0.5, lo_refit=False)
    assert result.success
    assert est.estimate_calls == len(est.samples) + est.refine_calls  # refine() re-fits via estimate() here
    assert est.refine_calls >= 1
    plain, _, est_plain = fit(0.5, lo_refit=False, local_optimization=False)
    assert plain.success
    assert est_plain.refine_calls == 1  # without LO the winner alone is refined
    angle, offset = line_errors(result.model)
    assert angle < 0.01 and offset < 0.1
    assert np.mean(result.inlier_mask[truth]) > 0.95


def test_picks_best_of_several_models_per_sample():
    points, _ = make_line_data(0.3)

    class TwoModels(LineEstimator):
        def estimate(self, data_indices):
            models = super().estimate(data_indices)
            return [np.array([1.0, 0.0, 1e3]), *models]  # a line far from every point first

    result = ransac(TwoModels(points), len(points), RansacOptions(max_error=THRESHOLD))
    assert result.success
    assert line_errors(result.model)[0] < 0.01


def test_degenerate_samples_are_skipped():
    points, _ = make_line_data(0.5)

    class Flaky(LineEstimator):
        def estimate(self, data_indices):
            models = super().estimate(data_indices)
            return [] if self.estimate_calls % 2 else models

    result = ransac(Flaky(points), len(points), RansacOptions(max_error=THRESHOLD))
    assert result.success
    assert line_errors(result.model)[0] < 0.01


def test_nan_residuals_count_as_outliers():
    points, truth = make_line_data(0.3)

    class NanOutliers(LineEstimator):
        def residuals(self, model):
            sq = super().residuals(model)
            sq[~truth] = np.nan
            return sq

    result = ransac(NanOutliers(points), len(points), RansacOptions(max_error=THRESHOLD))
    assert result.success and np.isfinite(result.score)
    assert not np.any(result.inlier_mask & ~truth)


def test_required_iterations_matches_hartley_zisserman_table():
    # Hartley & Zisserman, 2nd ed., Table 4.3 (p = 0.99, 50 % outliers).
    assert required_iterations(0.5, 2, 0.99) == 17
    assert required_iterations(0.5, 4, 0.99) == 72
    assert required_iterations(0.5, 7, 0.99) == 588
    assert required_iterations(0.5, 8, 0.99) == 1177
    assert required_iterations(1.0, 4, 0.99, min_iterations=10) == 10
    assert required_iterations(0.0, 4, 0.99, max_iterations=500) == 500
    assert required_iterations(1e-6, 8, 0.999, max_iterations=10000) == 10000
    with pytest.raises(ValueError, match="inlier_ratio"):
        required_iterations(1.5, 2, 0.99)
    with pytest.raises(ValueError, match="sample_size"):
        required_iterations(0.5, 0, 0.99)
    with pytest.raises(ValueError, match="confidence"):
        required_iterations(0.5, 2, 1.0)


# --- reproducibility -------------------------------------------------------------------------------------------


def test_same_seed_gives_identical_results():
    a, _, est_a = fit(0.5, seed=7)
    b, _, est_b = fit(0.5, seed=7)
    np.testing.assert_array_equal(a.model, b.model)
    np.testing.assert_array_equal(a.inlier_mask, b.inlier_mask)
    assert (a.score, a.iterations, a.message) == (b.score, b.iterations, b.message)
    assert len(est_a.samples) == len(est_b.samples)
    for sa, sb in zip(est_a.samples, est_b.samples, strict=True):
        np.testing.assert_array_equal(sa, sb)


def test_different_seeds_draw_different_samples():
    firsts = []
    for seed in range(4):
        _, _, estimator = fit(0.5, seed=seed)
        firsts.append(np.concatenate(estimator.samples[:5]))
    assert any(not np.array_equal(firsts[0], other) for other in firsts[1:])


def test_generator_seed_reproduces():
    a, _, _ = fit(0.5, seed=np.random.default_rng(3))
    b, _, _ = fit(0.5, seed=np.random.default_rng(3))
    np.testing.assert_array_equal(a.model, b.model)
    assert a.iterations == b.iterations


def test_seed_none_runs():
    result, _, _ = fit(0.3, seed=None)
    assert result.success


# --- failures and bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize("num", [0, 1])
def test_too_few_points(num):
    points, _ = make_line_data(0.0, num=max(num, 1))
    result = ransac(LineEstimator(points[:num]), num, RansacOptions(max_error=THRESHOLD))
    assert not result.success
    assert result.model is None
    assert "need at least 2" in result.message
    assert result.inlier_mask.shape == (num,) and not result.inlier_mask.any()
    assert result.num_inliers == 0 and result.iterations == 0 and result.score == math.inf


def test_estimator_without_models_fails_cleanly():
    points, _ = make_line_data(0.0)

    class Never(LineEstimator):
        def estimate(self, data_indices):
            super().estimate(data_indices)
            return []

    estimator = Never(points)
    result = ransac(estimator, len(points), RansacOptions(max_error=THRESHOLD, max_iterations=50))
    assert not result.success
    assert result.model is None
    assert "no model" in result.message
    assert result.iterations == 50 and estimator.estimate_calls == 50
    assert result.inlier_mask.shape == (len(points),) and not result.inlier_mask.any()


def test_model_with_too_few_inliers_is_not_a_success():
    points, _ = make_line_data(0.0, num=20)

    class FarLine(LineEstimator):
        def estimate(self, data_indices):
            super().estimate(data_indices)
            return [np.array([1.0, 0.0, 1e3])]

    result = ransac(FarLine(points), len(points), RansacOptions(max_error=THRESHOLD, max_iterations=50))
    assert not result.success
    assert result.iterations == 50  # a model without inliers never lowers the adaptive count
    assert result.num_inliers == 0
    assert "fewer than min_sample_size" in result.message


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_error", 0.0),
        ("max_error", -1.0),
        ("max_error", math.inf),
        ("max_error", math.nan),
        ("max_error", "1"),
        ("confidence", 0.0),
        ("confidence", 1.0),
        ("confidence", math.nan),
        ("min_iterations", -1),
        ("min_iterations", 2.5),
        ("max_iterations", 0),
        ("max_iterations", True),
        ("min_iterations", 20000),  # above max_iterations
        ("lo_iterations", -1),
        ("local_optimization", 1),
        ("lo_refit", "no"),
        ("seed", -1),
        ("seed", 1.5),
    ],
)
def test_bad_options_raise(field, value):
    options = RansacOptions(**{"max_error": 1.0, field: value})
    with pytest.raises(ValueError, match=field):
        options.check()
    points, _ = make_line_data(0.0, num=10)
    with pytest.raises(ValueError):
        ransac(LineEstimator(points), len(points), options)


def test_default_options_check():
    options = RansacOptions(max_error=2.0)
    options.check()
    assert (options.confidence, options.min_iterations, options.max_iterations) == (0.999, 10, 10000)
    assert options.local_optimization and options.lo_iterations == 10 and options.seed == 0


def test_bad_arguments_raise():
    points, _ = make_line_data(0.0, num=10)
    options = RansacOptions(max_error=THRESHOLD)
    with pytest.raises(ValueError, match="num_data"):
        ransac(LineEstimator(points), -1, options)
    with pytest.raises(ValueError, match="num_data"):
        ransac(LineEstimator(points), 10.0, options)
    with pytest.raises(TypeError, match="RansacOptions"):
        ransac(LineEstimator(points), 10, {"max_error": 1.0})

    class NoResiduals:
        min_sample_size = 2

        def estimate(self, data_indices):
            return []

    with pytest.raises(TypeError, match="residuals"):
        ransac(NoResiduals(), 10, options)

    bad_size = LineEstimator(points)
    bad_size.min_sample_size = 0
    with pytest.raises(ValueError, match="min_sample_size"):
        ransac(bad_size, 10, options)

    class WrongShape(LineEstimator):
        def residuals(self, model):
            return super().residuals(model)[:-1]

    with pytest.raises(ValueError, match="shape"):
        ransac(WrongShape(points), 10, options)


def test_register_estimator():
    name = "test_line_2d"
    try:
        assert register_estimator(name)(LineEstimator) is LineEstimator
        assert ESTIMATORS[name] is LineEstimator
        register_estimator(name)(LineEstimator)  # registering the same factory again is harmless
        with pytest.raises(ValueError, match="already registered"):
            register_estimator(name)(RefiningLineEstimator)
    finally:
        ESTIMATORS.pop(name, None)


def test_min_inliers_bounds_the_samples_on_hopeless_data():
    rng = np.random.default_rng(5)
    points = rng.uniform(-50.0, 50.0, (40, 2))  # no line has 20 of these within the threshold
    plain = ransac(LineEstimator(points), 40, RansacOptions(max_error=0.01, max_iterations=5000))
    bounded = ransac(LineEstimator(points), 40, RansacOptions(max_error=0.01, max_iterations=5000, min_inliers=20))
    assert plain.iterations > 40 * required_iterations(0.5, 2, 0.999)  # driven by its best, a 2-3 point "line"
    assert bounded.iterations == required_iterations(0.5, 2, 0.999)  # 25 samples catch a 50 % line
    assert bounded.num_inliers < 20
    # On data with a real line the bound changes nothing that matters.
    result, truth, _ = fit(0.3, min_inliers=20)
    assert result.success and np.mean(result.inlier_mask[truth]) > 0.95
