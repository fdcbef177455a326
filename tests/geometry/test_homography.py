"""Tests for raybundle.geometry.homography: the normalised DLT on seeded planar scenes, transfer and its error."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import epipolar
from raybundle.geometry.homography import (
    HomographyOptions,
    apply_homography,
    homography_dlt,
    homography_transfer_error,
    isotropic_normalization,
)
from raybundle.geometry.rotation import rotvec_to_matrix

WIDTH, HEIGHT, FOCAL = 640, 480, 800.0
K = np.array([[FOCAL, 0.0, (WIDTH - 1) / 2], [0.0, FOCAL, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(42)


def planar_scene(rng: np.random.Generator, num_points: int = 100, noise_px: float = 0.0):
    """Points on the plane n·X = d (depth 4–10) in camera 1's frame, camera 2 = (R, t).

    Returns x1, x2 (N, 2), the true H = K·(R + t·nᵀ/d)·K⁻¹ scaled to H[2, 2] = 1, and the points (N, 3).
    """
    n = np.array([0.2, -0.1, 1.0])
    n /= np.linalg.norm(n)
    d = 6.0
    uv = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(num_points, 2))
    rays = np.column_stack([uv, np.ones(num_points)]) @ np.linalg.inv(K).T
    X = rays * (d / (rays @ n))[:, None]
    R = rotvec_to_matrix(rng.normal(scale=0.1, size=3))
    t = rng.normal(scale=0.5, size=3)
    H = K @ (R + np.outer(t, n) / d) @ np.linalg.inv(K)
    x2 = (X @ R.T + t) @ K.T
    x2 = x2[:, :2] / x2[:, 2:]
    x1 = uv + rng.normal(scale=noise_px, size=uv.shape) if noise_px else uv
    x2 = x2 + rng.normal(scale=noise_px, size=x2.shape) if noise_px else x2
    return x1, x2, H / H[2, 2], X


@pytest.mark.parametrize("num_points", [4, 5, 100])
def test_dlt_exact(rng, num_points):
    x1, x2, H_true, _ = planar_scene(rng, num_points)
    H = homography_dlt(x1, x2)
    assert H.shape == (3, 3)
    assert H[2, 2] == 1.0
    np.testing.assert_allclose(H, H_true, rtol=1e-8, atol=1e-10 * np.abs(H_true).max())
    np.testing.assert_allclose(apply_homography(H, x1), x2, atol=1e-8)
    assert np.max(homography_transfer_error(H, x1, x2)) < 1e-14


def test_dlt_noise(rng):
    x1, x2, H_true, _ = planar_scene(rng, 200, noise_px=1.0)
    H = homography_dlt(x1, x2)
    grid = np.stack(np.meshgrid(np.linspace(0, WIDTH - 1, 9), np.linspace(0, HEIGHT - 1, 7)), -1).reshape(-1, 2)
    assert np.max(np.linalg.norm(apply_homography(H, grid) - apply_homography(H_true, grid), axis=1)) < 1.0
    err = homography_transfer_error(H, x1, x2)
    # 1 px per coordinate in both images: E‖x2 − Hx1‖² ≈ 4 px² one way, ≈ 8 px² both ways.
    assert 4.0 < np.mean(err) < 12.0
    one_sided = homography_transfer_error(H, x1, x2, symmetric=False)
    assert np.all(one_sided <= err)
    np.testing.assert_allclose(one_sided, np.sum((x2 - apply_homography(H, x1)) ** 2, axis=1))


def test_dlt_normalises_small_h22(rng):
    """With H[2, 2] = 0 the result is scaled to ‖H‖_F = 1 instead."""
    H_true = np.array([[2.0, 0.1, 30.0], [0.2, 1.5, -20.0], [0.01, 0.02, 0.0]])
    x1 = rng.uniform(10.0, 200.0, size=(20, 2))
    x2 = apply_homography(H_true, x1)
    H = homography_dlt(x1, x2)
    np.testing.assert_allclose(np.linalg.norm(H), 1.0)
    np.testing.assert_allclose(H, H_true / np.linalg.norm(H_true), atol=1e-9)


def test_dlt_rejects_bad_and_degenerate_input(rng):
    x1, x2, _, _ = planar_scene(rng, 10)
    with pytest.raises(ValueError, match="at least 4"):
        homography_dlt(x1[:3], x2[:3])
    with pytest.raises(ValueError, match="x2 must have shape"):
        homography_dlt(x1, x2[:9])
    with pytest.raises(ValueError, match="x1 must have shape"):
        homography_dlt(x1[:, :1], x2)
    bad = x1.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        homography_dlt(bad, x2)
    # Three of four minimal points collinear, in either image.
    collinear = np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0], [0.0, 5.0]])
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        homography_dlt(collinear, x2[:4])
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        homography_dlt(x1[:4], collinear * 50.0 + 7.0)
    # All points on one line, and all points equal.
    line = np.column_stack([np.linspace(0, 100, 10), np.linspace(5, 60, 10)])
    with pytest.raises(DegenerateConfigurationError):
        homography_dlt(line, x2)
    with pytest.raises(DegenerateConfigurationError, match="coincide"):
        homography_dlt(np.ones((6, 2)), x2[:6])
    # Nine points on a line and one off it: no unique (non-singular) homography.
    nine = line.copy()
    nine[0] = [50.0, -40.0]
    with pytest.raises(DegenerateConfigurationError):
        homography_dlt(nine, x2)
    # A degenerate error is a ValueError, for callers that catch only that.
    assert issubclass(DegenerateConfigurationError, ValueError)
    assert DegenerateConfigurationError is epipolar.DegenerateConfigurationError  # one class package-wide
    with pytest.raises(ValueError, match="degeneracy_tolerance"):
        homography_dlt(x1, x2, HomographyOptions(degeneracy_tolerance=-1.0))


def test_apply_and_transfer_error_shapes_and_errors(rng):
    x1, x2, H, _ = planar_scene(rng, 7)
    assert apply_homography(H, x1).shape == (7, 2)
    assert apply_homography(H, np.empty((0, 2))).shape == (0, 2)
    assert homography_transfer_error(H, x1, x2).shape == (7,)
    np.testing.assert_allclose(apply_homography(np.eye(3), x1), x1)
    # Symmetric error: H and its inverse (swapped roles) agree.
    np.testing.assert_allclose(
        homography_transfer_error(H, x1, x2 + 1.0), homography_transfer_error(np.linalg.inv(H), x2 + 1.0, x1)
    )
    singular = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="singular"):
        homography_transfer_error(singular, x1, x2)
    assert np.all(np.isinf(homography_transfer_error(singular, x1, x2, symmetric=False)))
    with pytest.raises(ValueError, match="H must have shape"):
        apply_homography(H[:2], x1)
    with pytest.raises(ValueError, match="x2 must have shape"):
        homography_transfer_error(H, x1, x2[:3])


def test_isotropic_normalization(rng):
    x = rng.normal(loc=[300.0, 200.0], scale=[50.0, 20.0], size=(40, 2))
    T = isotropic_normalization(x)
    y = x @ T[:2, :2].T + T[:2, 2]
    np.testing.assert_allclose(y.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.mean(np.linalg.norm(y, axis=1)), np.sqrt(2.0))
    X = rng.normal(size=(10, 3))
    T3 = isotropic_normalization(X)
    assert T3.shape == (4, 4)
    Y = X @ T3[:3, :3].T + T3[:3, 3]
    np.testing.assert_allclose(np.mean(np.linalg.norm(Y, axis=1)), np.sqrt(3.0))
    with pytest.raises(ValueError, match="empty"):
        isotropic_normalization(np.empty((0, 2)))
