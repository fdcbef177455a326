"""Tests for raybundle.geometry.pnp: linear PnP, P3P and pose refinement on seeded synthetic scenes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from raybundle.camera import img_from_cam, unproject
from raybundle.camera.camera import Camera
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.pnp import (
    Pose,
    PoseRefinement,
    PoseRefinementOptions,
    ResectionOptions,
    p3p,
    pnp_dlt,
    refine_pose,
)
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import angle_between, matrix_to_rotvec, random_rotation, rotvec_to_matrix

WIDTH, HEIGHT, FOCAL = 640, 480, 800.0
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2


def make_scene(rng: np.random.Generator, num_points: int = 50, noise_px: float = 0.0, camera: Camera | None = None):
    """Random pose; points at depth 4–10 inside the image of ``camera`` (default SIMPLE_PINHOLE, f = 800)."""
    camera = camera or Camera("SIMPLE_PINHOLE", np.array([FOCAL, CX, CY]), WIDTH, HEIGHT)
    R = random_rotation(rng)
    t = -R @ rng.normal(scale=2.0, size=3)
    uv = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(num_points, 2))
    xy = unproject(camera, uv)
    pc = rng.uniform(4.0, 10.0, size=num_points)[:, None] * np.column_stack([xy, np.ones(num_points)])
    X = (pc - t) @ R  # Rᵀ·(pc − t), row-stacked
    obs = img_from_cam(camera, pc).uv
    obs = obs + rng.normal(scale=noise_px, size=obs.shape) if noise_px else obs
    return {"R": R, "t": t, "X": X, "uv": obs, "camera": camera}


def perturb(rng: np.random.Generator, R: np.ndarray, t: np.ndarray, degrees: float = 5.0, frac: float = 0.1):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return rotvec_to_matrix(np.deg2rad(degrees) * axis) @ R, t + frac * np.linalg.norm(t) * direction


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(2024)


def normalised(s: dict) -> np.ndarray:
    return unproject(s["camera"], s["uv"])


# --- pnp_dlt ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("num_points", [6, 7, 100])
def test_pnp_dlt_exact(rng, num_points):
    s = make_scene(rng, num_points)
    pose = pnp_dlt(s["X"], normalised(s))
    assert isinstance(pose, Pose)
    R, t = pose  # unpacks as a pair
    assert R.shape == (3, 3) and t.shape == (3,)
    np.testing.assert_allclose(R, s["R"], atol=1e-8)
    np.testing.assert_allclose(t, s["t"], atol=1e-8)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    np.testing.assert_allclose(pose.center, -s["R"].T @ s["t"], atol=1e-7)
    assert isinstance(pose.to_rigid(), Rigid3)


def test_pnp_dlt_noise(rng):
    s = make_scene(rng, 100, noise_px=1.0)
    R, t = pnp_dlt(s["X"], normalised(s))
    assert np.rad2deg(angle_between(R, s["R"])) < 1.0
    assert np.linalg.norm(t - s["t"]) < 0.1 * np.linalg.norm(s["t"])
    assert np.all((s["X"] @ R.T + t)[:, 2] > 0)


def test_pnp_dlt_bad_input(rng):
    s = make_scene(rng, 20)
    x = normalised(s)
    with pytest.raises(ValueError, match="at least 6"):
        pnp_dlt(s["X"][:5], x[:5])
    with pytest.raises(ValueError, match="points2d must have shape"):
        pnp_dlt(s["X"], x[:10])
    with pytest.raises(ValueError, match="points3d must have shape"):
        pnp_dlt(s["X"][:, :2], x)
    bad = s["X"].copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        pnp_dlt(bad, x)
    planar = s["X"].copy()
    planar[:, 2] = 1.0
    with pytest.raises(DegenerateConfigurationError, match="coplanar"):
        pnp_dlt(planar, x)
    with pytest.raises(ValueError, match="degeneracy_tolerance"):
        pnp_dlt(s["X"], x, ResectionOptions(degeneracy_tolerance=np.inf))


# --- p3p -------------------------------------------------------------------------------------------------------


def pose_error(pose: Pose, R: np.ndarray, t: np.ndarray) -> float:
    return max(float(np.max(np.abs(pose.R - R))), float(np.linalg.norm(pose.t - t) / max(1.0, np.linalg.norm(t))))


def test_p3p_random_trials():
    rng = np.random.default_rng(99)
    found, counts = 0, []
    for _ in range(100):
        s = make_scene(rng, 3)
        pc = s["X"] @ s["R"].T + s["t"]
        bearings = pc / np.linalg.norm(pc, axis=1, keepdims=True)
        poses = p3p(s["X"], bearings)
        counts.append(len(poses))
        assert len(poses) <= 4
        for pose in poses:  # every solution maps each point onto its ray, in front
            q = s["X"] @ pose.R.T + pose.t
            assert np.all(np.einsum("ij,ij->i", q, bearings) > 0)
            np.testing.assert_allclose(np.cross(q / np.linalg.norm(q, axis=1, keepdims=True), bearings), 0.0,
                                       atol=1e-7)
            np.testing.assert_allclose(pose.R @ pose.R.T, np.eye(3), atol=1e-12)
        found += min(pose_error(p, s["R"], s["t"]) for p in poses) < 1e-8
    assert found >= 99
    assert max(counts) >= 2  # multiple solutions do occur


def test_p3p_unnormalised_bearings_and_exact_geometry():
    R = rotvec_to_matrix([0.1, -0.2, 0.3])
    t = np.array([0.2, -0.1, 5.0])
    X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.0, 1.0, -0.5]])
    pc = X @ R.T + t
    poses = p3p(X, pc * [[2.0], [0.5], [3.0]])
    assert min(pose_error(p, R, t) for p in poses) < 1e-10


def test_p3p_bad_input():
    X = np.array([[0.0, 0.0, 5.0], [1.0, 0.0, 6.0], [0.0, 1.0, 7.0]])
    y = X / np.linalg.norm(X, axis=1, keepdims=True)
    with pytest.raises(ValueError, match="points3d must have shape"):
        p3p(X[:2], y)
    with pytest.raises(ValueError, match="bearings must have shape"):
        p3p(X, y[:, :2])
    with pytest.raises(ValueError, match="non-finite"):
        p3p(X, np.where(np.eye(3, dtype=bool), np.nan, y))
    with pytest.raises(ValueError, match="zero length"):
        p3p(X, np.vstack([y[:2], np.zeros(3)]))
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        p3p(np.array([[0.0, 0.0, 5.0], [1.0, 1.0, 6.0], [2.0, 2.0, 7.0]]), y)
    with pytest.raises(DegenerateConfigurationError, match="parallel"):
        p3p(X, np.vstack([y[0], y[0], y[2]]))


# --- refine_pose -----------------------------------------------------------------------------------------------


def test_refine_pose_converges_on_exact_data(rng):
    s = make_scene(rng, 30)
    R0, t0 = perturb(rng, s["R"], s["t"])
    res = refine_pose(R0, t0, s["X"], s["uv"], s["camera"])
    assert isinstance(res, PoseRefinement)
    assert res.converged and res.focal is None and res.camera is s["camera"]
    assert res.initial_rms_px > 10.0
    assert res.rms_px < 1e-8
    assert angle_between(res.R, s["R"]) < 1e-9
    np.testing.assert_allclose(res.t, s["t"], atol=1e-8)
    assert 1 <= res.iterations <= 20
    assert isinstance(res.pose, Pose)


def test_refine_pose_with_noise_matches_least_squares(rng):
    s = make_scene(rng, 60, noise_px=1.0)
    R0, t0 = perturb(rng, s["R"], s["t"], degrees=2.0, frac=0.05)
    res = refine_pose(R0, t0, s["X"], s["uv"], s["camera"])
    assert res.converged
    assert res.rms_px < res.initial_rms_px
    assert 0.8 < res.rms_px < 1.7  # ≈ √2 px for 1 px per coordinate
    # Reference: scipy's LM on (rotation vector, t).
    f = s["camera"].params[0]

    def fun(p):
        pc = s["X"] @ rotvec_to_matrix(p[:3]).T + p[3:]
        return (f * pc[:, :2] / pc[:, 2:] + [CX, CY] - s["uv"]).ravel()

    ref = least_squares(fun, np.concatenate([matrix_to_rotvec(R0), t0]), method="lm", xtol=1e-15, ftol=1e-15)
    assert angle_between(res.R, rotvec_to_matrix(ref.x[:3])) < 1e-8
    np.testing.assert_allclose(res.t, ref.x[3:], atol=1e-7)
    np.testing.assert_allclose(res.rms_px, np.sqrt(np.mean(ref.fun.reshape(-1, 2) ** 2) * 2), rtol=1e-8)


@pytest.mark.parametrize(
    "camera",
    [
        Camera("SIMPLE_PINHOLE", np.array([FOCAL, CX, CY]), WIDTH, HEIGHT),
        Camera("PINHOLE", np.array([FOCAL, 1.02 * FOCAL, CX, CY]), WIDTH, HEIGHT),
        Camera("SIMPLE_RADIAL", np.array([FOCAL, CX, CY, -0.05]), WIDTH, HEIGHT),
    ],
    ids=lambda c: c.model,
)
def test_refine_focal_recovers_focal(rng, camera):
    s = make_scene(rng, 60, camera=camera)
    params = camera.params.copy()
    n_focal = 2 if camera.model == "PINHOLE" else 1
    params[:n_focal] *= 1.05
    start = Camera(camera.model, params, WIDTH, HEIGHT)
    R0, t0 = perturb(rng, s["R"], s["t"], degrees=2.0, frac=0.05)
    res = refine_pose(R0, t0, s["X"], s["uv"], start, refine_focal=True, iterations=50)
    assert res.converged
    np.testing.assert_allclose(res.focal, camera.params[0], rtol=1e-8)
    np.testing.assert_allclose(res.camera.params, camera.params, rtol=1e-8)
    assert angle_between(res.R, s["R"]) < 1e-8
    np.testing.assert_allclose(res.t, s["t"], atol=1e-7)
    assert res.rms_px < 1e-6
    # Without refine_focal, the wrong focal leaves a visible error.
    fixed = refine_pose(R0, t0, s["X"], s["uv"], start)
    assert fixed.rms_px > 0.1


def test_refine_pose_bad_input(rng):
    s = make_scene(rng, 10)
    args = (s["R"], s["t"], s["X"], s["uv"], s["camera"])
    with pytest.raises(ValueError, match="at least 3"):
        refine_pose(s["R"], s["t"], s["X"][:2], s["uv"][:2], s["camera"])
    with pytest.raises(ValueError, match="at least 4"):
        refine_pose(s["R"], s["t"], s["X"][:3], s["uv"][:3], s["camera"], refine_focal=True)
    with pytest.raises(ValueError, match="points2d must have shape"):
        refine_pose(*args[:3], s["uv"][:5], s["camera"])
    with pytest.raises(ValueError, match="orthonormal"):
        refine_pose(2.0 * s["R"], *args[1:])
    bad = s["uv"].copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        refine_pose(*args[:3], bad, s["camera"])
    with pytest.raises(ValueError, match="max_num_iterations"):
        refine_pose(*args, iterations=-2)
    with pytest.raises(ValueError, match="initial_damping"):
        refine_pose(*args, options=PoseRefinementOptions(initial_damping=0.0))
    bal = Camera("BAL", np.array([0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="focal length must be positive"):
        refine_pose(*args[:4], bal, refine_focal=True)


def test_refine_pose_zero_iterations_keeps_start(rng):
    s = make_scene(rng, 10)
    R0, t0 = perturb(rng, s["R"], s["t"])
    res = refine_pose(R0, t0, s["X"], s["uv"], s["camera"], iterations=0)
    np.testing.assert_array_equal(res.R, R0)
    np.testing.assert_array_equal(res.t, t0)
    assert res.iterations == 0 and not res.converged
    assert res.rms_px == res.initial_rms_px


def test_matches_opencv_solvepnp(rng):
    import cv2
    s = make_scene(rng, 60, noise_px=1.0)
    Kmat = np.array([[FOCAL, 0.0, CX], [0.0, FOCAL, CY], [0.0, 0.0, 1.0]])
    ok, rvec, tvec = cv2.solvePnP(s["X"], s["uv"], Kmat, None, flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    R0, t0 = pnp_dlt(s["X"], normalised(s))
    res = refine_pose(R0, t0, s["X"], s["uv"], s["camera"])
    assert angle_between(res.R, rotvec_to_matrix(rvec.ravel())) < 1e-5
    np.testing.assert_allclose(res.t, tvec.ravel(), atol=1e-4)
