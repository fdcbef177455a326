"""Tests for raybundle.geometry.absolute_pose: robust resection on seeded synthetic scenes, against OpenCV.

Scenes: f = 800 px, 640 × 480, 200–1000 points at depth 4–10 in front of a random camera (centre ~N(0, 5²) per
axis, uniformly random rotation), Gaussian pixel noise σ, and a fraction of the observations replaced by uniform
random pixels (outliers). Error bands measured over 40 seeds per (σ, outlier) cell, worst case:

    σ = 0 px: rotation ≤ 3e-11° and centre ≤ 3e-12 up to 50 % outliers; 1.4e-3° and 2.7e-4 at 70 % (an outlier
              that falls within the threshold pulls the least-squares fit)
    σ = 1 px: rotation ≤ 0.065°, centre ≤ 0.008
    σ = 2 px: rotation ≤ 0.19°,  centre ≤ 0.022
    inlier precision ≥ 0.99, recall ≥ 0.954 (threshold max(4, 3σ) px)

The asserted bands below are about twice those.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from raybundle.camera import img_from_cam, unproject
from raybundle.camera.camera import Camera
from raybundle.geometry.absolute_pose import (
    AbsolutePoseEstimator,
    AbsolutePoseOptions,
    AbsolutePoseRefinement,
    AbsolutePoseResult,
    estimate_absolute_pose,
    refine_absolute_pose,
)
from raybundle.geometry.pnp import Pose, PoseRefinement
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import angle_between, random_rotation, rotvec_to_matrix
from raybundle.robust.ransac import ESTIMATORS, RansacResult

WIDTH, HEIGHT, FOCAL = 640, 480, 800.0
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2
PINHOLE = Camera("SIMPLE_PINHOLE", np.array([FOCAL, CX, CY]), WIDTH, HEIGHT)
K = np.array([[FOCAL, 0.0, CX], [0.0, FOCAL, CY], [0.0, 0.0, 1.0]])

# (max rotation error in degrees, max camera-centre error in scene units) per noise level in px.
BANDS = {0.0: (1e-8, 1e-8), 1.0: (0.15, 0.02), 2.0: (0.4, 0.05)}
BANDS_NOISELESS_70 = (5e-3, 1e-3)


def make_scene(rng, num_points=None, noise_px=0.0, outlier_ratio=0.0, camera: Camera = PINHOLE) -> dict:
    """Random camera; points at depth 4–10 inside the image; a fraction replaced by uniform random pixels."""
    n = int(rng.integers(200, 1001)) if num_points is None else num_points
    R = random_rotation(rng)
    C = rng.normal(scale=5.0, size=3)
    t = -R @ C
    uv = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(n, 2))
    pc = rng.uniform(4.0, 10.0, size=n)[:, None] * np.column_stack([unproject(camera, uv), np.ones(n)])
    X = (pc - t) @ R
    obs = img_from_cam(camera, pc).uv + rng.normal(scale=noise_px, size=(n, 2))
    outlier = np.zeros(n, dtype=bool)
    outlier[rng.choice(n, round(outlier_ratio * n), replace=False)] = True
    obs[outlier] = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(int(outlier.sum()), 2))
    return {"R": R, "t": t, "C": C, "X": X, "uv": obs, "outlier": outlier, "camera": camera}


def errors(result: AbsolutePoseResult, s: dict) -> tuple[float, float]:
    """(rotation error in degrees, camera-centre error)."""
    T = result.cam_from_world
    return np.rad2deg(angle_between(T.rotation, s["R"])), float(np.linalg.norm(T.inverse().translation - s["C"]))


def precision_recall(result: AbsolutePoseResult, s: dict) -> tuple[float, float]:
    true_positive = np.count_nonzero(result.inlier_mask & ~s["outlier"])
    return true_positive / result.num_inliers, true_positive / np.count_nonzero(~s["outlier"])


# --- estimate_absolute_pose: error bands -----------------------------------------------------------------------


@pytest.mark.parametrize("noise_px", [0.0, 1.0, 2.0])
@pytest.mark.parametrize("outlier_ratio", [0.0, 0.3, 0.5, 0.7])
def test_error_bands(noise_px, outlier_ratio):
    rng = np.random.default_rng([7, int(10 * noise_px), int(100 * outlier_ratio)])
    s = make_scene(rng, noise_px=noise_px, outlier_ratio=outlier_ratio)
    options = AbsolutePoseOptions(max_error_px=max(4.0, 3.0 * noise_px))
    res = estimate_absolute_pose(s["X"], s["uv"], s["camera"], options)
    assert isinstance(res, AbsolutePoseResult) and isinstance(res.ransac, RansacResult)
    assert res.success, res.message
    assert isinstance(res.cam_from_world, Rigid3) and res.focal is None
    assert res.inlier_mask.shape == (len(s["X"]),) and res.inlier_mask.dtype == bool
    assert res.num_inliers == np.count_nonzero(res.inlier_mask)
    rot_deg, centre = errors(res, s)
    max_rot, max_centre = BANDS_NOISELESS_70 if (noise_px, outlier_ratio) == (0.0, 0.7) else BANDS[noise_px]
    assert rot_deg < max_rot and centre < max_centre, (rot_deg, centre)
    precision, recall = precision_recall(res, s)
    assert precision > 0.95 and recall > 0.95, (precision, recall)
    if noise_px:
        assert 0.8 * noise_px < res.rms_px / np.sqrt(2.0) < 1.2 * noise_px  # RMS pixel distance ≈ √2·σ
    else:
        assert res.rms_px < (0.5 if outlier_ratio == 0.7 else 1e-8)


def test_deterministic_with_seed():
    s = make_scene(np.random.default_rng(3), 300, noise_px=1.0, outlier_ratio=0.5)
    a = estimate_absolute_pose(s["X"], s["uv"], PINHOLE)
    b = estimate_absolute_pose(s["X"], s["uv"], PINHOLE)
    np.testing.assert_array_equal(a.cam_from_world.matrix(), b.cam_from_world.matrix())
    np.testing.assert_array_equal(a.inlier_mask, b.inlier_mask)


def test_planar_scene():
    """Coplanar points defeat the DLT; the non-minimal fit falls back to P3P + Gauss–Newton."""
    rng = np.random.default_rng(11)
    n = 300
    R = rotvec_to_matrix([0.1, -0.2, 0.05])
    t = -R @ np.array([0.5, -0.3, -6.0])
    X = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), np.zeros(n)])
    uv = img_from_cam(PINHOLE, X @ R.T + t).uv + rng.normal(size=(n, 2))
    outlier = rng.random(n) < 0.3
    uv[outlier] = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(int(outlier.sum()), 2))
    res = estimate_absolute_pose(X, uv, PINHOLE)
    assert res.success, res.message
    assert np.rad2deg(angle_between(res.cam_from_world.rotation, R)) < 0.5
    precision, recall = precision_recall(res, {"outlier": outlier})
    assert precision > 0.95 and recall > 0.95, (precision, recall)


def test_refine_focal_recovers_focal_from_5_percent_error():
    # Measured over 20 scenes (σ = 1 px, 0 / 30 % outliers): relative focal error ≤ 1.7e-3, rotation ≤ 0.025°.
    for seed, outlier_ratio in ((0, 0.0), (1, 0.3)):
        s = make_scene(np.random.default_rng(seed), noise_px=1.0, outlier_ratio=outlier_ratio)
        wrong = Camera("SIMPLE_PINHOLE", np.array([1.05 * FOCAL, CX, CY]), WIDTH, HEIGHT)
        res = estimate_absolute_pose(s["X"], s["uv"], wrong, AbsolutePoseOptions(refine_focal=True))
        assert res.success, res.message
        assert abs(res.focal - FOCAL) / FOCAL < 5e-3
        rot_deg, _ = errors(res, s)
        assert rot_deg < 0.1
        precision, recall = precision_recall(res, s)
        assert precision > 0.99 and recall > 0.99, (precision, recall)
        fixed = estimate_absolute_pose(s["X"], s["uv"], wrong)
        assert fixed.focal is None and fixed.rms_px > res.rms_px


def test_simple_radial_camera():
    camera = Camera("SIMPLE_RADIAL", np.array([FOCAL, CX, CY, -0.1]), WIDTH, HEIGHT)
    s = make_scene(np.random.default_rng(4), noise_px=1.0, outlier_ratio=0.3, camera=camera)
    res = estimate_absolute_pose(s["X"], s["uv"], camera)
    assert res.success, res.message
    rot_deg, centre = errors(res, s)
    assert rot_deg < BANDS[1.0][0] and centre < BANDS[1.0][1]
    precision, recall = precision_recall(res, s)
    assert precision > 0.99 and recall > 0.99, (precision, recall)
    assert res.rms_px < 1.2 * np.sqrt(2.0)
    ignoring = estimate_absolute_pose(s["X"], s["uv"], PINHOLE)  # the same data, distortion ignored
    assert ignoring.num_inliers < res.num_inliers and ignoring.rms_px > res.rms_px


def test_matches_opencv_solvepnpransac():
    # Measured over 10 scenes: ours vs OpenCV ≤ 0.01°, both within 0.025° of the truth, the same inlier counts ±4.
    for seed in range(3):
        s = make_scene(np.random.default_rng(100 + seed), noise_px=1.0, outlier_ratio=0.3)
        ok, rvec, _, inliers = cv2.solvePnPRansac(
            s["X"], s["uv"], K, None, reprojectionError=4.0, confidence=0.999, iterationsCount=10000
        )
        assert ok
        R_cv = cv2.Rodrigues(rvec)[0]
        res = estimate_absolute_pose(s["X"], s["uv"], PINHOLE)
        assert res.success
        assert np.rad2deg(angle_between(res.cam_from_world.rotation, R_cv)) < 0.5
        rot_deg, _ = errors(res, s)
        assert rot_deg <= np.rad2deg(angle_between(R_cv, s["R"])) + 0.05
        assert abs(res.num_inliers - len(inliers)) <= 0.02 * len(s["X"])


# --- estimate_absolute_pose: degenerate and bad input ----------------------------------------------------------


def test_too_few_correspondences_is_a_failure():
    s = make_scene(np.random.default_rng(0), 10)
    for n in (0, 3):
        res = estimate_absolute_pose(s["X"][:n], s["uv"][:n], PINHOLE)
        assert not res.success and res.cam_from_world is None
        assert "at least 4" in res.message
        assert res.inlier_mask.shape == (n,) and not res.inlier_mask.any()
        assert res.num_inliers == 0 and np.isnan(res.rms_px)


def test_all_outliers_is_a_failure():
    rng = np.random.default_rng(1)
    X = np.array([0.0, 0.0, 8.0]) + rng.normal(size=(50, 3))
    uv = rng.uniform([0, 0], [WIDTH - 1, HEIGHT - 1], size=(50, 2))
    res = estimate_absolute_pose(X, uv, PINHOLE, AbsolutePoseOptions(max_iterations=500))
    assert not res.success and res.cam_from_world is None
    assert "fewer than" in res.message  # min_sample_size (RANSAC) or min_inliers (after refinement)
    assert res.ransac.iterations == 500


def test_collinear_points_are_a_failure():
    rng = np.random.default_rng(2)
    X = np.array([0.0, 0.0, 8.0]) + rng.uniform(-2, 2, 30)[:, None] * np.array([1.0, 0.5, 0.2])
    uv = img_from_cam(PINHOLE, X).uv
    res = estimate_absolute_pose(X, uv, PINHOLE, AbsolutePoseOptions(max_iterations=200))
    assert not res.success and res.cam_from_world is None
    assert "degenerate" in res.message


def test_bad_input_raises():
    s = make_scene(np.random.default_rng(0), 20)
    X, uv = s["X"], s["uv"]
    bad = X.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        estimate_absolute_pose(bad, uv, PINHOLE)
    bad = uv.copy()
    bad[2, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        estimate_absolute_pose(X, bad, PINHOLE)
    with pytest.raises(ValueError, match="same length"):
        estimate_absolute_pose(X, uv[:10], PINHOLE)
    with pytest.raises(ValueError, match="points3d must have shape"):
        estimate_absolute_pose(X[:, :2], uv, PINHOLE)
    with pytest.raises(ValueError, match="points2d must have shape"):
        estimate_absolute_pose(X, np.column_stack([uv, uv[:, :1]]), PINHOLE)
    with pytest.raises(TypeError, match="Camera"):
        estimate_absolute_pose(X, uv, K)
    with pytest.raises(TypeError, match="AbsolutePoseOptions"):
        estimate_absolute_pose(X, uv, PINHOLE, {"max_error_px": 4.0})


@pytest.mark.parametrize(
    "change, match",
    [
        ({"max_error_px": 0.0}, "max_error"),
        ({"max_error_px": np.inf}, "max_error"),
        ({"confidence": 1.0}, "confidence"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"min_inliers": 3}, "min_inliers"),
        ({"min_inliers": 6.0}, "min_inliers"),
        ({"seed": -1}, "seed"),
        ({"refine": 1}, "refine"),
        ({"refine": False, "refine_focal": True}, "refine_focal"),
    ],
)
def test_options_check(change, match):
    AbsolutePoseOptions().check()
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(AbsolutePoseOptions(), **change).check()


def test_options_defaults_and_refine_off():
    o = AbsolutePoseOptions()
    assert (o.max_error_px, o.confidence, o.max_iterations, o.min_inliers, o.seed) == (4.0, 0.999, 10000, 6, 0)
    assert o.local_optimization and o.refine and not o.refine_focal
    s = make_scene(np.random.default_rng(5), 300, noise_px=1.0, outlier_ratio=0.3)
    res = estimate_absolute_pose(s["X"], s["uv"], PINHOLE, AbsolutePoseOptions(refine=False))
    assert res.success
    np.testing.assert_array_equal(res.inlier_mask, res.ransac.inlier_mask)
    assert errors(res, s)[0] < BANDS[1.0][0]


def test_bal_camera_with_focal_refinement():
    s = make_scene(np.random.default_rng(0), 50)
    camera = Camera("BAL", np.array([FOCAL, 0.0, 0.0]))  # principal point at 0
    res = estimate_absolute_pose(s["X"], s["uv"] - [CX, CY], camera, AbsolutePoseOptions(refine_focal=True))
    assert res.success and abs(res.focal - FOCAL) < 1e-6 and errors(res, s)[0] < 1e-8


# --- AbsolutePoseEstimator -------------------------------------------------------------------------------------


def test_estimator_protocol_and_registration():
    assert ESTIMATORS["absolute_pose"] is AbsolutePoseEstimator
    s = make_scene(np.random.default_rng(6), 40)
    est = AbsolutePoseEstimator(s["X"], s["uv"], PINHOLE)
    assert est.min_sample_size == 4
    (model,) = est.estimate(np.array([0, 1, 2, 3]))  # P3P on three, the fourth picks one of its poses
    assert isinstance(model, Pose) and angle_between(model.R, s["R"]) < 1e-8
    assert est.estimate(np.array([0, 1, 2])) == []
    for indices in (np.arange(5), np.arange(40)):  # P3P-subset and DLT non-minimal paths
        (model,) = est.estimate(indices)
        assert angle_between(model.R, s["R"]) < 1e-8
    r = est.residuals(Pose(s["R"], s["t"]))
    assert r.shape == (40,) and np.max(r) < 1e-16
    flipped = Pose(s["R"], s["t"] - [0.0, 0.0, 100.0])  # every point behind the camera
    assert np.all(np.isinf(est.residuals(flipped)))
    refined = est.refine(Pose(rotvec_to_matrix([0.01, 0.0, 0.0]) @ s["R"], s["t"]), np.arange(40))
    assert angle_between(refined.R, s["R"]) < 1e-9
    assert est.refine(model, np.arange(2)) is None


def test_estimator_degenerate_samples_give_no_model():
    X = np.array([[0.0, 0.0, 5.0], [1.0, 1.0, 6.0], [2.0, 2.0, 7.0], [0.0, 1.0, 5.0]])
    est = AbsolutePoseEstimator(X, img_from_cam(PINHOLE, X).uv, PINHOLE)
    assert est.estimate(np.array([0, 1, 2])) == []
    assert est.estimate(np.array([0, 1])) == []
    with pytest.raises(ValueError, match="points2d must have shape"):
        AbsolutePoseEstimator(X, np.zeros((3, 2)), PINHOLE)


# --- refine_absolute_pose --------------------------------------------------------------------------------------


def test_refine_absolute_pose():
    s = make_scene(np.random.default_rng(8), 100, noise_px=0.5)
    start = Rigid3(rotvec_to_matrix([0.02, -0.01, 0.03]) @ s["R"], s["t"] + [0.05, -0.02, 0.1])
    res = refine_absolute_pose(start, s["X"], s["uv"], PINHOLE)
    assert isinstance(res, AbsolutePoseRefinement) and isinstance(res, PoseRefinement)
    assert isinstance(res.cam_from_world, Rigid3)
    np.testing.assert_allclose(res.cam_from_world.rotation, res.R)
    assert res.converged and res.rms_px < res.initial_rms_px and res.focal is None
    assert np.rad2deg(angle_between(res.R, s["R"])) < 0.1
    wrong = Camera("SIMPLE_PINHOLE", np.array([0.95 * FOCAL, CX, CY]), WIDTH, HEIGHT)
    with_focal = refine_absolute_pose(start, s["X"], s["uv"], wrong, refine_focal=True)
    assert abs(with_focal.focal - FOCAL) < 0.01 * FOCAL
    assert with_focal.camera.params[0] == with_focal.focal
    with pytest.raises(TypeError, match="Rigid3"):
        refine_absolute_pose((s["R"], s["t"]), s["X"], s["uv"], PINHOLE)
    with pytest.raises(ValueError, match="at least 3"):
        refine_absolute_pose(start, s["X"][:2], s["uv"][:2], PINHOLE)
