"""Property tests (hypothesis) of the camera models: for every model in CAMERA_MODELS and random parameters within
their valid ranges, projection agrees with the model's formula written out here, unprojection inverts it, and the
analytic Jacobians agree with central finite differences.

Valid ranges: focal lengths 100–3000 px, principal point anywhere in a 2000-px image, radial k1 in ±0.3, k2 in
±0.1, tangential in ±0.01, and points with |x/z|, |y/z| ≤ 0.5 (r² ≤ 0.5), where every such distortion is
invertible (d(r·d(r))/dr ≥ 1 − 0.45 − 0.125 > 0).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from raybundle.camera import CAMERA_MODELS, Camera, img_from_cam, unproject

MODELS = sorted(CAMERA_MODELS)
EXAMPLES = settings(max_examples=40)

RANGES = {
    "f": (100.0, 3000.0), "fx": (100.0, 3000.0), "fy": (100.0, 3000.0),
    "cx": (0.0, 2000.0), "cy": (0.0, 2000.0),
    "k": (-0.3, 0.3), "k1": (-0.3, 0.3), "k2": (-0.1, 0.1),
    "p1": (-0.01, 0.01), "p2": (-0.01, 0.01),
}


@st.composite
def cameras(draw) -> Camera:
    model = draw(st.sampled_from(MODELS))
    names = CAMERA_MODELS[model].param_names
    params = [draw(st.floats(*RANGES[n], allow_nan=False, allow_infinity=False)) for n in names]
    return Camera(model, np.array(params), 2000, 2000)


@st.composite
def points(draw, n: int = 6) -> np.ndarray:
    """(n, 3) camera-frame points with |x/z|, |y/z| ≤ 0.5 and depth 0.5–50."""
    xy = draw(st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), min_size=n, max_size=n))
    z = draw(st.lists(st.floats(0.5, 50.0), min_size=n, max_size=n))
    xy, z = np.array(xy), np.array(z)
    return np.column_stack([xy * z[:, None], z])


def general_params(camera: Camera) -> tuple[float, ...]:
    """fx, fy, cx, cy, k1, k2, p1, p2 of each model, from COLMAP's models.h (and BAL's f, k1, k2 at centre 0)."""
    p = dict(zip(CAMERA_MODELS[camera.model].param_names, camera.params, strict=True))
    f = p.get("f")
    return (p.get("fx", f), p.get("fy", f), p.get("cx", 0.0), p.get("cy", 0.0),
            p.get("k1", p.get("k", 0.0)), p.get("k2", 0.0), p.get("p1", 0.0), p.get("p2", 0.0))


def formula(camera: Camera, pts: np.ndarray) -> np.ndarray:
    """COLMAP's OPENCV projection, written out: radial 1 + k1 r² + k2 r⁴, then tangential, then K."""
    fx, fy, cx, cy, k1, k2, p1, p2 = general_params(camera)
    x, y = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([fx * xd + cx, fy * yd + cy])


@EXAMPLES
@given(cameras(), points())
def test_projection_matches_the_written_out_formula(camera, pts):
    proj = img_from_cam(camera, pts)
    np.testing.assert_allclose(proj.uv, formula(camera, pts), rtol=1e-13, atol=1e-9)
    # A ray's points share one pixel.
    np.testing.assert_allclose(img_from_cam(camera, 3.7 * pts).uv, proj.uv, rtol=1e-13, atol=1e-9)


@EXAMPLES
@given(cameras(), points())
def test_unproject_inverts_projection(camera, pts):
    uv = img_from_cam(camera, pts).uv
    xy = unproject(camera, uv)
    np.testing.assert_allclose(xy, pts[:, :2] / pts[:, 2:], rtol=0, atol=1e-11)
    # and the other way: the unprojected ray reprojects onto the pixel
    back = img_from_cam(camera, np.column_stack([xy, np.ones(len(xy))])).uv
    np.testing.assert_allclose(back, uv, rtol=0, atol=1e-8)


def _central_difference(fun, x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(2, len(x)) derivative of fun: R^k -> R^2 by central differences."""
    cols = []
    for k, h in enumerate(steps):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=1)


def _assert_jacobian(analytic: np.ndarray, numeric: np.ndarray) -> None:
    scale = max(1.0, float(np.abs(numeric).max()))
    assert np.abs(analytic - numeric).max() <= 1e-6 * scale, (analytic, numeric)


@EXAMPLES
@given(cameras(), points(n=3))
def test_point_jacobian_matches_finite_differences(camera, pts):
    proj = img_from_cam(camera, pts)
    for n, p in enumerate(pts):
        numeric = _central_difference(lambda q: img_from_cam(camera, q[None]).uv[0], p,
                                      np.full(3, 1e-5 * np.linalg.norm(p)))
        _assert_jacobian(proj.d_uv_d_point[n], numeric)


@EXAMPLES
@given(cameras(), points(n=3))
def test_param_jacobian_matches_finite_differences(camera, pts):
    proj = img_from_cam(camera, pts)
    assert proj.d_uv_d_params.shape == (len(pts), 2, len(camera.params))
    steps = 1e-6 * np.maximum(1.0, np.abs(camera.params))
    for n, p in enumerate(pts):
        numeric = _central_difference(lambda q, p=p: img_from_cam(Camera(camera.model, q), p[None]).uv[0],
                                      camera.params, steps)
        _assert_jacobian(proj.d_uv_d_params[n], numeric)
