"""Tests for the batch (many RANSAC samples or models per call) paths of the two-view estimators and their kernels.

Each batch path must give exactly what the single-sample path gives sample by sample: the same models in the same
order, owned by the right sample, none for a degenerate sample, and the same residuals. Data: a seeded two-view
scene (f = 800, 640×480, points at depth 4–10, camera 2 one unit aside, 0.5 px noise) with 30 % outliers, plus
rows made collinear or coincident on purpose.
"""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.geometry import _homography_kernels, _point_set_kernels, _sampson_kernels
from raybundle.geometry.epipolar import fundamental_7point, sampson_error
from raybundle.geometry.essential import essential_5point
from raybundle.geometry.homography import homography_transfer_error
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.geometry.two_view import EssentialEstimator, FundamentalEstimator, HomographyEstimator
from raybundle.robust._batch import draw_samples, is_batch_estimator

FOCAL, CX, CY = 800.0, 319.5, 239.5
N = 200
NUM_SAMPLES = 60
# Rows 0–7 of image 1 lie on one line and rows 8–14 of both images coincide: samples made of them are degenerate.
LINE_ROWS, SAME_ROWS = np.arange(8), np.arange(8, 15)


def make_data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pixel correspondences x1, x2 (N, 2) of a seeded scene, with 30 % outliers and the degenerate rows above."""
    rng = np.random.default_rng(seed)
    R = rotvec_to_matrix(np.array([0.02, -0.1, 0.05]))
    t = np.array([1.0, 0.1, 0.05])
    X = np.column_stack([rng.uniform(-2.5, 2.5, N), rng.uniform(-2.0, 2.0, N), rng.uniform(4.0, 10.0, N)])

    def project(P: np.ndarray) -> np.ndarray:
        return P[:, :2] / P[:, 2:] * FOCAL + [CX, CY]

    x1 = project(X) + rng.normal(scale=0.5, size=(N, 2))
    x2 = project(X @ R.T + t) + rng.normal(scale=0.5, size=(N, 2))
    bad = rng.choice(N, size=N * 3 // 10, replace=False)
    x2[bad] = rng.uniform([0.0, 0.0], [639.0, 479.0], size=(len(bad), 2))
    u = np.linspace(50.0, 550.0, len(LINE_ROWS))
    x1[LINE_ROWS] = np.column_stack([u, 0.4 * u + 30.0])
    x1[SAME_ROWS] = [300.0, 200.0]
    x2[SAME_ROWS] = [310.0, 190.0]
    return x1, x2


def make_estimators() -> list:
    x1, x2 = make_data()
    y1, y2 = (x1 - [CX, CY]) / FOCAL, (x2 - [CX, CY]) / FOCAL
    return [FundamentalEstimator(x1, x2), EssentialEstimator(y1, y2, FOCAL), HomographyEstimator(x1, x2)]


def make_samples(s: int) -> np.ndarray:
    """Random minimal samples (NUM_SAMPLES, s), the first two degenerate (on the line; coincident points)."""
    samples = draw_samples(np.random.default_rng(1), N, s, NUM_SAMPLES)
    samples[0] = LINE_ROWS[:s]
    samples[1] = np.r_[SAME_ROWS, 20, 21][:s]
    return samples


ESTIMATORS = make_estimators()
IDS = ["fundamental", "essential", "homography"]


@pytest.mark.parametrize("estimator", ESTIMATORS, ids=IDS)
def test_estimate_batch_matches_single_samples(estimator):
    samples = make_samples(estimator.min_sample_size)
    models, owner = estimator.estimate_batch(samples)
    single = [estimator.estimate(sample) for sample in samples]
    assert single[0] == [] and single[1] == []  # the degenerate samples give no model...
    assert not np.isin([0, 1], owner).any()  # ... in the batch path either
    assert models.shape == (sum(map(len, single)), 3, 3)
    assert owner.shape == (len(models),)
    np.testing.assert_array_equal(owner, [b for b, ms in enumerate(single) for _ in ms])
    np.testing.assert_array_equal(models, np.array([m for ms in single for m in ms]))
    assert len(set(owner.tolist())) > NUM_SAMPLES // 2  # most random samples do give models


@pytest.mark.parametrize("estimator", ESTIMATORS, ids=IDS)
def test_residuals_batch_matches_residuals(estimator):
    models, _ = estimator.estimate_batch(make_samples(estimator.min_sample_size))
    sq = estimator.residuals_batch(models)
    assert sq.shape == (len(models), N)
    np.testing.assert_array_equal(sq, np.array([estimator.residuals(m) for m in models]))
    assert np.all(sq >= 0.0)


@pytest.mark.parametrize("estimator", ESTIMATORS, ids=IDS)
def test_empty_batch(estimator):
    assert is_batch_estimator(estimator)
    models, owner = estimator.estimate_batch(np.zeros((0, estimator.min_sample_size), dtype=np.intp))
    assert models.shape == (0, 3, 3) and owner.shape == (0,)
    assert estimator.residuals_batch(models).shape == (0, N)


def test_minimal_models_fit_their_samples_against_public_solvers():
    """Batch models equal the public (validated) solvers' on the same points and fit them exactly."""
    f_est, e_est, h_est = ESTIMATORS
    x1, x2 = f_est.x1, f_est.x2
    samples = make_samples(7)[2:12]
    F, owner = f_est.estimate_batch(samples)
    for b, sample in enumerate(samples):
        expected = fundamental_7point(x1[sample], x2[sample])
        np.testing.assert_allclose(F[owner == b], np.array(expected), atol=1e-12)
        assert np.all(sampson_error(F[owner == b][0], x1[sample], x2[sample]) < 1e-12)
    samples = make_samples(5)[2:12]
    E, owner = e_est.estimate_batch(samples)
    for b, sample in enumerate(samples):
        expected = essential_5point(e_est.y1[sample], e_est.y2[sample])
        np.testing.assert_allclose(E[owner == b], np.array(expected), atol=1e-12)
    samples = make_samples(4)[2:12]
    H, owner = h_est.estimate_batch(samples)
    for k, b in enumerate(owner):
        assert np.all(homography_transfer_error(H[k], x1[samples[b]], x2[samples[b]], symmetric=True) < 1e-12)


def test_sampson_batch_kernel_against_the_formula():
    """sampson_sq_batch against H&Z eq. 11.9 written out with numpy, with a scale; 0/0 gives 0."""
    rng = np.random.default_rng(3)
    x1, x2 = rng.uniform(0, 500, (50, 2)), rng.uniform(0, 500, (50, 2))
    M = rng.normal(size=(4, 3, 3))
    M[3] = 0.0
    out = np.empty((4, 50))
    _sampson_kernels.sampson_sq_batch(M, x1, x2, 2.5, out)
    h1, h2 = np.column_stack([x1, np.ones(50)]), np.column_stack([x2, np.ones(50)])
    for m in range(3):
        l2, l1 = h1 @ M[m].T, h2 @ M[m]
        expected = np.einsum("ij,ij->i", h2, l2) ** 2 / (l2[:, 0] ** 2 + l2[:, 1] ** 2 + l1[:, 0] ** 2 + l1[:, 1] ** 2)
        np.testing.assert_allclose(out[m], 2.5 * expected, rtol=1e-12)
        np.testing.assert_array_equal(out[m], 2.5 * sampson_error(M[m], x1, x2))
    np.testing.assert_array_equal(out[3], 0.0)


def test_transfer_errors_batch_kernel():
    rng = np.random.default_rng(4)
    x1, x2 = rng.uniform(0, 500, (40, 2)), rng.uniform(0, 500, (40, 2))
    H = np.eye(3) + 0.01 * rng.normal(size=(3, 3, 3))
    H[2] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]  # singular: inf everywhere
    out = np.empty((3, 40))
    _homography_kernels.transfer_errors_batch(H, x1, x2, True, out)
    for m in range(2):
        np.testing.assert_allclose(out[m], homography_transfer_error(H[m], x1, x2, symmetric=True), rtol=1e-12)
    assert np.all(np.isinf(out[2]))


@pytest.mark.parametrize("points, expected", [
    (np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [5.0, 5.0]]), True),
    (np.array([[1.0, 2.0]] * 5), True),
    (np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), False),
    (np.array([[0.0, 0.0], [1.0, 1e-12], [2.0, 0.0], [3.0, 0.0]]), True),
    (np.array([[0.0, 0.0], [1.0, 1e-6], [2.0, 0.0], [3.0, 0.0]]), False),
])
def test_collinear_kernel_against_svd(points, expected):
    """σ2/σ1 ≤ 1e-9 of the centred points, checked against numpy's SVD."""
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    assert (s[1] <= 1e-9 * s[0]) == expected
    assert bool(_point_set_kernels.collinear(points, 1e-9)) == expected
