"""Tests for raybundle.registration.umeyama: the closed form against scipy, and the RANSAC similarity.

Scenes: 200 points ~N(0, 1) per axis, a random rotation, translation ~N(0, 3²), scale 0.7 (Sim(3)) or 1 (SE(3)),
noise σ = 0.01 on dst, and for the robust tests 30 % of dst replaced by uniform points in a box four times the
scene. Measured over seeds 0–19 (Umeyama without outliers / RANSAC with them): rotation error ≤ 0.11° / 0.17°,
relative scale error ≤ 1.8e-3 / 2.2e-3, translation error ≤ 2.6e-3 / 3.2e-3, no outlier accepted and no inlier
lost at the 0.05 threshold. The asserted bands are about twice those.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Sim3
from raybundle.geometry.rotation import angle_between
from raybundle.registration.umeyama import (
    SimilarityEstimator,
    SimilarityOptions,
    SimilarityResult,
    estimate_similarity,
    umeyama,
)
from raybundle.robust.ransac import ESTIMATORS


def _scene(seed: int, scale: float, n: int = 200, noise: float = 0.0, outliers: float = 0.0):
    rng = np.random.default_rng(seed)
    gt = Sim3(scale, Rotation.random(random_state=seed).as_matrix(), rng.normal(scale=3.0, size=3))
    src = rng.normal(size=(n, 3))
    dst = gt.apply(src) + rng.normal(scale=noise, size=(n, 3))
    bad = rng.random(n) < outliers
    dst[bad] = rng.uniform(-4, 4, size=(int(bad.sum()), 3)) * scale + gt.translation
    return gt, src, dst, ~bad


def test_exact_similarity_is_recovered():
    gt, src, dst, _ = _scene(0, 0.7)
    T = umeyama(src, dst)
    assert isinstance(T, Sim3)
    assert T.rotation.shape == (3, 3) and T.translation.shape == (3,)
    assert abs(T.scale - 0.7) < 1e-12
    assert np.allclose(T.rotation, gt.rotation, atol=1e-12)
    assert np.allclose(T.translation, gt.translation, atol=1e-11)
    assert np.allclose(T.apply(src), dst, atol=1e-11)


def test_rigid_matches_scipy_align_vectors():
    _, src, dst, _ = _scene(1, 1.0, noise=0.05)
    T = umeyama(src, dst, with_scale=False)
    assert T.scale == 1.0
    # Independent check: scipy's Kabsch on the centred sets gives the rotation of the least-squares rigid fit.
    rot, _ = Rotation.align_vectors(dst - dst.mean(axis=0), src - src.mean(axis=0))
    assert math.degrees(angle_between(T.rotation, rot.as_matrix())) < 1e-9
    assert np.allclose(T.translation, dst.mean(axis=0) - T.rotation @ src.mean(axis=0), atol=1e-12)


def test_scale_is_the_least_squares_one():
    """With the optimal R and t fixed, the optimal scale minimises the residual: perturbing it costs more."""
    _, src, dst, _ = _scene(2, 2.5, noise=0.1)
    T = umeyama(src, dst)

    def cost(s):
        return np.sum((dst - Sim3(s, T.rotation, dst.mean(0) - s * T.rotation @ src.mean(0)).apply(src)) ** 2)

    assert cost(T.scale) < min(cost(T.scale * 1.001), cost(T.scale / 1.001))


@pytest.mark.parametrize("seed", range(5))
def test_noisy_bands(seed):
    gt, src, dst, _ = _scene(seed, 0.7, noise=0.01)
    T = umeyama(src, dst)
    assert math.degrees(angle_between(T.rotation, gt.rotation)) < 0.25
    assert abs(T.scale / gt.scale - 1) < 4e-3
    assert np.linalg.norm(T.translation - gt.translation) < 6e-3


def test_reflection_is_not_returned():
    """A mirrored destination is fitted by a proper rotation (det +1), not by the reflection."""
    _, src, _, _ = _scene(3, 1.0)
    T = umeyama(src, src * [1, 1, -1])
    assert np.linalg.det(T.rotation) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "src",
    [
        np.zeros((0, 3)),
        np.eye(3)[:2],
        np.outer(np.arange(10.0), [1.0, 2.0, 3.0]),  # collinear
        np.ones((5, 3)),  # coincident
    ],
)
def test_degenerate_configurations_raise(src):
    with pytest.raises(DegenerateConfigurationError):
        umeyama(src, src + 1.0)


def test_collinear_destination_raises():
    src = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(DegenerateConfigurationError):
        umeyama(src, np.outer(src[:, 0], [1.0, 0.0, 0.0]))


def test_bad_input():
    src = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ValueError, match="dst must have shape"):
        umeyama(src, src[:9])
    with pytest.raises(ValueError, match="src must have shape"):
        umeyama(src[:, :2], src)
    bad = src.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        umeyama(bad, src)


# ---------------------------------------------------------------------------------------------------------------
# RANSAC
# ---------------------------------------------------------------------------------------------------------------


def test_estimator_is_registered():
    assert ESTIMATORS["similarity"] is SimilarityEstimator
    _, src, dst, _ = _scene(0, 0.7)
    est = SimilarityEstimator(src, dst)
    assert est.min_sample_size == 3
    (model,) = est.estimate(np.arange(3))
    assert est.residuals(model).shape == (200,)
    assert est.residuals(model).max() < 1e-20
    assert est.estimate(np.array([0, 0, 0])) == []  # coincident sample: no model


@pytest.mark.parametrize("with_scale", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_ransac_with_30_percent_outliers(seed, with_scale):
    scale = 0.7 if with_scale else 1.0
    gt, src, dst, inliers = _scene(seed, scale, noise=0.01, outliers=0.3)
    res = estimate_similarity(src, dst, SimilarityOptions(max_error=0.05, with_scale=with_scale, seed=seed))
    assert isinstance(res, SimilarityResult) and res.success, res.message
    assert res.inlier_mask.shape == (200,)
    T = res.transform
    assert math.degrees(angle_between(T.rotation, gt.rotation)) < 0.35
    assert abs(T.scale / scale - 1) < 5e-3 and (with_scale or T.scale == 1.0)
    assert np.linalg.norm(T.translation - gt.translation) < 7e-3
    # The 0.05 threshold is 2.9σ in 3D: almost every true inlier and (by chance) no outlier.
    assert np.count_nonzero(res.inlier_mask & ~inliers) <= 1
    assert np.count_nonzero(res.inlier_mask & inliers) >= 0.95 * inliers.sum()
    assert 0.01 < res.rmse < 0.03  # ≈ σ·√3
    assert res.num_inliers == res.inlier_mask.sum() and res.iterations >= 10
    # Plain Umeyama on the same data is pulled off by the outliers, so the robust variant matters here.
    assert math.degrees(angle_between(umeyama(src, dst, with_scale).rotation, gt.rotation)) > 1.0


def test_ransac_is_reproducible():
    _, src, dst, _ = _scene(4, 0.7, noise=0.01, outliers=0.3)
    a = estimate_similarity(src, dst, SimilarityOptions(max_error=0.05, seed=7))
    b = estimate_similarity(src, dst, SimilarityOptions(max_error=0.05, seed=7))
    assert np.array_equal(a.transform.matrix(), b.transform.matrix())
    assert np.array_equal(a.inlier_mask, b.inlier_mask)


def test_ransac_too_few_points_fails_softly():
    res = estimate_similarity(np.eye(3)[:2], np.eye(3)[:2], SimilarityOptions(max_error=0.1))
    assert not res.success and res.transform is None and math.isnan(res.rmse)
    assert "at least 3" in res.message


def test_ransac_min_inliers():
    _, src, dst, _ = _scene(5, 0.7, n=20, noise=0.01, outliers=0.3)
    res = estimate_similarity(src, dst, SimilarityOptions(max_error=0.05, min_inliers=19))
    assert not res.success and "min_inliers" in res.message


@pytest.mark.parametrize(
    "options, match",
    [
        (SimilarityOptions(max_error=0.0), "max_error"),
        (SimilarityOptions(max_error=1.0, min_inliers=2), "min_inliers"),
        (SimilarityOptions(max_error=1.0, with_scale="yes"), "with_scale"),
        (SimilarityOptions(max_error=1.0, confidence=1.0), "confidence"),
    ],
)
def test_bad_options(options, match):
    with pytest.raises(ValueError, match=match):
        options.check()


def test_ransac_bad_input():
    src = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ValueError, match="same length"):
        estimate_similarity(src, src[:8], SimilarityOptions(max_error=0.1))
    with pytest.raises(ValueError, match="non-finite"):
        estimate_similarity(np.where(src == src[3, 1], np.inf, src), src, SimilarityOptions(max_error=0.1))
    with pytest.raises(TypeError):
        estimate_similarity(src, src, {"max_error": 0.1})
