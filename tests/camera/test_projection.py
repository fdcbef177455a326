"""Tests for raybundle.camera.projection: img_from_cam (with Jacobians) and unproject, for every camera model.

Correctness is checked three ways: against COLMAP's per-model formulas re-implemented here in numpy, against
BAL's own formula in BAL's raw (−z, y-up) camera frame, and (when installed) against pycolmap itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from raybundle.camera import (
    CAMERA_MODELS,
    Projection,
    get_camera_model,
    img_from_cam,
    project_general,
    unproject,
)
from raybundle.camera.camera import Camera

MODELS = sorted(CAMERA_MODELS)
COLMAP_MODELS = [m for m in MODELS if CAMERA_MODELS[m].colmap_id >= 0]
WIDTH, HEIGHT = 1280, 960


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(31337)


def random_params(rng: np.random.Generator, name: str) -> np.ndarray:
    """Realistic parameters: focal 500-1000 px, principal point near the image centre, small distortion."""
    draw = {
        "f": lambda: rng.uniform(500.0, 1000.0),
        "fx": lambda: rng.uniform(500.0, 1000.0),
        "fy": lambda: rng.uniform(500.0, 1000.0),
        "cx": lambda: 0.5 * (WIDTH - 1) + rng.normal(scale=10.0),
        "cy": lambda: 0.5 * (HEIGHT - 1) + rng.normal(scale=10.0),
        "k": lambda: rng.uniform(-0.1, 0.1),
        "k1": lambda: rng.uniform(-0.1, 0.1),
        "k2": lambda: rng.uniform(-0.01, 0.01),
        "p1": lambda: rng.uniform(-1e-3, 1e-3),
        "p2": lambda: rng.uniform(-1e-3, 1e-3),
    }
    return np.array([draw[p]() for p in get_camera_model(name).param_names])


def random_camera(rng: np.random.Generator, name: str) -> Camera:
    return Camera(name, random_params(rng, name), WIDTH, HEIGHT)


def random_points(rng: np.random.Generator, n: int, max_xy: float = 0.6) -> np.ndarray:
    """Camera-frame points (n, 3) in front of the camera, |X/Z|, |Y/Z| <= max_xy, depth 1-10."""
    z = rng.uniform(1.0, 10.0, size=n)
    xy = rng.uniform(-max_xy, max_xy, size=(n, 2))
    return np.column_stack([xy * z[:, None], z])


# ---------------------------------------------------------------- reference implementations

# COLMAP (src/colmap/sensor/models.h): each model's ImgFromCam is u = X/Z, v = Y/Z, then Distortion adds
# (du, dv), then the focal lengths and principal point; these are its per-model formulas, transcribed.


def _colmap_simple_pinhole(params, u, v):
    f, cx, cy = params
    return f * u + cx, f * v + cy


def _colmap_pinhole(params, u, v):
    fx, fy, cx, cy = params
    return fx * u + cx, fy * v + cy


def _colmap_simple_radial(params, u, v):
    f, cx, cy, k = params
    r2 = u * u + v * v
    radial = k * r2
    du, dv = u * radial, v * radial
    return f * (u + du) + cx, f * (v + dv) + cy


def _colmap_radial(params, u, v):
    f, cx, cy, k1, k2 = params
    r2 = u * u + v * v
    radial = k1 * r2 + k2 * r2 * r2
    du, dv = u * radial, v * radial
    return f * (u + du) + cx, f * (v + dv) + cy


def _colmap_opencv(params, u, v):
    fx, fy, cx, cy, k1, k2, p1, p2 = params
    u2, v2, uv = u * u, v * v, u * v
    r2 = u2 + v2
    radial = k1 * r2 + k2 * r2 * r2
    du = u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2)
    dv = v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2)
    return fx * (u + du) + cx, fy * (v + dv) + cy


COLMAP_FORMULAS = {
    "SIMPLE_PINHOLE": _colmap_simple_pinhole,
    "PINHOLE": _colmap_pinhole,
    "SIMPLE_RADIAL": _colmap_simple_radial,
    "RADIAL": _colmap_radial,
    "OPENCV": _colmap_opencv,
}


def colmap_img_from_cam(name: str, params: np.ndarray, points: np.ndarray) -> np.ndarray:
    u, v = points[:, 0] / points[:, 2], points[:, 1] / points[:, 2]
    return np.column_stack(COLMAP_FORMULAS[name](params, u, v))


def bal_project(params: np.ndarray, R_bal: np.ndarray, t_bal: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Snavely's BAL formula: P = R·X + t, p = −P[:2]/P[2], p' = f·(1 + k1·‖p‖² + k2·‖p‖⁴)·p."""
    f, k1, k2 = params
    P = X @ R_bal.T + t_bal
    p = -P[:, :2] / P[:, 2:3]
    r2 = np.sum(p * p, axis=1, keepdims=True)
    return f * (1.0 + k1 * r2 + k2 * r2 * r2) * p


# ---------------------------------------------------------------- finite differences


def rel_err(fd: np.ndarray, analytic: np.ndarray) -> float:
    """Largest error relative to each Jacobian column's largest entry (over points and rows)."""
    scale = np.max(np.abs(analytic), axis=(0, 1))
    assert np.all(scale > 0), "a Jacobian column is identically zero"
    return float(np.max(np.max(np.abs(fd - analytic), axis=(0, 1)) / scale))


def fd_d_point(camera: Camera, points: np.ndarray) -> np.ndarray:
    out = np.empty((len(points), 2, 3))
    for i in range(3):
        h = 1e-5 * np.maximum(1.0, np.abs(points[:, i]))
        plus, minus = points.copy(), points.copy()
        plus[:, i] += h
        minus[:, i] -= h
        out[:, :, i] = (img_from_cam(camera, plus).uv - img_from_cam(camera, minus).uv) / (2.0 * h[:, None])
    return out


def fd_d_params(camera: Camera, points: np.ndarray) -> np.ndarray:
    k = camera.params.shape[0]
    out = np.empty((len(points), 2, k))
    for i in range(k):
        h = 1e-6 * max(1.0, abs(camera.params[i]))
        plus, minus = camera.params.copy(), camera.params.copy()
        plus[i] += h
        minus[i] -= h
        uv_plus = img_from_cam(Camera(camera.model, plus), points).uv
        uv_minus = img_from_cam(Camera(camera.model, minus), points).uv
        out[:, :, i] = (uv_plus - uv_minus) / (2.0 * h)
    return out


@pytest.mark.parametrize("name", MODELS)
def test_d_uv_d_point_matches_finite_differences(name, rng):
    for _ in range(3):
        camera = random_camera(rng, name)
        points = random_points(rng, 50)
        analytic = img_from_cam(camera, points).d_uv_d_point
        assert rel_err(fd_d_point(camera, points), analytic) < 1e-6


@pytest.mark.parametrize("name", MODELS)
def test_d_uv_d_params_matches_finite_differences(name, rng):
    for _ in range(3):
        camera = random_camera(rng, name)
        points = random_points(rng, 50)
        analytic = img_from_cam(camera, points).d_uv_d_params
        assert rel_err(fd_d_params(camera, points), analytic) < 1e-6


@pytest.mark.parametrize("name", MODELS)
def test_jacobians_behind_camera_match_finite_differences(name, rng):
    # The formula is defined for any z != 0; the Jacobians must agree with it there too.
    camera = random_camera(rng, name)
    points = random_points(rng, 20) * np.array([1.0, 1.0, -1.0])
    proj = img_from_cam(camera, points)
    assert rel_err(fd_d_point(camera, points), proj.d_uv_d_point) < 1e-6
    assert rel_err(fd_d_params(camera, points), proj.d_uv_d_params) < 1e-6


# ---------------------------------------------------------------- correctness of uv


@pytest.mark.parametrize("name", COLMAP_MODELS)
def test_matches_colmap_formulas(name, rng):
    for _ in range(3):
        camera = random_camera(rng, name)
        points = random_points(rng, 100)
        want = colmap_img_from_cam(name, camera.params, points)
        np.testing.assert_allclose(img_from_cam(camera, points).uv, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", COLMAP_MODELS)
def test_matches_pycolmap(name, rng):
    import pycolmap
    camera = random_camera(rng, name)
    points = random_points(rng, 100)
    ref = pycolmap.Camera(model=name, width=WIDTH, height=HEIGHT, params=camera.params)
    want = np.asarray(ref.img_from_cam(points))
    uv = img_from_cam(camera, points).uv
    np.testing.assert_allclose(uv, want, rtol=0, atol=1e-8)
    want_xy = np.asarray(ref.cam_from_img(uv))
    np.testing.assert_allclose(unproject(camera, uv), want_xy, rtol=0, atol=1e-8)


def test_bal_matches_raw_bal_formula(rng):
    F = np.diag([1.0, -1.0, -1.0])
    for _ in range(5):
        params = random_params(rng, "BAL")
        R_bal = Rotation.random(random_state=rng).as_matrix()
        t_bal = rng.normal(scale=2.0, size=3)
        # world points in front of the BAL camera, i.e. at negative z in BAL's camera frame
        P_bal = random_points(rng, 100) * np.array([1.0, 1.0, -1.0])
        X = (P_bal - t_bal) @ R_bal  # R_balᵀ (P − t), row-stacked
        want = bal_project(params, R_bal, t_bal, X)
        R, t = F @ R_bal, F @ t_bal
        P_ours = X @ R.T + t
        assert np.all(P_ours[:, 2] > 0)
        uv = img_from_cam(Camera("BAL", params), P_ours).uv
        np.testing.assert_allclose(uv, want * np.array([1.0, -1.0]), rtol=0, atol=1e-9)


def test_bal_is_radial_with_zero_principal_point(rng):
    bal = random_camera(rng, "BAL")
    f, k1, k2 = bal.params
    radial = Camera("RADIAL", [f, 0.0, 0.0, k1, k2])
    points = random_points(rng, 50)
    a, b = img_from_cam(bal, points), img_from_cam(radial, points)
    np.testing.assert_allclose(a.uv, b.uv, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.d_uv_d_point, b.d_uv_d_point, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.d_uv_d_params, b.d_uv_d_params[:, :, [0, 3, 4]], rtol=0, atol=1e-12)


def test_principal_point_maps_to_centre():
    camera = Camera("OPENCV", [700.0, 710.0, 640.0, 480.0, 0.1, 0.01, 1e-3, -1e-3])
    uv = img_from_cam(camera, [[0.0, 0.0, 3.0]]).uv
    np.testing.assert_allclose(uv, [[640.0, 480.0]], atol=1e-12)


# ---------------------------------------------------------------- shapes and bad input


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("n", [0, 1, 100])
def test_img_from_cam_shapes(name, n, rng):
    camera = random_camera(rng, name)
    k = camera.params.shape[0]
    proj = img_from_cam(camera, random_points(rng, n))
    assert isinstance(proj, Projection)
    assert proj.uv.shape == (n, 2)
    assert proj.d_uv_d_point.shape == (n, 2, 3)
    assert proj.d_uv_d_params.shape == (n, 2, k)
    for a in (proj.uv, proj.d_uv_d_point, proj.d_uv_d_params):
        assert a.dtype == np.float64
        assert np.all(np.isfinite(a))


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("n", [0, 1, 100])
def test_unproject_shapes(name, n, rng):
    camera = random_camera(rng, name)
    xy = unproject(camera, rng.uniform(0.0, 960.0, size=(n, 2)))
    assert xy.shape == (n, 2)
    assert xy.dtype == np.float64


def test_accepts_lists_and_non_contiguous_input(rng):
    camera = random_camera(rng, "OPENCV")
    points = random_points(rng, 10)
    want = img_from_cam(camera, points).uv
    np.testing.assert_array_equal(img_from_cam(camera, points.tolist()).uv, want)
    wide = np.zeros((10, 6))
    wide[:, ::2] = points
    np.testing.assert_array_equal(img_from_cam(camera, wide[:, ::2]).uv, want)
    np.testing.assert_array_equal(img_from_cam(camera, np.asfortranarray(points)).uv, want)


def test_inputs_are_not_mutated(rng):
    camera = random_camera(rng, "OPENCV")
    params = camera.params.copy()
    points = random_points(rng, 10)
    points_copy = points.copy()
    uv = img_from_cam(camera, points).uv
    uv_copy = uv.copy()
    unproject(camera, uv)
    np.testing.assert_array_equal(points, points_copy)
    np.testing.assert_array_equal(uv, uv_copy)
    np.testing.assert_array_equal(camera.params, params)


@pytest.mark.parametrize("bad", [np.zeros((5, 2)), np.zeros((5, 4)), np.zeros(3), np.zeros((2, 5, 3))])
def test_img_from_cam_bad_shape(bad, rng):
    with pytest.raises(ValueError, match="points_cam must have shape"):
        img_from_cam(random_camera(rng, "PINHOLE"), bad)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_img_from_cam_non_finite(value, rng):
    points = random_points(rng, 5)
    points[3, 1] = value
    with pytest.raises(ValueError, match="points_cam has a non-finite value"):
        img_from_cam(random_camera(rng, "OPENCV"), points)


@pytest.mark.parametrize("bad", [np.zeros((5, 3)), np.zeros((5, 1)), np.zeros(2), np.zeros((1, 5, 2))])
def test_unproject_bad_shape(bad, rng):
    with pytest.raises(ValueError, match="uv must have shape"):
        unproject(random_camera(rng, "PINHOLE"), bad)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_unproject_non_finite(value, rng):
    uv = np.full((4, 2), 100.0)
    uv[2, 0] = value
    with pytest.raises(ValueError, match="uv has a non-finite value"):
        unproject(random_camera(rng, "OPENCV"), uv)


@pytest.mark.parametrize("name", MODELS)
def test_zero_depth_projects_to_nan(name, rng):
    camera = random_camera(rng, name)
    points = random_points(rng, 6)
    points[[0, 3], 2] = 0.0
    uv = img_from_cam(camera, points).uv
    assert np.all(np.isnan(uv[[0, 3]]))
    good = [1, 2, 4, 5]
    assert np.all(np.isfinite(uv[good]))
    np.testing.assert_array_equal(uv[good], img_from_cam(camera, points[good]).uv)


def test_zero_depth_jacobians_are_nan(rng):
    camera = random_camera(rng, "OPENCV")
    points = random_points(rng, 3)
    points[1, 2] = 0.0
    proj = img_from_cam(camera, points)
    assert np.all(np.isnan(proj.d_uv_d_point[1]))
    assert np.all(np.isnan(proj.d_uv_d_params[1]))


# ---------------------------------------------------------------- unproject


@pytest.mark.parametrize("name", MODELS)
def test_unproject_inverts_img_from_cam(name, rng):
    for _ in range(3):
        camera = random_camera(rng, name)
        points = random_points(rng, 200)
        xy = unproject(camera, img_from_cam(camera, points).uv)
        np.testing.assert_allclose(xy, points[:, :2] / points[:, 2:], rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", MODELS)
def test_unproject_result_reprojects(name, rng):
    camera = random_camera(rng, name)
    g = get_camera_model(name).expand @ camera.params  # fx, fy, cx, cy, ...
    # pixels within the region where the distortion is invertible (|x|, |y| <= 0.6 before distortion)
    uv = g[2:4] + g[0:2] * rng.uniform(-0.6, 0.6, size=(100, 2))
    xy = unproject(camera, uv)
    rays = np.column_stack([xy, np.ones(len(xy))])
    np.testing.assert_allclose(img_from_cam(camera, rays).uv, uv, rtol=0, atol=1e-7)


# ---------------------------------------------------------------- project_general (per-point general params)


def general_params(camera: Camera) -> np.ndarray:
    return get_camera_model(camera.model).expand @ camera.params


@pytest.mark.parametrize("n", [0, 1, 100])
def test_project_general_shapes(n, rng):
    uv = project_general(np.tile(general_params(random_camera(rng, "OPENCV")), (n, 1)), random_points(rng, n))
    assert uv.shape == (n, 2)
    assert uv.dtype == np.float64


def test_project_general_matches_per_camera_projection(rng):
    cameras = [random_camera(rng, name) for name in MODELS for _ in range(5)]
    points = random_points(rng, len(cameras))
    general = np.array([general_params(c) for c in cameras])
    uv = project_general(general, points)
    want = np.array([img_from_cam(c, p[None]).uv[0] for c, p in zip(cameras, points, strict=True)])
    np.testing.assert_allclose(uv, want, rtol=0, atol=1e-9)
    for i, c in enumerate(cameras):
        if c.model in COLMAP_FORMULAS:
            np.testing.assert_allclose(uv[i], colmap_img_from_cam(c.model, c.params, points[i][None])[0], atol=1e-9)


def test_project_general_zero_depth_is_nan(rng):
    general = np.tile(general_params(random_camera(rng, "OPENCV")), (4, 1))
    points = random_points(rng, 4)
    points[2, 2] = 0.0
    uv = project_general(general, points)
    assert np.all(np.isnan(uv[2]))
    assert np.all(np.isfinite(uv[[0, 1, 3]]))


@pytest.mark.parametrize(
    ("general_shape", "points_shape", "match"),
    [
        ((5, 8), (5, 2), "points_cam must have shape"),
        ((5, 8), (5,), "points_cam must have shape"),
        ((4, 8), (5, 3), "general must have shape"),
        ((5, 7), (5, 3), "general must have shape"),
        ((8,), (5, 3), "general must have shape"),
    ],
)
def test_project_general_bad_shapes(general_shape, points_shape, match):
    with pytest.raises(ValueError, match=match):
        project_general(np.ones(general_shape), np.ones(points_shape))


def test_project_general_non_finite(rng):
    general = np.tile(general_params(random_camera(rng, "OPENCV")), (3, 1))
    points = random_points(rng, 3)
    bad_points = points.copy()
    bad_points[1, 0] = np.nan
    with pytest.raises(ValueError, match="points_cam has a non-finite value"):
        project_general(general, bad_points)
    general[2, 4] = np.inf
    with pytest.raises(ValueError, match="general has a non-finite value"):
        project_general(general, points)
