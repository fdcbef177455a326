"""Tests for the block path of raybundle.robust.ransac (``BatchEstimator``) and its helpers in robust._batch.

The estimator fits 2D lines n·x + c = 0 (‖n‖ = 1) with a vectorised 2-point solver over whole blocks of samples,
on seeded points with Gaussian noise σ = 0.5 around a known line and uniform outliers kept at least 4 from it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from raybundle.robust._batch import (
    BLOCK_SIZE,
    FIRST_BLOCK_SIZE,
    best_of_block,
    draw_samples,
    is_batch_estimator,
    next_block_size,
)
from raybundle.robust.ransac import RansacOptions, ransac

THETA, OFFSET, SIGMA = 0.3, -2.0, 0.5
NORMAL = np.array([math.cos(THETA), math.sin(THETA)])
THRESHOLD = 3.0 * SIGMA


def make_line_data(outlier_ratio: float, seed: int = 0, num: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Points (num, 2) around the line NORMAL·x + OFFSET = 0 and the true inlier mask (num,)."""
    rng = np.random.default_rng(seed)
    num_out = round(num * outlier_ratio)
    num_in = num - num_out
    direction = np.array([-NORMAL[1], NORMAL[0]])
    inliers = (-OFFSET * NORMAL + rng.uniform(-50.0, 50.0, num_in)[:, None] * direction
               + rng.normal(0.0, SIGMA, (num_in, 2)))
    cand = rng.uniform(-60.0, 60.0, (20 * num_out + 1, 2))
    outliers = cand[np.abs(cand @ NORMAL + OFFSET) > 4.0][:num_out]
    order = rng.permutation(num)
    return np.vstack([inliers, outliers])[order], (np.arange(num) < num_in)[order]


def _line_through(p: np.ndarray) -> np.ndarray | None:
    centroid = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - centroid)
    if sv[0] < 1e-9:
        return None
    return np.array([vt[-1, 0], vt[-1, 1], -vt[-1] @ centroid])


class BatchLineEstimator:
    """Lines (3,); ``estimate`` for LO's non-minimal fits, ``estimate_batch`` / ``residuals_batch`` for blocks."""

    min_sample_size = 2

    def __init__(self, points: np.ndarray) -> None:
        self.points = points
        self.blocks: list[np.ndarray] = []
        self.single_minimal_calls = 0

    def estimate(self, data_indices: np.ndarray) -> list[np.ndarray]:
        if len(data_indices) == self.min_sample_size:
            self.single_minimal_calls += 1
        line = _line_through(self.points[data_indices])
        return [] if line is None else [line]

    def residuals(self, model: np.ndarray) -> np.ndarray:
        return (self.points @ model[:2] + model[2]) ** 2

    def estimate_batch(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.blocks.append(samples.copy())
        a, b = self.points[samples[:, 0]], self.points[samples[:, 1]]
        d = b - a
        length = np.linalg.norm(d, axis=1)
        ok = length > 1e-9  # coincident points: degenerate, no model
        n = np.column_stack([-d[ok, 1], d[ok, 0]]) / length[ok, None]
        return np.column_stack([n, -np.einsum("ij,ij->i", n, a[ok])]), np.flatnonzero(ok)

    def residuals_batch(self, models: np.ndarray) -> np.ndarray:
        return (models[:, :2] @ self.points.T + models[:, 2:]) ** 2


def line_errors(model: np.ndarray) -> tuple[float, float]:
    """Angle (rad) between the model's normal and the true one, and the offset error, up to the sign of (n, c)."""
    n, c = model[:2] / np.linalg.norm(model[:2]), model[2] / np.linalg.norm(model[:2])
    if n @ NORMAL < 0:
        n, c = -n, -c
    return math.atan2(abs(n[0] * NORMAL[1] - n[1] * NORMAL[0]), float(n @ NORMAL)), abs(c - OFFSET)


def fit(outlier_ratio: float, seed=0, data_seed: int = 0, **options):
    points, truth = make_line_data(outlier_ratio, data_seed)
    estimator = BatchLineEstimator(points)
    result = ransac(estimator, len(points), RansacOptions(max_error=THRESHOLD, seed=seed, **options))
    return result, truth, estimator


@pytest.mark.parametrize("outlier_ratio", [0.0, 0.5, 0.7])
def test_batch_path_recovers_line_and_inliers(outlier_ratio):
    result, truth, est = fit(outlier_ratio)
    assert result.success
    angle, offset = line_errors(result.model)
    assert angle < 0.01 and offset < 0.2
    assert np.count_nonzero(result.inlier_mask & ~truth) == 0  # outliers lie > 4 from the line, t = 1.5
    assert np.count_nonzero(result.inlier_mask & truth) >= 0.95 * truth.sum()  # 3σ keeps 99.7 %
    assert est.blocks and est.single_minimal_calls == 0  # minimal samples went through estimate_batch only


def test_iterations_count_the_samples_drawn():
    result, _, est = fit(0.5, min_iterations=600, max_iterations=600)
    assert result.iterations == 600
    # Blocks double up to BLOCK_SIZE (256), each at most the samples drawn before it, the last one what is left.
    assert [len(b) for b in est.blocks] == [8, 8, 16, 32, 64, 128, BLOCK_SIZE, 600 - 512]
    result, _, est = fit(0.7)
    assert result.iterations == sum(len(b) for b in est.blocks)
    assert all(len(b) <= BLOCK_SIZE for b in est.blocks)
    assert result.iterations < 1000  # adaptive: about 75 samples needed for w = 0.3, s = 2, p = 0.999


def test_adaptive_count_stops_after_the_first_block_on_clean_data():
    result, _, est = fit(0.0)
    # The first block of 8 finds the line; min_iterations = 10 asks for two more samples, and nothing else.
    assert [len(b) for b in est.blocks] == [8, 2] and result.iterations == 10


def test_same_seed_same_result_and_different_seed_different_samples():
    r1, _, e1 = fit(0.5, seed=7)
    r2, _, e2 = fit(0.5, seed=7)
    np.testing.assert_array_equal(r1.model, r2.model)
    np.testing.assert_array_equal(r1.inlier_mask, r2.inlier_mask)
    assert r1.iterations == r2.iterations
    for a, b in zip(e1.blocks, e2.blocks, strict=True):
        np.testing.assert_array_equal(a, b)
    _, _, e3 = fit(0.5, seed=8)
    assert not np.array_equal(e1.blocks[0], e3.blocks[0])
    g1, g2 = np.random.default_rng(3), np.random.default_rng(3)
    np.testing.assert_array_equal(fit(0.5, seed=g1)[0].model, fit(0.5, seed=g2)[0].model)


def test_batch_path_as_good_as_the_single_sample_path():
    """The same data through the per-sample path (batch methods hidden) give the same inliers, within a few."""
    points, truth = make_line_data(0.5, 2)

    class SingleOnly:
        min_sample_size = 2
        estimate = BatchLineEstimator.estimate
        residuals = BatchLineEstimator.residuals

        def __init__(self):
            self.points, self.single_minimal_calls = points, 0

    options = RansacOptions(max_error=THRESHOLD)
    batch = ransac(BatchLineEstimator(points), len(points), options)
    single_est = SingleOnly()
    single = ransac(single_est, len(points), options)
    assert single_est.single_minimal_calls == single.iterations  # the per-sample path, one estimate per sample
    assert abs(batch.num_inliers - single.num_inliers) <= 3
    assert line_errors(batch.model)[0] < 0.01
    assert np.count_nonzero(batch.inlier_mask & truth) >= 0.95 * truth.sum()


def test_only_both_methods_select_the_batch_path():
    points, _ = make_line_data(0.3)

    class OnlyEstimateBatch(BatchLineEstimator):
        residuals_batch = None

    est = OnlyEstimateBatch(points)
    assert not is_batch_estimator(est) and is_batch_estimator(BatchLineEstimator(points))
    result = ransac(est, len(points), RansacOptions(max_error=THRESHOLD))
    assert result.success and est.blocks == [] and est.single_minimal_calls == result.iterations


def test_degenerate_samples_contribute_no_model():
    """A block whose samples all repeat one point gives no model; all-degenerate data fail cleanly."""
    points = np.tile([[1.0, 2.0]], (50, 1))
    est = BatchLineEstimator(points)
    result = ransac(est, len(points), RansacOptions(max_error=1.0, max_iterations=40))
    assert not result.success and result.model is None and result.iterations == 40
    assert "degenerate" in result.message


def test_nan_residuals_count_as_outliers():
    points, _ = make_line_data(0.0)

    class NanBatch(BatchLineEstimator):
        def residuals_batch(self, models):
            sq = super().residuals_batch(models)
            sq[:, :10] = np.nan
            return sq

    # No LO and no final refit, so the winner's mask is the one scored by residuals_batch.
    options = RansacOptions(max_error=THRESHOLD, local_optimization=False, lo_refit=False)
    result = ransac(NanBatch(points), len(points), options)
    assert not result.inlier_mask[:10].any()
    assert result.num_inliers >= 0.95 * (len(points) - 10)


def test_best_of_block_rejects_inconsistent_shapes():
    points, _ = make_line_data(0.0)
    samples = draw_samples(np.random.default_rng(0), len(points), 2, 4)

    class BadResiduals(BatchLineEstimator):
        def residuals_batch(self, models):
            return super().residuals_batch(models)[:, :-1]

    class BadOwner(BatchLineEstimator):
        def estimate_batch(self, samples):
            models, owner = super().estimate_batch(samples)
            return models, owner + len(samples)

    with pytest.raises(ValueError, match="residuals_batch"):
        best_of_block(BadResiduals(points), samples, len(points), 1.0)
    with pytest.raises(ValueError, match="owners"):
        best_of_block(BadOwner(points), samples, len(points), 1.0)
    model, score, sq = best_of_block(BatchLineEstimator(points), samples, len(points), 1.0)
    assert model.shape == (3,) and sq.shape == (len(points),) and score == pytest.approx(np.minimum(sq, 1.0).sum())


@pytest.mark.parametrize("num_data, size", [(5, 2), (7, 7), (64, 4), (65, 4), (1000, 7)])
def test_draw_samples_distinct_in_range_and_uniform(num_data, size):
    count = 4000
    samples = draw_samples(np.random.default_rng(0), num_data, size, count)
    assert samples.shape == (count, size) and samples.dtype == np.intp
    assert samples.min() >= 0 and samples.max() < num_data
    assert np.all(np.diff(np.sort(samples, axis=1), axis=1) > 0)  # distinct within each sample
    freq = np.bincount(samples.ravel(), minlength=num_data) / count  # each index: size / num_data on average
    expected = size / num_data
    sd = math.sqrt(expected * (1 - expected) / count) if expected < 1 else 0.0
    assert np.all(np.abs(freq - expected) <= 5 * sd + 1e-12)
    np.testing.assert_array_equal(samples, draw_samples(np.random.default_rng(0), num_data, size, count))


def test_blocks_shrink_for_large_data_so_that_their_residuals_stay_bounded():
    assert next_block_size(10_000, 50_000, 300) == BLOCK_SIZE
    assert next_block_size(10_000, 50_000, 20_000) == 26  # 2^19 residuals a block / 20,000 data
    assert next_block_size(10_000, 50_000, 10**7) == FIRST_BLOCK_SIZE  # never below the first block
    assert next_block_size(0, 50_000, 10**7) == FIRST_BLOCK_SIZE
    assert next_block_size(95, 100, 300) == 5  # never past the samples needed

