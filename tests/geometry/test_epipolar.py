"""Tests for raybundle.geometry.epipolar: normalisation, the 8- and 7-point fundamental matrix, errors, epipoles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.epipolar import (
    epipolar_lines,
    epipoles,
    fundamental_7point,
    fundamental_8point,
    sampson_error,
    symmetric_epipolar_distance,
)
from raybundle.geometry.point_sets import normalize_points
from raybundle.synthetic.two_view import TwoViewScene, make_two_view_scene

WIDTH, HEIGHT = 640, 480
K = np.array([[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]])


Scene = TwoViewScene


def make_scene(rng, n=100, max_angle_deg=30.0, baseline=1.0, K1=K, K2=K, noise=0.0, planar=False) -> Scene:
    return make_two_view_scene(rng, n, max_angle_deg, baseline, K1, K2, noise, planar)


def scale_sign_distance(A: np.ndarray, B: np.ndarray) -> float:
    """‖a ∓ b‖ for unit-Frobenius a, b, minimised over the sign."""
    a, b = A / np.linalg.norm(A), B / np.linalg.norm(B)
    return float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240613)


# --- normalize_points -------------------------------------------------------------------------------------------


def test_normalize_points_centroid_and_scale(rng):
    x = rng.uniform([0, 0], [640, 480], size=(50, 2))
    xn, T = normalize_points(x)
    assert xn.shape == (50, 2) and T.shape == (3, 3)
    np.testing.assert_allclose(xn.mean(axis=0), 0.0, atol=1e-12)
    assert np.mean(np.linalg.norm(xn, axis=1)) == pytest.approx(np.sqrt(2.0), rel=1e-12)
    xh = np.hstack([x, np.ones((50, 1))]) @ T.T
    np.testing.assert_allclose(xh[:, :2], xn, atol=1e-12)
    np.testing.assert_allclose(xh[:, 2], 1.0)
    assert xn is not x


def test_normalize_points_bad_input():
    with pytest.raises(ValueError, match="shape"):
        normalize_points(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        normalize_points([[0.0, 1.0], [np.nan, 2.0]])
    with pytest.raises(ValueError, match="at least one"):
        normalize_points(np.zeros((0, 2)))
    with pytest.raises(DegenerateConfigurationError, match="coincide"):
        normalize_points(np.full((4, 2), 3.0))


# --- fundamental_8point -----------------------------------------------------------------------------------------


def test_degenerate_error_is_value_error():
    assert issubclass(DegenerateConfigurationError, ValueError)


@pytest.mark.parametrize("n", [8, 9, 50, 300])
def test_8point_exact_matches_ground_truth(rng, n):
    for _ in range(5):
        scene = make_scene(rng, n=n)
        F = fundamental_8point(scene.x1, scene.x2)
        assert F.shape == (3, 3)
        assert np.linalg.norm(F) == pytest.approx(1.0, rel=1e-12)
        s = np.linalg.svd(F, compute_uv=False)
        assert s[2] <= 1e-12 * s[0]
        assert np.max(sampson_error(F, scene.x1, scene.x2)) < 1e-14
        assert scale_sign_distance(F, scene.F) < 1e-8


def test_8point_different_calibrations(rng):
    K2 = np.array([[600.0, 0.0, 300.0], [0.0, 610.0, 250.0], [0.0, 0.0, 1.0]])
    scene = make_scene(rng, n=40, K2=K2)
    assert scale_sign_distance(fundamental_8point(scene.x1, scene.x2), scene.F) < 1e-8


def test_8point_noise_sampson_rms_near_noise_level(rng):
    sigma = 1.0
    rms = []
    for _ in range(5):
        scene = make_scene(rng, n=300, noise=sigma)
        F = fundamental_8point(scene.x1, scene.x2)
        rms.append(np.sqrt(np.mean(sampson_error(F, scene.x1, scene.x2))))
        # The estimate fits the noisy data at least as well as the truth does, to first order.
        rms_true = np.sqrt(np.mean(sampson_error(scene.F, scene.x1, scene.x2)))
        assert rms[-1] < 1.05 * rms_true
    # E[Sampson] ≈ σ²·(1 − 7/N): one of the four noise dimensions is normal to the epipolar variety.
    assert 0.85 * sigma < np.mean(rms) < 1.15 * sigma


def test_8point_bad_input(rng):
    scene = make_scene(rng, n=20)
    with pytest.raises(ValueError, match="at least 8"):
        fundamental_8point(scene.x1[:7], scene.x2[:7])
    with pytest.raises(ValueError, match="same number"):
        fundamental_8point(scene.x1, scene.x2[:-1])
    bad = scene.x1.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fundamental_8point(bad, scene.x2)
    with pytest.raises(ValueError, match="shape"):
        fundamental_8point(np.hstack([scene.x1, np.ones((20, 1))]), scene.x2)


def test_8point_degenerate_configurations(rng):
    scene = make_scene(rng, n=30)
    s = np.linspace(0.0, 1.0, 30)[:, None]
    line1 = np.array([100.0, 50.0]) + s * np.array([400.0, 300.0])
    line2 = np.array([30.0, 400.0]) + s * np.array([500.0, -200.0])
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        fundamental_8point(line1, line2)
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        fundamental_8point(line1, scene.x2)  # collinear in one image only
    with pytest.raises(DegenerateConfigurationError, match="coincide"):
        fundamental_8point(np.full((10, 2), 5.0), scene.x2[:10])
    planar = make_scene(rng, n=30, planar=True)
    with pytest.raises(DegenerateConfigurationError, match="rank < 8"):
        fundamental_8point(planar.x1, planar.x2)
    rotation_only = make_scene(rng, n=30, baseline=0.0)
    with pytest.raises(DegenerateConfigurationError, match="rank < 8"):
        fundamental_8point(rotation_only.x1, rotation_only.x2)


def test_8point_does_not_mutate_inputs(rng):
    scene = make_scene(rng, n=12)
    x1, x2 = scene.x1.copy(), scene.x2.copy()
    fundamental_8point(scene.x1, scene.x2)
    np.testing.assert_array_equal(scene.x1, x1)
    np.testing.assert_array_equal(scene.x2, x2)


def test_8point_matches_opencv(rng):
    import cv2
    # OpenCV works in single precision internally, so it agrees to about 1e-5 and is no closer to the truth.
    for noise in (0.0, 0.5):
        scene = make_scene(rng, n=60, noise=noise)
        F = fundamental_8point(scene.x1, scene.x2)
        F_cv, _ = cv2.findFundamentalMat(scene.x1, scene.x2, cv2.FM_8POINT)
        assert scale_sign_distance(F, F_cv) < 1e-4
        if noise == 0.0:
            assert scale_sign_distance(F, scene.F) <= scale_sign_distance(F_cv, scene.F)


# --- fundamental_7point -----------------------------------------------------------------------------------------


def test_7point_exact_contains_ground_truth(rng):
    successes = 0
    trials = 30
    for _ in range(trials):
        scene = make_scene(rng, n=7)
        sols = fundamental_7point(scene.x1, scene.x2)
        assert len(sols) in (1, 2, 3, 4)
        for F in sols:
            assert F.shape == (3, 3)
            assert np.linalg.norm(F) == pytest.approx(1.0, rel=1e-12)
            s = np.linalg.svd(F, compute_uv=False)
            assert s[2] <= 1e-8 * s[0]
            assert np.max(sampson_error(F, scene.x1, scene.x2)) < 1e-12
        successes += min(scale_sign_distance(F, scene.F) for F in sols) < 1e-6
    assert successes >= trials - 1


def test_7point_bad_input(rng):
    scene = make_scene(rng, n=8)
    with pytest.raises(ValueError, match="exactly 7"):
        fundamental_7point(scene.x1, scene.x2)
    with pytest.raises(ValueError, match="exactly 7"):
        fundamental_7point(scene.x1[:6], scene.x2[:6])
    x = scene.x1[:7].copy()
    x[0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        fundamental_7point(x, scene.x2[:7])
    s = np.linspace(0.0, 1.0, 7)[:, None]
    with pytest.raises(DegenerateConfigurationError):
        fundamental_7point(10.0 + s * np.array([300.0, 200.0]), scene.x2[:7])


# --- sampson_error and symmetric_epipolar_distance --------------------------------------------------------------


def geometric_error(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> float:
    """Brute force: min ‖x̂1 − x1‖² + ‖x̂2 − x2‖² subject to x̂2ᵀ·F·x̂1 = 0 (scipy SLSQP)."""
    Fs = F / np.linalg.norm(F)

    def constraint(z):
        return np.array([np.append(z[2:], 1.0) @ Fs @ np.append(z[:2], 1.0)])

    x0 = np.concatenate([x1, x2])
    res = minimize(
        lambda z: np.sum((z - x0) ** 2),
        x0,
        jac=lambda z: 2.0 * (z - x0),
        constraints=[{"type": "eq", "fun": constraint}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 200},
    )
    assert res.success, res.message
    assert abs(constraint(res.x)[0]) < 1e-9
    return float(res.fun)


def test_sampson_matches_geometric_error(rng):
    scene = make_scene(rng, n=6, noise=2.0)
    got = sampson_error(scene.F, scene.x1, scene.x2)
    assert got.shape == (6,)
    want = np.array([geometric_error(scene.F, a, b) for a, b in zip(scene.x1, scene.x2, strict=True)])
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-10)


def test_sampson_zero_for_exact_and_scale_invariant(rng):
    scene = make_scene(rng, n=25)
    assert np.max(sampson_error(scene.F, scene.x1, scene.x2)) < 1e-14
    noisy = make_scene(rng, n=25, noise=1.0)
    np.testing.assert_allclose(
        sampson_error(-37.0 * noisy.F, noisy.x1, noisy.x2), sampson_error(noisy.F, noisy.x1, noisy.x2), rtol=1e-10
    )
    assert sampson_error(noisy.F, np.zeros((0, 2)), np.zeros((0, 2))).shape == (0,)


def test_symmetric_distance_is_sum_of_line_distances(rng):
    scene = make_scene(rng, n=20, noise=1.5)
    F = scene.F
    l2 = epipolar_lines(F, scene.x1)
    l1 = epipolar_lines(F.T, scene.x2)
    d2 = np.einsum("ij,ij->i", l2, np.hstack([scene.x2, np.ones((20, 1))]))
    d1 = np.einsum("ij,ij->i", l1, np.hstack([scene.x1, np.ones((20, 1))]))
    got = symmetric_epipolar_distance(F, scene.x1, scene.x2)
    assert got.shape == (20,)
    np.testing.assert_allclose(got, d1**2 + d2**2, rtol=1e-10)
    # (a + b)·(1/a + 1/b) ≥ 4 times the Sampson error, about 4 when both images have similar scales.
    ratio = got / sampson_error(F, scene.x1, scene.x2)
    assert np.all(ratio >= 4.0 * (1.0 - 1e-12))
    assert np.median(ratio) < 4.5


def test_errors_bad_input(rng):
    scene = make_scene(rng, n=10)
    for fn in (sampson_error, symmetric_epipolar_distance):
        with pytest.raises(ValueError, match="F must have shape"):
            fn(np.eye(4), scene.x1, scene.x2)
        with pytest.raises(ValueError, match="same number"):
            fn(scene.F, scene.x1, scene.x2[:5])
        with pytest.raises(ValueError, match="non-finite"):
            fn(np.full((3, 3), np.nan), scene.x1, scene.x2)


def test_errors_zero_denominator_is_inf_not_crash():
    F = np.zeros((3, 3))
    F[2, 2] = 1.0  # every epipolar line is the line at infinity (0, 0, 1)
    x = np.array([[1.0, 2.0], [3.0, 4.0]])
    with np.errstate(all="raise"):
        assert np.all(np.isinf(sampson_error(F, x, x)))
        assert np.all(np.isinf(symmetric_epipolar_distance(F, x, x)))
        assert np.all(np.isnan(epipolar_lines(F, x)))


# --- epipoles and epipolar_lines --------------------------------------------------------------------------------


def test_epipoles_are_projected_centres(rng):
    for _ in range(5):
        scene = make_scene(rng, n=30)
        F = fundamental_8point(scene.x1, scene.x2)
        e1, e2 = epipoles(F)
        assert e1.shape == (3,) and e2.shape == (3,)
        assert np.linalg.norm(e1) == pytest.approx(1.0) and np.linalg.norm(e2) == pytest.approx(1.0)
        assert e1[2] >= 0.0 and e2[2] >= 0.0
        np.testing.assert_allclose(F @ e1, 0.0, atol=1e-10)
        np.testing.assert_allclose(F.T @ e2, 0.0, atol=1e-10)
        c2_in_cam1 = -scene.R.T @ scene.t
        assert scale_sign_distance(e1[:, None], (scene.K1 @ c2_in_cam1)[:, None]) < 1e-8
        assert scale_sign_distance(e2[:, None], (scene.K2 @ scene.t)[:, None]) < 1e-8


def test_epipoles_bad_input():
    with pytest.raises(ValueError, match="shape"):
        epipoles(np.eye(2))
    with pytest.raises(DegenerateConfigurationError, match="rank"):
        epipoles(np.outer([1.0, 2.0, 3.0], [0.5, -1.0, 2.0]))
    with pytest.raises(DegenerateConfigurationError, match="rank"):
        epipoles(np.zeros((3, 3)))


def test_epipolar_lines_contain_matches(rng):
    scene = make_scene(rng, n=15)
    lines = epipolar_lines(scene.F, scene.x1)
    assert lines.shape == (15, 3)
    np.testing.assert_allclose(np.hypot(lines[:, 0], lines[:, 1]), 1.0, rtol=1e-12)
    dist = np.einsum("ij,ij->i", lines, np.hstack([scene.x2, np.ones((15, 1))]))
    np.testing.assert_allclose(dist, 0.0, atol=1e-8)
    # Every epipolar line in image 2 passes through the epipole e2.
    _, e2 = epipoles(scene.F)
    np.testing.assert_allclose(lines @ e2, 0.0, atol=1e-10)


def test_epipolar_line_at_epipole_is_nan():
    F = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # e1 = (0, 0, 1) exactly
    e1, _ = epipoles(F)
    np.testing.assert_allclose(e1, [0.0, 0.0, 1.0])
    with np.errstate(all="raise"):
        lines = epipolar_lines(F, [[0.0, 0.0], [1.0, 2.0]])
    assert np.all(np.isnan(lines[0]))
    np.testing.assert_allclose(lines[1], np.array([-2.0, 1.0, 0.0]) / np.sqrt(5.0))
    with pytest.raises(ValueError, match="shape"):
        epipolar_lines(F, np.zeros((3, 3)))
