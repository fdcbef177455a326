"""Tests for raybundle.geometry.point_sets: Hartley normalisation and the collinearity test."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _point_set_kernels
from raybundle.geometry.point_sets import collinear, normalize_points


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240921)


# --- normalize_points -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_normalize_points_against_translate_then_scale(dim, rng):
    x = rng.normal(loc=300.0, scale=40.0, size=(30, dim))
    xn, T = normalize_points(x, dim)
    assert xn.shape == (30, dim) and T.shape == (dim + 1, dim + 1)
    # Independently: translate by −centroid, then scale the mean distance (scipy's cdist) to √dim.
    c = x.mean(axis=0)
    s = np.sqrt(dim) / cdist(x, c[None]).mean()
    translate, scale = np.eye(dim + 1), np.diag([*([s] * dim), 1.0])
    translate[:dim, dim] = -c
    np.testing.assert_allclose(T, scale @ translate, rtol=1e-13, atol=1e-10)
    np.testing.assert_allclose(xn, (x - c) * s, rtol=0, atol=1e-13)
    xh = np.column_stack([x, np.ones(len(x))]) @ T.T
    np.testing.assert_allclose(xh[:, :dim], xn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xh[:, dim], 1.0)


def test_normalize_points_is_invariant_to_similarities(rng):
    x = rng.uniform(0.0, 640.0, size=(20, 2))
    c, s = np.cos(0.7), np.sin(0.7)
    y = 3.5 * x @ np.array([[c, -s], [s, c]]).T + [100.0, -50.0]
    # The normalised sets differ by the rotation alone: their pairwise distances agree.
    dx, dy = normalize_points(x)[0], normalize_points(y)[0]
    np.testing.assert_allclose(cdist(dx, dx), cdist(dy, dy), rtol=0, atol=1e-12)


def test_normalize_points_bad_input():
    with pytest.raises(ValueError, match=r"x1 must have shape \(N, 2\)"):
        normalize_points(np.zeros((5, 3)), name="x1")
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        normalize_points(np.zeros((5, 2)), 3)
    with pytest.raises(ValueError, match="non-finite"):
        normalize_points([[0.0, 1.0], [np.inf, 2.0]])
    with pytest.raises(ValueError, match="empty"):
        normalize_points(np.zeros((0, 2)))
    with pytest.raises(DegenerateConfigurationError, match="pts: all points coincide"):
        normalize_points(np.full((4, 2), 1e6), name="pts")
    # A spread below 1e-12 of the points' magnitude is coincidence; near the origin, below 1e-12 absolute.
    with pytest.raises(DegenerateConfigurationError):
        normalize_points(1e6 + np.array([[0.0, 0.0], [1e-7, 0.0], [0.0, 1e-7], [0.0, 0.0]]))
    with pytest.raises(DegenerateConfigurationError):
        normalize_points([[0.0, 0.0], [1e-13, 0.0]])
    xn, _ = normalize_points([[0.0, 0.0], [1e-9, 0.0]])
    np.testing.assert_allclose(np.abs(xn[:, 0]), np.sqrt(2.0))
    assert issubclass(DegenerateConfigurationError, ValueError)


# --- collinear --------------------------------------------------------------------------------------------------


def points_near_a_line(rng: np.random.Generator, k: int, offset: float) -> np.ndarray:
    """k pixels (k, 2) on a random line through the image, each moved off it by offset × 200 px × N(0, 1)."""
    t = rng.uniform(-1.0, 1.0, size=k)
    d = rng.normal(size=2)
    d /= np.linalg.norm(d)
    normal = np.array([-d[1], d[0]])
    return rng.uniform(0.0, 640.0, 2) + 200.0 * (t[:, None] * d + offset * rng.normal(size=(k, 1)) * normal)


@pytest.mark.parametrize("offset, expected", [(0.0, True), (1e-13, True), (1e-6, False), (1e-2, False)])
def test_collinear_by_construction(offset, expected, rng):
    # σ2/σ1 of the construction is about the offset: far from the 1e-9 threshold on either side.
    for _ in range(50):
        assert collinear(points_near_a_line(rng, int(rng.integers(3, 9)), offset)) is expected


def test_collinear_three_points_against_triangle_area(rng):
    # An independent measure for three points: the third's distance from the line of the other two, by the cross
    # product, relative to the triangle's longest side.
    for _ in range(200):
        x = rng.uniform(-1.0, 1.0, size=(3, 2))
        x[2] = x[0] + rng.uniform(-2.0, 2.0) * (x[1] - x[0]) + 10.0 ** rng.uniform(-14, -1) * rng.normal(size=2)
        a, b = x[1] - x[0], x[2] - x[0]
        twice_area = abs(a[0] * b[1] - a[1] * b[0])
        longest = max(np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(x[2] - x[1]))
        height = twice_area / longest  # distance of the third point from the longest side's line
        if 1e-11 < height / longest < 1e-7:
            continue  # within two decades of the threshold, where the two measures need not agree
        assert collinear(x) == (height / longest < 1e-9)


def test_collinear_special_cases():
    assert collinear([[5.0, 5.0]])  # one point
    assert collinear(np.full((4, 2), 3.0))  # coincident points
    assert collinear([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]])
    assert not collinear([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert collinear([[0.0, 0.0], [1.0, 0.0], [0.0, 1e-3]], tol=0.01)
    assert not collinear([[0.0, 0.0], [1.0, 0.0], [0.0, 1e-3]])
    assert isinstance(collinear([[0.0, 0.0], [1.0, 0.0]]), bool)


def test_collinear_bad_input():
    with pytest.raises(ValueError, match="shape"):
        collinear(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        collinear([[0.0, 0.0], [np.nan, 1.0]])
    with pytest.raises(ValueError, match="empty"):
        collinear(np.zeros((0, 2)))


@pytest.mark.xfail(strict=True, reason="the numba kernel decides from ac − b² of the scatter matrix, whose "
                   "cancellation leaves σ2/σ1 ≈ 1e-8 for exactly collinear points off the axes: above tol = 1e-9")
def test_collinear_kernel_agrees_on_exactly_collinear_points(rng):
    for _ in range(100):
        x = points_near_a_line(rng, 5, 0.0)
        assert collinear(x)
        assert _point_set_kernels.collinear(np.ascontiguousarray(x), 1e-9)
