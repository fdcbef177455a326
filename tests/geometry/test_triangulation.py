"""Tests for raybundle.geometry.triangulation on seeded synthetic scenes (f = 800 px, 640 × 480, depth 4–10)."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest
from scipy.optimize import least_squares

from raybundle.geometry.triangulation import (
    PointRefinementOptions,
    TriangulationResult,
    cheirality,
    largest_ray_angles,
    refine_points,
    reprojection_errors,
    triangulate_dlt,
    triangulate_midpoint,
    triangulation_angle,
)

WIDTH, HEIGHT, FOCAL = 640, 480, 800.0
K = np.array([[FOCAL, 0.0, (WIDTH - 1) / 2], [0.0, FOCAL, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])


def look_at(center: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_world R, t of a camera at center looking at target, image y roughly along world +y."""
    z = (target - center) / np.linalg.norm(target - center)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ center


def make_scene(rng: np.random.Generator, num_views: int = 3, num_points: int = 200, noise_px: float = 0.0):
    """World = first camera's frame; points at depth 4–10 inside its image; other views within ~1 unit."""
    uv = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(num_points, 2))
    depth = rng.uniform(4.0, 10.0, size=num_points)
    X = depth[:, None] * np.column_stack([uv, np.ones(num_points)]) @ np.linalg.inv(K).T
    Rs, ts = [np.eye(3)], [np.zeros(3)]
    for _ in range(num_views - 1):
        center = rng.normal(scale=0.7, size=3) * [1.0, 1.0, 0.3]
        R, t = look_at(center, np.array([0.0, 0.0, 7.0]) + rng.normal(scale=0.3, size=3))
        Rs.append(R)
        ts.append(t)
    R, t = np.array(Rs), np.array(ts)
    Ks = np.tile(K, (num_views, 1, 1))
    xc = np.einsum("vij,nj->vni", R, X) + t[:, None, :]
    x = np.einsum("ij,vnj->vni", K, xc)
    x = x[..., :2] / x[..., 2:]
    x = x + rng.normal(scale=noise_px, size=x.shape) if noise_px else x
    P = np.einsum("vij,vjk->vik", Ks, np.concatenate([R, t[:, :, None]], axis=2))
    return {"R": R, "t": t, "K": Ks, "P": P, "X": X, "x": x, "C": -np.einsum("vji,vj->vi", R, t)}


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


# --- triangulate_dlt -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("num_views", [2, 3, 6])
def test_dlt_exact(rng, num_views):
    s = make_scene(rng, num_views=num_views)
    X = triangulate_dlt(s["P"], s["x"])
    assert X.shape == (200, 3)
    assert np.max(np.abs(X - s["X"])) < 1e-8


def test_dlt_far_from_origin(rng):
    """Cameras and points translated far from the world origin: the world normalisation keeps it exact."""
    s = make_scene(rng, num_views=3)
    shift = np.array([1e4, -2e4, 5e3])
    P = s["P"].copy()
    P[:, :, 3] -= np.einsum("vij,j->vi", P[:, :, :3], shift)  # P·(X + shift) = old P·X
    X = triangulate_dlt(P, s["x"])
    assert np.max(np.abs(X - (s["X"] + shift))) < 1e-6


def test_dlt_noise(rng):
    s = make_scene(rng, num_views=3, noise_px=1.0)
    X = triangulate_dlt(s["P"], s["x"])
    err = np.linalg.norm(X - s["X"], axis=1)
    assert np.median(err) < 0.1
    assert np.all(err < 1.0)
    rep = reprojection_errors(s["R"], s["t"], s["K"], X, s["x"])
    assert np.sqrt(np.nanmean(rep**2)) < 1.5


def test_dlt_missing_observations(rng):
    s = make_scene(rng, num_views=4, num_points=50)
    x = s["x"].copy()
    x[0, :10] = np.nan  # seen by 3 views
    x[1:, 10:20] = np.nan  # seen by 1 view: not triangulable
    x[2:, 20:25] = np.nan  # seen by 2 views
    X = triangulate_dlt(s["P"], x)
    assert np.all(np.isnan(X[10:20]))
    keep = np.r_[0:10, 20:50]
    assert np.max(np.abs(X[keep] - s["X"][keep])) < 1e-8


def test_dlt_empty_and_bad_input(rng):
    s = make_scene(rng, num_views=2, num_points=5)
    assert triangulate_dlt(s["P"], np.empty((2, 0, 2))).shape == (0, 3)
    with pytest.raises(ValueError, match="at least 2 views"):
        triangulate_dlt(s["P"][:1], s["x"][:1])
    with pytest.raises(ValueError, match="projections"):
        triangulate_dlt(s["P"][:, :, :3], s["x"])
    with pytest.raises(ValueError, match="points2d"):
        triangulate_dlt(s["P"], s["x"][:1])
    bad = s["x"].copy()
    bad[0, 0, 0] = np.nan  # only one coordinate missing
    with pytest.raises(ValueError, match="partly NaN"):
        triangulate_dlt(s["P"], bad)
    bad[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="infinite"):
        triangulate_dlt(s["P"], bad)
    P = s["P"].copy()
    P[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        triangulate_dlt(P, s["x"])


# --- triangulate_midpoint --------------------------------------------------------------------------------------


def directions_of(s: dict, x: np.ndarray) -> np.ndarray:
    """World-frame ray directions (V, N, 3) of pixels x (V, N, 2)."""
    xh = np.concatenate([x, np.ones((*x.shape[:2], 1))], axis=2)
    d_cam = np.einsum("ij,vnj->vni", np.linalg.inv(K), xh)
    return np.einsum("vji,vnj->vni", s["R"], d_cam)  # Rᵀ·d


def test_midpoint_exact_and_noise(rng):
    s = make_scene(rng, num_views=3)
    X = triangulate_midpoint(s["C"], directions_of(s, s["x"]))
    assert X.shape == (200, 3)
    assert np.max(np.abs(X - s["X"])) < 1e-8
    noisy = make_scene(np.random.default_rng(5), num_views=3, noise_px=1.0)
    Xn = triangulate_midpoint(noisy["C"], directions_of(noisy, noisy["x"]))
    assert np.median(np.linalg.norm(Xn - noisy["X"], axis=1)) < 0.1


def test_midpoint_missing_parallel_and_bad_input(rng):
    s = make_scene(rng, num_views=3, num_points=20)
    d = directions_of(s, s["x"])
    d[1:, :5] = np.nan  # one ray only
    d *= rng.uniform(0.5, 3.0, size=(3, 20, 1))  # lengths do not matter
    d[:, 5] = [0.0, 0.0, 1.0]  # parallel rays
    X = triangulate_midpoint(s["C"], d)
    assert np.all(np.isnan(X[:6]))
    assert np.max(np.abs(X[6:] - s["X"][6:])) < 1e-8
    d[0, 7] = 0.0
    with pytest.raises(ValueError, match="zero length"):
        triangulate_midpoint(s["C"], d)
    with pytest.raises(ValueError, match="directions"):
        triangulate_midpoint(s["C"], d[:2])
    with pytest.raises(ValueError, match="at least 2 views"):
        triangulate_midpoint(s["C"][:1], d[:1])


# --- refine_points ---------------------------------------------------------------------------------------------


def test_refine_points_reduces_error(rng):
    s = make_scene(rng, num_views=4, noise_px=1.0)
    X0 = triangulate_dlt(s["P"], s["x"])
    res = refine_points(s["R"], s["t"], s["K"], X0, s["x"])
    assert isinstance(res, TriangulationResult)
    assert res.points.shape == (200, 3)
    assert res.reprojection_error.shape == res.converged.shape == (200,)
    assert np.all(res.converged)
    assert np.all(res.num_observations == 4)
    assert np.all(res.reprojection_error <= res.initial_reprojection_error + 1e-9)
    assert np.mean(res.reprojection_error) < np.mean(res.initial_reprojection_error)
    rep = reprojection_errors(s["R"], s["t"], s["K"], res.points, s["x"])
    np.testing.assert_allclose(np.sqrt(np.mean(rep**2, axis=0)), res.reprojection_error, rtol=1e-12)


def _least_squares_point(s, x, X0, n):
    """Point n refined on its own observed views of x by scipy's Levenberg–Marquardt: (residual function, result)."""
    views = np.flatnonzero(~np.isnan(x[:, n, 0]))

    def fun(Xn):
        u = np.einsum("vij,vj->vi", s["K"][views], s["R"][views] @ Xn + s["t"][views])
        return (u[:, :2] / u[:, 2:] - x[views, n]).ravel()

    return fun, least_squares(fun, X0[n], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)


def _rms_px(residuals: np.ndarray) -> float:
    """RMS pixel distance of stacked (u, v) residuals."""
    return float(np.sqrt(np.mean(residuals.reshape(-1, 2) ** 2) * 2))


def test_refine_points_matches_least_squares(rng):
    s = make_scene(rng, num_views=3, num_points=12, noise_px=1.0)
    x = s["x"].copy()
    x[0, :4] = np.nan  # some points seen by two views only
    X0 = triangulate_midpoint(s["C"], directions_of(s, x))
    res = refine_points(s["R"], s["t"], s["K"], X0, x, iterations=20)
    assert np.all(res.converged)
    for n in range(12):
        _, ref = _least_squares_point(s, x, X0, n)
        np.testing.assert_allclose(res.points[n], ref.x, atol=1e-7)
        np.testing.assert_allclose(res.reprojection_error[n], _rms_px(ref.fun), rtol=1e-6)


def test_refine_points_with_sparse_visibility_matches_least_squares(rng):
    # An incremental model's batch: many views, each point seen by two to four of them (the kernel walks only the
    # observed entries; a point's steps must not depend on the views it is not seen in).
    s = make_scene(rng, num_views=12, num_points=40, noise_px=1.0)
    x = s["x"].copy()
    for n in range(40):
        hidden = rng.permutation(12)[:12 - int(rng.integers(2, 5))]
        x[hidden, n] = np.nan
    X0 = triangulate_midpoint(s["C"], directions_of(s, x))
    res = refine_points(s["R"], s["t"], s["K"], X0, x, iterations=30)
    assert np.all(res.converged)
    assert res.num_observations.min() == 2 and res.num_observations.max() == 4
    for n in range(40):
        fun, ref = _least_squares_point(s, x, X0, n)
        np.testing.assert_allclose(res.points[n], ref.x, atol=1e-6)
        np.testing.assert_allclose(res.initial_reprojection_error[n], _rms_px(fun(X0[n])), rtol=1e-9)


def test_refine_points_exact_from_perturbed_start(rng):
    s = make_scene(rng, num_views=3)
    X0 = s["X"] + rng.normal(scale=0.05, size=s["X"].shape)
    res = refine_points(s["R"], s["t"], s["K"], X0, s["x"])
    assert np.all(res.converged)
    assert np.max(np.abs(res.points - s["X"])) < 1e-8
    assert np.max(res.reprojection_error) < 1e-8


def test_refine_points_leaves_untriangulable_points(rng):
    s = make_scene(rng, num_views=2, num_points=6)
    x = s["x"].copy()
    x[1, 0] = np.nan  # a single observation
    X0 = s["X"] + 0.01
    X0[1] = np.nan  # no starting point
    res = refine_points(s["R"], s["t"], s["K"], X0, x)
    np.testing.assert_array_equal(res.points[0], X0[0])
    assert np.all(np.isnan(res.points[1]))
    assert not res.converged[0] and not res.converged[1]
    assert np.all(res.converged[2:])
    assert res.num_observations.tolist() == [1, 2, 2, 2, 2, 2]


def test_refine_points_bad_input(rng):
    s = make_scene(rng, num_views=2, num_points=5)
    args = (s["R"], s["t"], s["K"], s["X"], s["x"])
    with pytest.raises(ValueError, match="t must have shape"):
        refine_points(s["R"], s["t"][:1], *args[2:])
    with pytest.raises(ValueError, match="K must have shape"):
        refine_points(s["R"], s["t"], s["K"][0], *args[3:])
    with pytest.raises(ValueError, match="x must have shape"):
        refine_points(*args[:4], s["x"][:, :3])
    with pytest.raises(ValueError, match="max_num_iterations"):
        refine_points(*args, iterations=-1)
    with pytest.raises(ValueError, match="function_tolerance"):
        refine_points(*args, options=PointRefinementOptions(function_tolerance=np.nan))
    with pytest.raises(ValueError, match="initial_damping"):
        PointRefinementOptions(initial_damping=0.0).check()


# --- triangulation_angle, cheirality, reprojection_errors ------------------------------------------------------


def test_triangulation_angle():
    centers = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    X = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, np.sqrt(3.0)], [5.0, 5.0, 5.0], [np.nan, 0.0, 0.0]])
    angle = triangulation_angle(centers, X)
    assert angle.shape == (4,)
    np.testing.assert_allclose(angle[:2], [np.pi / 2, np.pi / 3], atol=1e-14)
    assert np.isnan(angle[3])
    observed = np.ones((3, 4), dtype=bool)
    observed[1, 0] = False  # rays from (−1, 0, 0) and (0, 0, 0) to (0, 0, 1): 45°
    observed[1:, 1] = False  # one view only
    angle = triangulation_angle(centers, X, observed)
    np.testing.assert_allclose(angle[:2], [np.pi / 4, 0.0], atol=1e-14)
    # Brute force over pairs.
    rng = np.random.default_rng(3)
    C, P = rng.normal(size=(5, 3)), rng.normal(size=(30, 3)) * 4
    obs = rng.random((5, 30)) < 0.7
    rays = P[None] - C[:, None]
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    want = np.zeros(30)
    for n in range(30):
        for i in range(5):
            for j in range(i + 1, 5):
                if obs[i, n] and obs[j, n]:
                    want[n] = max(want[n], np.arccos(np.clip(rays[i, n] @ rays[j, n], -1, 1)))
    np.testing.assert_allclose(triangulation_angle(C, P, obs), want, atol=1e-7)
    with pytest.raises(ValueError, match="observed"):
        triangulation_angle(C, P, obs[:, :3])


def test_cheirality_and_reprojection_errors(rng):
    s = make_scene(rng, num_views=2, num_points=10)
    X = s["X"].copy()
    X[0, 2] = -5.0  # behind the first camera
    X[1] = np.nan
    front = cheirality(s["R"], s["t"], X)
    assert front.shape == (2, 10) and front.dtype == bool
    assert not front[0, 0] and not front[:, 1].any() and front[:, 2:].all()
    depth = np.einsum("vij,nj->vni", s["R"], X)[..., 2] + s["t"][:, None, 2]
    np.testing.assert_array_equal(front, depth > 0)
    x = s["x"].copy()
    x[1, 3] = np.nan
    err = reprojection_errors(s["R"], s["t"], s["K"], s["X"], x)
    assert err.shape == (2, 10)
    assert np.isnan(err[1, 3]) and np.nanmax(err) < 1e-9
    shifted = reprojection_errors(s["R"], s["t"], s["K"], s["X"], s["x"] + [3.0, 4.0])
    np.testing.assert_allclose(shifted, 5.0, rtol=1e-9)
    with pytest.raises(ValueError, match="X must have shape"):
        cheirality(s["R"], s["t"], X[:, :2])
    with pytest.raises(ValueError, match="R must have shape"):
        cheirality(s["R"][0], s["t"], X)


def test_largest_ray_angles_against_every_pair():
    """Each point's widest pair of rays by brute force over all its pairs (some points seen from one centre
    several times, so that cosines tie), the points shuffled among the observations."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(200, 3)) * 4
    lengths = rng.integers(0, 9, 200)
    point_of = np.repeat(np.arange(200), lengths)
    rng.shuffle(point_of)
    centers = rng.normal(size=(point_of.size, 3)) * 10
    centers[::3] = centers[0]  # repeated centres: equal rays
    got = largest_ray_angles(centers, X, point_of)
    for p in range(200):
        rays = X[p] - centers[point_of == p]
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        want = max((np.arccos(np.clip(a @ b, -1, 1)) for a, b in combinations(rays, 2)), default=0.0)
        assert got[p] == pytest.approx(want, abs=1e-7), p
    assert np.all(got[lengths < 2] == 0.0)
