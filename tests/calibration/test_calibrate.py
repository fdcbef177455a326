"""calibrate_camera: seeded synthetic boards with known intrinsics, OpenCV's calibrateCamera on the same detected
corners of two real sets, and their published reference calibrations."""

from __future__ import annotations

import re

import cv2
import numba
import numpy as np
import pytest

from raybundle.calibration import (
    CalibrationOptions,
    CalibrationResult,
    ZhangOptions,
    board_points,
    calibrate_camera,
    detect_chessboard,
)
from raybundle.camera.camera import Camera
from raybundle.camera.projection import img_from_cam
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import angle_between
from raybundle.io.images import list_images, read_image

BOARD = board_points((9, 6), 0.025)
TRUE = Camera("OPENCV", [700.0, 690.0, 325.0, 235.0, -0.25, 0.08, 0.001, -0.0015], 640, 480)


def _views(camera: Camera, n: int, seed: int, noise: float):
    """n board poses at 0.3–0.45 m, tilted up to ~0.6 rad and spread over the image; projected corners + noise."""
    rng = np.random.default_rng(seed)
    centre = BOARD.mean(axis=0)
    poses, corners = [], []
    for _ in range(n):
        axis = rng.normal(size=3)
        rot = Rigid3.from_rotvec(rng.uniform(0.2, 0.6) * axis / np.linalg.norm(axis), np.zeros(3)).rotation
        z = rng.uniform(0.3, 0.45)
        t = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05), z]) - rot @ centre
        poses.append(Rigid3(rot, t))
        corners.append(img_from_cam(camera, poses[-1].apply(BOARD)).uv + rng.normal(0, noise, (len(BOARD), 2)))
    return poses, corners


def test_noise_free_synthetic_is_exact():
    poses, corners = _views(TRUE, 8, seed=0, noise=0.0)
    res = calibrate_camera(corners, BOARD, (640, 480))
    assert isinstance(res, CalibrationResult)
    assert res.camera.model == "OPENCV" and (res.camera.width, res.camera.height) == (640, 480)
    np.testing.assert_allclose(res.camera.params, TRUE.params, rtol=1e-6, atol=1e-8)
    assert res.rms < 1e-6 and res.per_view_rms.shape == (8,)
    assert len(res.cam_from_board) == 8
    for est, true in zip(res.cam_from_board, poses, strict=True):
        assert angle_between(est.rotation, true.rotation) < 1e-7
        np.testing.assert_allclose(est.translation, true.translation, atol=1e-8)
    assert res.K.shape == (3, 3) and res.distortion.shape == (4,) and res.initial_K.shape == (3, 3)
    assert res.covariance.shape == (8, 8) and set(res.std) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"}


def test_noisy_synthetic_within_bands_and_std_is_calibrated():
    noise = 0.2
    _, corners = _views(TRUE, 15, seed=1, noise=noise)
    res = calibrate_camera(corners, BOARD, (640, 480))
    p, t = res.camera.params, TRUE.params
    assert np.all(np.abs(p[:4] - t[:4]) < [3.0, 3.0, 2.0, 2.0])
    assert abs(p[4] - t[4]) < 0.02 and np.all(np.abs(p[6:] - t[6:]) < 1e-3)
    # RMS of 2-D noise of σ per axis is σ·√2, a little less after fitting.
    assert 0.9 * noise * np.sqrt(2) * np.sqrt(1 - 98 / 1620) < res.rms < 1.05 * noise * np.sqrt(2)
    # Each estimate lies within 4 reported standard deviations of the truth.
    std = np.array([res.std[k] for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")])
    assert np.all(std > 0)
    assert np.all(np.abs(p - t) < 4 * std), (p - t) / std


def test_std_matches_the_scatter_over_seeds():
    # The covariance should predict the spread of the estimates: over 12 noise draws of the same scene, the
    # sample standard deviation of fx agrees with the mean predicted std within a factor of 1.6.
    _, clean = _views(TRUE, 10, seed=7, noise=0.0)
    fx, pred = [], []
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        res = calibrate_camera([c + rng.normal(0, 0.3, c.shape) for c in clean], BOARD, (640, 480))
        fx.append(res.camera.params[0])
        pred.append(res.std["fx"])
    ratio = np.std(fx, ddof=1) / np.mean(pred)
    assert 1 / 1.6 < ratio < 1.6, ratio


def test_fixed_params_stay_put_and_numba_threads_are_restored():
    _, corners = _views(TRUE, 8, seed=2, noise=0.1)
    threads = numba.get_num_threads()
    res = calibrate_camera(corners, BOARD, (640, 480), CalibrationOptions(fixed_params=("p1", "p2")))
    assert numba.get_num_threads() == threads  # the solver ran on one thread, the caller's setting is back
    np.testing.assert_array_equal(res.camera.params[6:], 0.0)
    assert res.std["p1"] == 0.0 and res.std["p2"] == 0.0 and res.std["fx"] > 0


def test_bad_input():
    _, corners = _views(TRUE, 4, seed=3, noise=0.1)
    with pytest.raises(ValueError, match="at least 3 views"):
        calibrate_camera(corners[:2], BOARD, (640, 480))
    with pytest.raises(ValueError, match=r"corners\[0\] must have shape"):
        calibrate_camera([c[:, :1] for c in corners], BOARD, (640, 480))
    bad = [c.copy() for c in corners]
    bad[1][0, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        calibrate_camera(bad, BOARD, (640, 480))
    with pytest.raises(ValueError, match="board must have shape"):
        calibrate_camera(corners, BOARD[:, :2], (640, 480))
    with pytest.raises(ValueError, match="image_size"):
        calibrate_camera(corners, BOARD, (640,))
    with pytest.raises(ValueError, match="image_size"):
        calibrate_camera(corners, BOARD, (0, 480))
    with pytest.raises(ValueError, match="fixed_params"):
        calibrate_camera(corners, BOARD, (640, 480), CalibrationOptions(fixed_params=("k3",)))
    with pytest.raises(ValueError, match="min_views"):
        CalibrationOptions(zhang=ZhangOptions(min_views=0)).check()


# ---- real data: the same detected corners through raybundle and OpenCV ----

def _detect_all(paths):
    corners, used = [], []
    for path in paths:
        c = detect_chessboard(read_image(path), (9, 6))
        if c is not None:
            corners.append(c)
            used.append(path)
    return corners, used


@pytest.fixture(scope="module")
def stereo_left(test_data):
    folder = test_data / "opencv_samples_chessboard_stereo"
    paths = sorted(str(p) for p in folder.glob("left*.jpg"))
    corners, used = _detect_all(paths)
    return corners, used, folder


@pytest.fixture(scope="module")
def unityhall(datasets):
    folder = datasets / "wpi_rbe549_p3data_unityhall"
    corners, used = _detect_all(list_images(folder / "calibration_images"))
    return corners, used, folder


def _opencv(corners, board, size, flags):
    obj = [board.astype(np.float32)] * len(corners)
    img = [c.astype(np.float32).reshape(-1, 1, 2) for c in corners]
    rms, K, dist, *_ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    return rms, K, dist.ravel()


def test_stereo_left_matches_opencv(stereo_left):
    corners, used, _ = stereo_left
    assert len(corners) == 13, used
    res = calibrate_camera(corners, BOARD, (640, 480))
    rms, K, dist = _opencv(corners, BOARD, (640, 480), cv2.CALIB_FIX_K3)
    ours = res.camera.params
    theirs = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    np.testing.assert_allclose(ours[:4], theirs, rtol=5e-3)
    # Both minimise the same objective, so in fact they agree far more closely than the 0.5% asked for.
    np.testing.assert_allclose(ours[:4], theirs, rtol=1e-5)
    np.testing.assert_allclose(ours[4:], dist[:4], atol=1e-4)
    assert abs(res.rms - rms) < 0.01
    assert res.rms < 0.5


def test_stereo_left_std_matches_opencv(stereo_left):
    corners, _, _ = stereo_left
    res = calibrate_camera(corners, BOARD, (640, 480))
    obj = [BOARD.astype(np.float32)] * len(corners)
    img = [c.astype(np.float32).reshape(-1, 1, 2) for c in corners]
    out = cv2.calibrateCameraExtended(obj, img, (640, 480), None, None, flags=cv2.CALIB_FIX_K3)
    cv_std = out[5].ravel()[[0, 1, 2, 3, 4, 5, 6, 7]]  # fx fy cx cy k1 k2 p1 p2 (k3 … follow)
    ours = np.array([res.std[k] for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")])
    np.testing.assert_allclose(ours, cv_std, rtol=0.01)
    np.testing.assert_allclose(res.per_view_rms, out[7].ravel(), atol=1e-4)


def _yaml_matrix(text: str, name: str) -> np.ndarray:
    block = re.search(rf"{name}: !!opencv-matrix.*?data: \[(.*?)\]", text, re.S).group(1)
    return np.array([float(v) for v in block.replace("\n", " ").split(",")])


def test_stereo_left_near_the_reference_calibration(stereo_left):
    corners, _, folder = stereo_left
    text = (folder / "left_intrinsics.yml").read_text()
    K_ref = _yaml_matrix(text, "camera_matrix").reshape(3, 3)
    res = calibrate_camera(corners, BOARD, (640, 480))
    ref = np.array([K_ref[0, 0], K_ref[1, 1], K_ref[0, 2], K_ref[1, 2]])
    rel = np.abs(res.camera.params[:4] - ref) / ref
    # The reference fixed the aspect ratio and estimated k3 (flags 2, five coefficients) from OpenCV's older
    # classic detector, so it differs from our model: measured 0.7%, 0.7%, 0.1% and 1.2%.
    assert np.all(rel < 0.02), rel


# Extended (RAYBUNDLE_DATASETS=... pytest -m extended): the 16 calibration images are 3.6 MB, not shipped, and
# fewer do not do: subsets of 5–8 of them land 2–8% from calibration.txt, so the 2% check needs all 16.
@pytest.mark.extended
def test_unityhall_against_its_calibration(unityhall):
    corners, used, folder = unityhall
    assert len(corners) == 16, used
    K_ref = np.loadtxt(folder / "calibration.txt")
    ref = np.array([K_ref[0, 0], K_ref[1, 1], K_ref[0, 2], K_ref[1, 2]])
    # The square size is not given; K does not depend on it. calibration.txt comes from MATLAB, whose default
    # model has two radial coefficients and no tangential ones: fit that model.
    board = board_points((9, 6), 1.0)
    res = calibrate_camera(corners, board, (800, 600), CalibrationOptions(fixed_params=("p1", "p2")))
    rel = np.abs(res.camera.params[:4] - ref) / ref
    assert np.all(rel < 0.02), rel
    rms, K, _ = _opencv(corners, board, (800, 600), cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST)
    np.testing.assert_allclose(res.camera.params[:4], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], rtol=1e-4)
    assert abs(res.rms - rms) < 0.01
