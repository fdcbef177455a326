"""Zhang's closed form on seeded synthetic boards: exact K and poses without noise, bands with noise, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.calibration.chessboard import board_points
from raybundle.calibration.zhang import (
    ZhangOptions,
    _radial_distortion,
    zhang_calibration,
)
from raybundle.camera.camera import Camera
from raybundle.camera.projection import img_from_cam
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import angle_between

BOARD = board_points((9, 6), 0.025)


def _views(camera: Camera, n: int, seed: int, noise: float = 0.0, tilt: float = 0.5):
    """n poses looking at the board centre from 0.5 m with random tilts; the projected corners (+ noise)."""
    rng = np.random.default_rng(seed)
    centre = BOARD.mean(axis=0)
    poses, corners = [], []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis[2] *= 0.3
        rot = Rigid3.from_rotvec(tilt * axis / np.linalg.norm(axis), np.zeros(3)).rotation
        t = np.array([rng.normal(0, 0.02), rng.normal(0, 0.02), 0.5 + rng.uniform(-0.1, 0.1)]) - rot @ centre
        pose = Rigid3(rot, t)
        poses.append(pose)
        corners.append(img_from_cam(camera, pose.apply(BOARD)).uv + rng.normal(0, noise, (len(BOARD), 2)))
    return poses, corners


PINHOLE = Camera("OPENCV", [800.0, 780.0, 330.0, 250.0, 0, 0, 0, 0], 640, 480)


def test_noise_free_pinhole_is_exact():
    poses, corners = _views(PINHOLE, 5, seed=0)
    res = zhang_calibration(corners, BOARD)
    K_true = np.array([[800.0, 0, 330], [0, 780, 250], [0, 0, 1]])
    np.testing.assert_allclose(res.K, K_true, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(res.distortion, 0.0, atol=1e-8)
    assert res.homographies.shape == (5, 3, 3)
    for est, true in zip(res.cam_from_board, poses, strict=True):
        assert angle_between(est.rotation, true.rotation) < 1e-8
        np.testing.assert_allclose(est.translation, true.translation, atol=1e-9)


def test_noisy_views_within_bands():
    _, corners = _views(PINHOLE, 10, seed=1, noise=0.3)
    K = zhang_calibration(corners, BOARD).K
    assert abs(K[0, 0] - 800) / 800 < 0.01 and abs(K[1, 1] - 780) / 780 < 0.01
    assert abs(K[0, 2] - 330) < 5 and abs(K[1, 2] - 250) < 5
    assert K[0, 1] == 0.0


def test_linear_radial_distortion_is_exact_at_the_true_pose():
    cam = Camera("OPENCV", [800.0, 800.0, 320.0, 240.0, -0.2, 0.05, 0, 0], 640, 480)
    poses, corners = _views(cam, 8, seed=2)
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    np.testing.assert_allclose(_radial_distortion(K, poses, BOARD, corners), [-0.2, 0.05], rtol=1e-9, atol=1e-12)
    # Through the closed form the estimate is only a rough start (the homographies absorb distortion), so the
    # option is off by default.
    on = zhang_calibration(corners, BOARD, ZhangOptions(estimate_distortion=True))
    assert on.distortion.shape == (2,) and np.all(np.isfinite(on.distortion))
    np.testing.assert_array_equal(zhang_calibration(corners, BOARD).distortion, 0.0)
    assert abs(on.K[0, 0] - 800) / 800 < 0.05


def test_parallel_boards_are_degenerate():
    # Pure translations of a tilted board: every view sees the same plane orientation.
    rot = Rigid3.from_rotvec([0.4, 0.2, 0.0], np.zeros(3)).rotation
    corners = [img_from_cam(PINHOLE, BOARD @ rot.T + [dx, dy, 0.6]).uv
               for dx, dy in [(-0.1, 0.0), (0.0, 0.05), (0.05, -0.05), (0.1, 0.1)]]
    with pytest.raises(DegenerateConfigurationError, match="parallel"):
        zhang_calibration(corners, BOARD)


def test_bad_input():
    _, corners = _views(PINHOLE, 4, seed=3)
    with pytest.raises(ValueError, match="at least 3 views"):
        zhang_calibration(corners[:2], BOARD)
    with pytest.raises(ValueError, match=r"corners\[1\] must have shape"):
        zhang_calibration([corners[0], corners[1][:-1], corners[2]], BOARD)
    bad = [c.copy() for c in corners]
    bad[2][3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        zhang_calibration(bad, BOARD)
    with pytest.raises(ValueError, match="plane z = 0"):
        zhang_calibration(corners, BOARD + np.array([0, 0, 0.1]))
    with pytest.raises(ValueError, match="list of"):
        zhang_calibration(corners[0], BOARD)
    with pytest.raises(ValueError, match="min_views"):
        zhang_calibration(corners, BOARD, ZhangOptions(min_views=1))
