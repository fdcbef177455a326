"""Tests for raybundle.geometry.essential: E from F, the 5- and 8-point solvers, decomposition and cheirality."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.epipolar import fundamental_8point, sampson_error
from raybundle.geometry.essential import (
    CheiralityResult,
    decompose_essential,
    essential_5point,
    essential_8point,
    essential_from_fundamental,
    essential_sampson_error,
    select_pose_by_cheirality,
    triangulate_two_view,
)
from raybundle.geometry.rotation import angle_between, skew
from raybundle.synthetic.two_view import TwoViewScene, make_two_view_scene

WIDTH, HEIGHT = 640, 480
K = np.array([[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]])


Scene = TwoViewScene


def make_scene(rng, n=100, max_angle_deg=30.0, baseline=1.0, K1=K, K2=K, noise=0.0) -> Scene:
    return make_two_view_scene(rng, n, max_angle_deg, baseline, K1, K2, noise)


def scale_sign_distance(A: np.ndarray, B: np.ndarray) -> float:
    """‖a ∓ b‖ for unit-Frobenius a, b, minimised over the sign."""
    a, b = A / np.linalg.norm(A), B / np.linalg.norm(B)
    return float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))


def essential_residuals(E: np.ndarray) -> tuple[float, float]:
    """|det E| and max |2·E·Eᵀ·E − tr(E·Eᵀ)·E| for E scaled to ‖E‖_F = √2."""
    E = np.sqrt(2.0) * E / np.linalg.norm(E)
    EEt = E @ E.T
    return abs(float(np.linalg.det(E))), float(np.max(np.abs(2.0 * EEt @ E - np.trace(EEt) * E)))


def assert_essential(E: np.ndarray, tol: float = 1e-9) -> None:
    assert E.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.svd(E, compute_uv=False), [1.0, 1.0, 0.0], atol=tol)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(19)


# --- essential_from_fundamental ---------------------------------------------------------------------------------


def test_essential_from_fundamental_equals_ground_truth(rng):
    K2 = np.array([[620.0, 0.0, 300.0], [0.0, 640.0, 250.0], [0.0, 0.0, 1.0]])
    for Kb in (K, K2):
        scene = make_scene(rng, n=40, K2=Kb)
        E = essential_from_fundamental(scene.F, scene.K1, scene.K2)
        assert_essential(E)
        assert scale_sign_distance(E, scene.E) < 1e-10
        # From the 8-point estimate of F on exact pixels as well.
        E8 = essential_from_fundamental(fundamental_8point(scene.x1, scene.x2), scene.K1, scene.K2)
        assert scale_sign_distance(E8, scene.E) < 1e-7


def test_essential_from_fundamental_projects_noisy_input(rng):
    scene = make_scene(rng, n=40)
    M = scene.F + 1e-9 * rng.normal(size=(3, 3))  # a rank-3 perturbation of F
    E = essential_from_fundamental(M, K, K)
    assert_essential(E, tol=1e-12)


def test_essential_from_fundamental_bad_input(rng):
    scene = make_scene(rng, n=10)
    with pytest.raises(ValueError, match="K1 must have shape"):
        essential_from_fundamental(scene.F, np.eye(2), K)
    with pytest.raises(ValueError, match="non-finite"):
        essential_from_fundamental(np.full((3, 3), np.nan), K, K)
    with pytest.raises(DegenerateConfigurationError, match="rank < 2"):
        essential_from_fundamental(np.zeros((3, 3)), K, K)


# --- essential_5point -------------------------------------------------------------------------------------------


def test_5point_recovers_ground_truth_in_50_trials(rng):
    trials, successes = 50, 0
    for _ in range(trials):
        scene = make_scene(rng, n=5)
        sols = essential_5point(scene.y1, scene.y2)
        assert 0 < len(sols) <= 10
        y1h = np.hstack([scene.y1, np.ones((5, 1))])
        y2h = np.hstack([scene.y2, np.ones((5, 1))])
        best = min(scale_sign_distance(E, scene.E) for E in sols)
        successes += best < 1e-6
        for E in sols:
            assert E.shape == (3, 3)
            assert np.linalg.norm(E) == pytest.approx(np.sqrt(2.0), rel=1e-12)
        # Every solution the solver returns is, to round-off, an essential matrix through the 5 points.
        res = np.array([[*essential_residuals(E), np.max(np.abs(np.einsum("ni,ij,nj->n", y2h, E, y1h)))]
                        for E in sols])
        assert np.median(res, axis=0).max() < 1e-8
        assert res.max() < 1e-4
    assert successes >= 0.98 * trials


def test_5point_overdetermined_exact(rng):
    scene = make_scene(rng, n=8)
    sols = essential_5point(scene.y1, scene.y2)
    assert min(scale_sign_distance(E, scene.E) for E in sols) < 1e-8


def test_5point_bad_input(rng):
    scene = make_scene(rng, n=5)
    with pytest.raises(ValueError, match="at least 5"):
        essential_5point(scene.y1[:4], scene.y2[:4])
    with pytest.raises(ValueError, match="same number"):
        essential_5point(scene.y1, scene.y2[:4])
    y = scene.y1.copy()
    y[2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        essential_5point(y, scene.y2)
    repeated1 = np.vstack([scene.y1[:3], scene.y1[:2]])
    repeated2 = np.vstack([scene.y2[:3], scene.y2[:2]])
    with pytest.raises(DegenerateConfigurationError, match="rank < 5"):
        essential_5point(repeated1, repeated2)


# --- essential_8point -------------------------------------------------------------------------------------------


def test_8point_essential_exact_and_noisy(rng):
    scene = make_scene(rng, n=50)
    E = essential_8point(scene.y1, scene.y2)
    assert_essential(E)
    assert scale_sign_distance(E, scene.E) < 1e-8
    noisy = make_scene(rng, n=200, noise=0.5)
    E = essential_8point(noisy.y1, noisy.y2)
    assert_essential(E)
    pose = select_pose_by_cheirality(E, noisy.y1, noisy.y2)
    assert angle_between(pose.rotation, noisy.R) < 5e-3


def test_8point_essential_bad_input(rng):
    scene = make_scene(rng, n=10)
    with pytest.raises(ValueError, match="at least 8"):
        essential_8point(scene.y1[:7], scene.y2[:7])
    with pytest.raises(ValueError, match="shape"):
        essential_8point(scene.y1.T, scene.y2.T)
    rotation_only = make_scene(rng, n=20, baseline=0.0)
    with pytest.raises(DegenerateConfigurationError):
        essential_8point(rotation_only.y1, rotation_only.y2)


# --- decompose_essential and select_pose_by_cheirality ----------------------------------------------------------


def test_decompose_candidates_are_valid_poses(rng):
    scene = make_scene(rng, n=10)
    candidates = decompose_essential(-3.0 * scene.E)
    assert len(candidates) == 4
    for R, t in candidates:
        assert R.shape == (3, 3) and t.shape == (3,)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert np.linalg.norm(t) == pytest.approx(1.0)
        assert scale_sign_distance(skew(t) @ R, scene.E) < 1e-10
    t_true = scene.t / np.linalg.norm(scene.t)
    matches = [angle_between(R, scene.R) < 1e-9 and np.linalg.norm(t - t_true) < 1e-9 for R, t in candidates]
    assert sum(matches) == 1


def test_decompose_bad_input():
    with pytest.raises(ValueError, match="shape"):
        decompose_essential(np.eye(4))
    with pytest.raises(DegenerateConfigurationError, match="rank < 2"):
        decompose_essential(np.zeros((3, 3)))
    with pytest.raises(DegenerateConfigurationError, match="rank < 2"):
        decompose_essential(np.outer([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))


def test_cheirality_recovers_pose_exact(rng):
    for _ in range(10):
        scene = make_scene(rng, n=30)
        E = essential_from_fundamental(scene.F, K, K)
        result = select_pose_by_cheirality(E, scene.y1, scene.y2)
        assert isinstance(result, CheiralityResult)
        R, t, in_front, counts = result
        assert in_front.shape == (30,) and in_front.dtype == bool and counts.shape == (4,)
        assert angle_between(R, scene.R) < 1e-6
        np.testing.assert_allclose(t, scene.t / np.linalg.norm(scene.t), atol=1e-6)
        assert in_front.all() and counts.max() == 30 and np.sort(counts)[-2] < 30


def test_5point_then_cheirality_recovers_pose(rng):
    scene = make_scene(rng, n=5)
    best = min(essential_5point(scene.y1, scene.y2), key=lambda E: scale_sign_distance(E, scene.E))
    R, t, in_front, _ = select_pose_by_cheirality(best, scene.y1, scene.y2)
    assert angle_between(R, scene.R) < 1e-6
    np.testing.assert_allclose(t, scene.t / np.linalg.norm(scene.t), atol=1e-6)
    assert in_front.all()


def test_cheirality_zero_baseline_reports_no_points():
    rng = np.random.default_rng(3)
    scene = make_scene(rng, n=40, baseline=0.0)
    E = skew([0.6, 0.0, 0.8]) @ scene.R  # any t fits pure rotation; none gives parallax
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        R, t, in_front, counts = select_pose_by_cheirality(E, scene.y1, scene.y2)
    assert R.shape == (3, 3) and t.shape == (3,)
    assert counts.max() <= 2  # at most a stray point or two from round-off, not the scene
    assert in_front.sum() == counts.max()


def test_cheirality_bad_input(rng):
    scene = make_scene(rng, n=10)
    with pytest.raises(ValueError, match="max_depth"):
        select_pose_by_cheirality(scene.E, scene.y1, scene.y2, max_depth=0.0)
    with pytest.raises(ValueError, match="same number"):
        select_pose_by_cheirality(scene.E, scene.y1, scene.y2[:3])
    with pytest.raises(DegenerateConfigurationError):
        select_pose_by_cheirality(np.zeros((3, 3)), scene.y1, scene.y2)
    empty = select_pose_by_cheirality(scene.E, np.zeros((0, 2)), np.zeros((0, 2)))
    assert empty.in_front.shape == (0,) and empty.counts.tolist() == [0, 0, 0, 0]


# --- triangulate_two_view ---------------------------------------------------------------------------------------


def test_triangulate_exact(rng):
    scene = make_scene(rng, n=25)
    X, d1, d2 = triangulate_two_view(scene.R, scene.t, scene.y1, scene.y2)
    assert X.shape == (25, 3) and d1.shape == (25,) and d2.shape == (25,)
    np.testing.assert_allclose(X, scene.points, rtol=1e-8)
    np.testing.assert_allclose(d1, scene.points[:, 2], rtol=1e-8)
    np.testing.assert_allclose(d2, (scene.points @ scene.R.T + scene.t)[:, 2], rtol=1e-8)


def test_triangulate_bad_input(rng):
    scene = make_scene(rng, n=5)
    with pytest.raises(ValueError, match="orthonormal"):
        triangulate_two_view(2.0 * scene.R, scene.t, scene.y1, scene.y2)
    with pytest.raises(ValueError, match="shape"):
        triangulate_two_view(scene.R, scene.t[:2], scene.y1, scene.y2)
    out = triangulate_two_view(scene.R, scene.t, np.zeros((0, 2)), np.zeros((0, 2)))
    assert out.points.shape == (0, 3)


# --- essential_sampson_error ------------------------------------------------------------------------------------


def test_essential_sampson_error_scales_with_focal_squared(rng):
    scene = make_scene(rng, n=30, noise=1.0)
    got = essential_sampson_error(scene.E, scene.y1, scene.y2)
    assert got.shape == (30,)
    np.testing.assert_allclose(got * 800.0**2, sampson_error(scene.F, scene.x1, scene.x2), rtol=1e-9)
    exact = make_scene(rng, n=30)
    assert np.max(essential_sampson_error(exact.E, exact.y1, exact.y2)) < 1e-20
    with pytest.raises(ValueError, match="E must have shape"):
        essential_sampson_error(np.eye(2), scene.y1, scene.y2)
