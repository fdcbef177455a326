"""Tests for raybundle.geometry.triangulation.triangulate_points: calibrated views with camera models."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.camera import img_from_cam
from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.geometry.triangulation import (
    PointRefinementOptions,
    TriangulatedPoints,
    TriangulationResult,
    triangulate_points,
)

WIDTH, HEIGHT, FOCAL = 640, 480, 800.0
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2
PINHOLE = Camera("PINHOLE", np.array([FOCAL, 1.02 * FOCAL, CX, CY]), WIDTH, HEIGHT)
RADIAL = Camera("SIMPLE_RADIAL", np.array([FOCAL, CX, CY, -0.1]), WIDTH, HEIGHT)


def look_at(centre: np.ndarray, target: np.ndarray, rng: np.random.Generator) -> Rigid3:
    """cam_from_world with the camera at ``centre`` looking at ``target`` (z forward), random roll."""
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, rng.normal(size=3))
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])  # rows: camera axes in the world
    return Rigid3(R, -R @ centre)


def make_views(rng: np.random.Generator, cameras: list[Camera], num_points: int = 100, noise_px: float = 0.0):
    """Views on a ring of radius 8 around points in a unit-ish cube at the origin."""
    V = len(cameras)
    angles = np.linspace(-0.4, 0.4, V) + rng.uniform(-0.05, 0.05, V)
    centres = 8.0 * np.column_stack([np.sin(angles), rng.uniform(-0.1, 0.1, V), -np.cos(angles)])
    poses = [look_at(c, rng.normal(scale=0.1, size=3), rng) for c in centres]
    X = rng.uniform(-1.0, 1.0, size=(num_points, 3))
    uv = np.stack([img_from_cam(cam, pose.apply(X)).uv for pose, cam in zip(poses, cameras, strict=True)])
    uv = uv + rng.normal(scale=noise_px, size=uv.shape) if noise_px else uv
    return poses, X, uv, centres


def reference_angle(centres: np.ndarray, X: np.ndarray) -> np.ndarray:
    rays = X[None] - centres[:, None]
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    V = len(centres)
    cos = [np.sum(rays[i] * rays[j], axis=-1) for i in range(V) for j in range(i + 1, V)]
    return np.arccos(np.clip(np.min(cos, axis=0), -1.0, 1.0))


@pytest.mark.parametrize("camera", [PINHOLE, RADIAL], ids=["pinhole", "simple_radial"])
@pytest.mark.parametrize("refine", [True, False])
def test_exact_without_noise(camera, refine):
    rng = np.random.default_rng(1)
    cameras = [camera] * 3
    poses, X, uv, centres = make_views(rng, cameras)
    res = triangulate_points(poses, cameras, uv, refine=refine)
    assert isinstance(res, TriangulatedPoints) and isinstance(res, TriangulationResult)
    assert res.points.shape == (100, 3) and res.in_front.shape == (3, 100) and res.observed.shape == (3, 100)
    assert res.triangulation_angle.shape == res.reprojection_error.shape == (100,)
    np.testing.assert_allclose(res.points, X, atol=1e-9)
    assert np.max(res.reprojection_error) < 1e-6 and np.max(res.initial_reprojection_error) < 1e-6
    np.testing.assert_array_equal(res.num_observations, 3)
    assert res.in_front.all() and res.cheirality_ok.all()
    np.testing.assert_allclose(res.triangulation_angle, reference_angle(centres, X), atol=1e-9)
    assert res.converged.all() == refine


@pytest.mark.parametrize("camera", [PINHOLE, RADIAL], ids=["pinhole", "simple_radial"])
def test_noise_refinement_lowers_the_pixel_error(camera):
    rng = np.random.default_rng(2)
    cameras = [camera, PINHOLE, camera, RADIAL]
    poses, X, uv, _ = make_views(rng, cameras, 200, noise_px=1.0)
    res = triangulate_points(poses, cameras, uv)
    linear = triangulate_points(poses, cameras, uv, refine=False)
    assert np.all(res.reprojection_error <= res.initial_reprojection_error + 1e-9)
    np.testing.assert_allclose(res.initial_reprojection_error, linear.reprojection_error)
    assert np.mean(res.reprojection_error) < np.mean(linear.reprojection_error)
    # 4 views, 3 dof per point: E[rms²] = 2σ²·(8 − 3)/8 per observation.
    assert 0.8 < np.sqrt(np.mean(res.reprojection_error**2)) / np.sqrt(2 * 5 / 8) < 1.2
    assert np.median(np.linalg.norm(res.points - X, axis=1)) < 0.02
    assert res.converged.mean() > 0.95 and res.cheirality_ok.all()


def test_missing_observations_and_cheirality():
    rng = np.random.default_rng(3)
    cameras = [PINHOLE, RADIAL, PINHOLE]
    poses, X, uv, centres = make_views(rng, cameras, 6)
    X[5] = [-20.0, 0.0, -6.0]  # far to the left: behind camera 0, in front of cameras 1 and 2
    depth = np.array([pose.apply(X[5])[2] for pose in poses])
    assert depth[0] < 0 < min(depth[1:])
    uv = np.stack([img_from_cam(cam, pose.apply(X)).uv for pose, cam in zip(poses, cameras, strict=True)])
    uv[0, 1] = np.nan  # point 1: two views left
    uv[1:, 2] = np.nan  # point 2: one view left, not triangulated
    res = triangulate_points(poses, cameras, uv)
    np.testing.assert_array_equal(res.num_observations, [3, 2, 1, 3, 3, 3])
    np.testing.assert_array_equal(res.observed, ~np.isnan(uv[..., 0]))
    for i in (0, 1, 3, 4):
        np.testing.assert_allclose(res.points[i], X[i], atol=1e-9)
    assert np.all(np.isnan(res.points[2])) and np.isnan(res.triangulation_angle[2])
    assert np.isnan(res.reprojection_error[2]) and not res.converged[2]
    np.testing.assert_allclose(res.triangulation_angle[1], reference_angle(centres[1:], X[1:2])[0], atol=1e-9)
    # The point behind camera 0 is triangulated where it is, and flagged.
    np.testing.assert_allclose(res.points[5], X[5], atol=1e-6)
    np.testing.assert_array_equal(res.in_front[:, 5], [False, True, True])
    np.testing.assert_array_equal(res.cheirality_ok, [True, True, False, True, True, False])


def test_bad_input():
    rng = np.random.default_rng(4)
    cameras = [PINHOLE, PINHOLE]
    poses, _, uv, _ = make_views(rng, cameras, 5)
    with pytest.raises(ValueError, match="at least 2 views"):
        triangulate_points(poses[:1], cameras[:1], uv[:1])
    with pytest.raises(ValueError, match="same length"):
        triangulate_points(poses, cameras * 2, uv)
    with pytest.raises(ValueError, match="points2d must have shape"):
        triangulate_points(poses, cameras, uv[0])
    with pytest.raises(ValueError, match="points2d must have shape"):
        triangulate_points(poses * 2, cameras * 2, uv)
    partly = uv.copy()
    partly[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="partly NaN"):
        triangulate_points(poses, cameras, partly)
    infinite = uv.copy()
    infinite[0, 0, 1] = np.inf
    with pytest.raises(ValueError, match="infinite"):
        triangulate_points(poses, cameras, infinite)
    with pytest.raises(TypeError, match="Rigid3"):
        triangulate_points([(p.rotation, p.translation) for p in poses], cameras, uv)
    with pytest.raises(TypeError, match="Camera"):
        triangulate_points(poses, [np.eye(3), np.eye(3)], uv)
    with pytest.raises(ValueError, match="max_num_iterations"):
        triangulate_points(poses, cameras, uv, options=PointRefinementOptions(max_num_iterations=-1))


def test_options_and_empty_input():
    rng = np.random.default_rng(5)
    cameras = [RADIAL, RADIAL]
    poses, _, uv, _ = make_views(rng, cameras, 20, noise_px=1.0)
    none = triangulate_points(poses, cameras, uv, options=PointRefinementOptions(max_num_iterations=0))
    np.testing.assert_array_equal(none.reprojection_error, none.initial_reprojection_error)
    empty = triangulate_points(poses, cameras, np.zeros((2, 0, 2)))
    assert empty.points.shape == (0, 3) and empty.in_front.shape == (2, 0)
    rotated = [Rigid3(rotvec_to_matrix([0.0, 0.0, 0.1]) @ p.rotation, p.translation) for p in poses]
    assert np.mean(triangulate_points(rotated, cameras, uv).reprojection_error) > 1.0  # wrong poses show
