"""Tests for raybundle.geometry.two_view: robust F / E / H, relative pose and COLMAP-style model selection.

Synthetic scenes: K with f = 800 and principal point (319.5, 239.5), 640×480 images, camera 2 at distance 1
(baseline) from camera 1 looking back at the scene with a roll of up to 20° (rotation ≤ 30°), 500 points at depth
4–10 in front of camera 1 and visible in both images, Gaussian pixel noise in both images, and a share of the
correspondences replaced by outliers uniform in image 2. Real data: Unity Hall images 1–2 (WPI RBE549 matches) and
OpenCV's Leuven pair (SIFT matches computed here), compared with cv2.findEssentialMat + cv2.recoverPose.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from raybundle.camera import unproject
from raybundle.camera.camera import Camera
from raybundle.geometry.epipolar import sampson_error
from raybundle.geometry.essential import essential_sampson_error
from raybundle.geometry.homography import homography_dlt, homography_transfer_error
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import angle_between, skew
from raybundle.geometry.two_view import (
    EssentialEstimator,
    EssentialResult,
    FundamentalEstimator,
    FundamentalResult,
    HomographyEstimator,
    HomographyResult,
    RelativePose,
    TwoViewConfiguration,
    TwoViewGeometry,
    TwoViewOptions,
    estimate_essential,
    estimate_fundamental,
    estimate_homography,
    estimate_two_view_geometry,
    recover_pose,
)
from raybundle.robust.ransac import ESTIMATORS, RansacResult
from raybundle.synthetic.two_view import TwoViewScene, look_at, make_two_view_scene

WIDTH, HEIGHT, FOCAL = 640, 480, 800.0
CX, CY = 319.5, 239.5
K = np.array([[FOCAL, 0.0, CX], [0.0, FOCAL, CY], [0.0, 0.0, 1.0]])
CAMERA = Camera("PINHOLE", [FOCAL, FOCAL, CX, CY], WIDTH, HEIGHT)
# The plane of planar scenes: NORMAL·X = OFFSET in the camera-1 frame, at distance 7 / ‖NORMAL‖ ≈ 6.58 from camera 1.
NORMAL, OFFSET = np.array([0.3, -0.2, -1.0]), -7.0


Scene = TwoViewScene


def _project(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = X @ R.T + t
    return p[:, :2] / p[:, 2:] * FOCAL + [CX, CY], p[:, 2]


def make_scene(seed: int, n: int = 500, noise: float = 0.0, outlier_ratio: float = 0.0, baseline: float = 1.0,
               planar: bool = False) -> Scene:
    """A seeded two-view scene (see the module docstring); baseline 0 is a pure rotation."""
    rng = np.random.default_rng(seed)
    while True:
        d = rng.normal(size=3)
        d[2] *= 0.3  # mostly sideways
        centre = baseline * d / np.linalg.norm(d)
        R = look_at(centre, np.array([0.0, 0.0, 7.0]) + rng.normal(scale=0.5, size=3),
                    np.radians(rng.uniform(-20.0, 20.0)))
        if np.degrees(angle_between(np.eye(3), R)) <= 30.0:
            break
    return make_two_view_scene(rng, n, K1=K, K2=K, noise=noise, planar=planar, image_size=(WIDTH, HEIGHT),
                               pose=(R, -R @ centre), in_image2=True, outlier_ratio=outlier_ratio)


def rotation_error_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    return float(np.degrees(angle_between(R_est, R_true)))


def direction_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def precision_recall(mask: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    hits = int(np.count_nonzero(mask & truth))
    return hits / max(int(mask.sum()), 1), hits / max(int(truth.sum()), 1)


def noise_options(noise: float, **kwargs) -> TwoViewOptions:
    """Thresholds matched to the noise, as a user would set them: 3σ on the Sampson distance (at least 1 px)."""
    return TwoViewOptions(max_error_px=max(1.0, 3.0 * noise), max_homography_error_px=max(2.0, 6.0 * noise),
                          **kwargs)


# ---------------------------------------------------------------------------------------------------------------
# Options, registration and the estimators
# ---------------------------------------------------------------------------------------------------------------


def test_options_defaults_and_check():
    opts = TwoViewOptions()
    opts.check()
    assert (opts.max_error_px, opts.max_homography_error_px, opts.confidence) == (1.0, 2.0, 0.999)
    assert (opts.max_iterations, opts.min_inliers, opts.seed, opts.local_optimization) == (10000, 15, 0, True)
    assert (opts.max_H_inlier_ratio, opts.min_E_F_inlier_ratio, opts.min_triangulation_angle_deg) == (0.8, 0.95, 1.5)
    assert opts.ransac_options(3.0).max_error == 3.0


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_error_px", 0.0),
        ("max_error_px", float("nan")),
        ("max_homography_error_px", -1.0),
        ("confidence", 1.0),
        ("max_iterations", 0),
        ("min_inliers", 0),
        ("min_inliers", 2.5),
        ("max_H_inlier_ratio", 1.5),
        ("min_E_F_inlier_ratio", -0.1),
        ("min_triangulation_angle_deg", -1.0),
        ("max_depth_baselines", 0.0),
        ("seed", -3),
        ("local_optimization", "yes"),
    ],
)
def test_options_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(TwoViewOptions(), **{field: value}).check()
    with pytest.raises(ValueError):
        estimate_fundamental(np.zeros((10, 2)), np.zeros((10, 2)), dataclasses.replace(TwoViewOptions(),
                                                                                       **{field: value}))


def test_options_must_be_two_view_options():
    with pytest.raises(TypeError, match="TwoViewOptions"):
        estimate_homography(np.zeros((10, 2)), np.zeros((10, 2)), options={"max_error_px": 1.0})


def test_estimators_are_registered():
    assert ESTIMATORS["fundamental"] is FundamentalEstimator
    assert ESTIMATORS["essential"] is EssentialEstimator
    assert ESTIMATORS["homography"] is HomographyEstimator


def test_fundamental_estimator_shapes_and_exact_fit():
    s = make_scene(1, n=60)
    est = FundamentalEstimator(s.x1, s.x2)
    assert est.min_sample_size == 7
    models = est.estimate(np.arange(7))
    assert 1 <= len(models) <= 3 and all(F.shape == (3, 3) for F in models)
    F = est.estimate(np.arange(60))[0]
    res = est.residuals(F)
    assert res.shape == (60,)
    np.testing.assert_allclose(res, sampson_error(F, s.x1, s.x2))
    assert res.max() < 1e-12
    assert est.estimate(np.arange(6)) == []


def test_essential_estimator_residual_scale_and_refine():
    s = make_scene(2, n=80, noise=0.5)
    y1, y2 = unproject(CAMERA, s.x1), unproject(CAMERA, s.x2)
    est = EssentialEstimator(y1, y2, FOCAL)
    assert est.min_sample_size == 5
    E_true = skew(s.direction) @ s.R
    np.testing.assert_allclose(est.residuals(E_true), essential_sampson_error(E_true, y1, y2) * FOCAL**2)
    # At 0.5 px of noise the pixel-scaled residuals of the true E are px²-sized.
    assert 0.05 < np.median(est.residuals(E_true)) < 0.5
    models = est.estimate(np.arange(5))
    assert models and all(E.shape == (3, 3) for E in models)
    assert len(est.estimate(np.arange(80))) >= 2  # 8-point plus the least-squares 5-point solutions
    E0 = est.estimate(np.arange(80))[0]
    E1 = est.refine(E0, np.arange(80))
    assert E1.shape == (3, 3)
    assert est.residuals(E1).sum() <= est.residuals(E0).sum() + 1e-9
    np.testing.assert_allclose(np.linalg.svd(E1, compute_uv=False), [1.0, 1.0, 0.0], atol=1e-9)
    with pytest.raises(ValueError, match="focal"):
        EssentialEstimator(y1, y2, 0.0)


def test_homography_estimator_matches_dlt_and_transfer_error():
    s = make_scene(3, n=40, planar=True)
    est = HomographyEstimator(s.x1, s.x2)
    assert est.min_sample_size == 4
    (H4,) = est.estimate(np.arange(4))
    np.testing.assert_allclose(H4, homography_dlt(s.x1[:4], s.x2[:4]), rtol=1e-6, atol=1e-9)
    (H,) = est.estimate(np.arange(40))
    np.testing.assert_allclose(est.residuals(H), homography_transfer_error(H, s.x1, s.x2), rtol=1e-9, atol=1e-12)
    assert est.residuals(H).max() < 1e-12
    assert np.all(np.isinf(est.residuals(np.zeros((3, 3)))))


@pytest.mark.parametrize("factory, k", [(FundamentalEstimator, 7), (HomographyEstimator, 4)])
def test_estimators_return_no_model_for_degenerate_samples(factory, k):
    u = np.linspace(0.0, 500.0, 12)
    line1 = np.column_stack([u, 0.5 * u + 3.0])
    line2 = np.column_stack([u + 2.0, 0.25 * u + 7.0])
    assert factory(line1, line2).estimate(np.arange(k)) == []
    same = np.tile([[100.0, 200.0]], (12, 1))
    assert factory(same, same).estimate(np.arange(k)) == []


def test_essential_estimator_rejects_collinear_samples():
    u = np.linspace(-0.3, 0.3, 12)
    line = np.column_stack([u, 0.5 * u])
    spread = np.random.default_rng(0).uniform(-0.3, 0.3, (12, 2))
    assert EssentialEstimator(line, spread, FOCAL).estimate(np.arange(5)) == []
    assert EssentialEstimator(spread, line, FOCAL).estimate(np.arange(12)) == []


@pytest.mark.parametrize("factory", [FundamentalEstimator, HomographyEstimator])
def test_estimators_validate_input(factory):
    with pytest.raises(ValueError, match="shape"):
        factory(np.zeros((5, 3)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="same number"):
        factory(np.zeros((5, 2)), np.zeros((6, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        factory(np.full((5, 2), np.nan), np.zeros((5, 2)))


# ---------------------------------------------------------------------------------------------------------------
# Synthetic accuracy: noise × outliers
# ---------------------------------------------------------------------------------------------------------------

# (noise px, outlier ratio, rotation band °, translation-direction band °). Measured with this scene generator,
# seeds 0–7, the thresholds of noise_options: the worst rotation / direction errors were 0.02 / 0.07 (0 px, 50 %),
# 0.30 / 0.43 (0.5 px, 50 %), 0.60 / 0.89 (1 px, 50 %), 1.29 / 2.10 (2 px, 50 %), 0.41 / 0.87 (1 px, 0 %),
# 0.33 / 0.90 (1 px, 30 %) and 0.86 / 2.89 (1 px, 70 %). The errors match those of a Sampson fit on the true
# inliers from the true pose (the narrow 43° field of view couples rotation and translation); the bands add a
# margin of about 1.5.
ACCURACY_CASES = [
    (0.0, 0.5, 0.05, 0.2),
    (0.5, 0.5, 0.5, 1.0),
    (1.0, 0.5, 1.0, 1.5),
    (2.0, 0.5, 2.0, 3.5),
    (1.0, 0.0, 0.7, 1.5),
    (1.0, 0.3, 0.7, 1.5),
    (1.0, 0.7, 1.3, 4.5),
]


@pytest.mark.parametrize("noise, outliers, rot_band, dir_band", ACCURACY_CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_essential_accuracy_bands(seed, noise, outliers, rot_band, dir_band):
    s = make_scene(seed, noise=noise, outlier_ratio=outliers)
    r = estimate_essential(s.x1, s.x2, CAMERA, CAMERA, noise_options(noise))
    assert isinstance(r, EssentialResult) and r.success, r.ransac.message
    assert r.E.shape == (3, 3) and r.inlier_mask.shape == (500,) and r.in_front.shape == (500,)
    assert isinstance(r.cam2_from_cam1, Rigid3)
    assert rotation_error_deg(r.cam2_from_cam1.rotation, s.R) < rot_band
    assert direction_error_deg(r.cam2_from_cam1.translation, s.direction) < dir_band
    precision, recall = precision_recall(r.inlier_mask, s.inlier)
    assert precision > 0.9 and recall > 0.9, (precision, recall)
    assert r.in_front.sum() > 0.95 * r.num_inliers  # accepted outliers near their epipolar line may lie behind
    assert not np.any(r.in_front & ~r.inlier_mask)


@pytest.mark.parametrize("noise, outliers", [(0.0, 0.5), (1.0, 0.0), (1.0, 0.3), (1.0, 0.5), (2.0, 0.5), (1.0, 0.7)])
def test_fundamental_inlier_precision_and_recall(noise, outliers):
    s = make_scene(2, noise=noise, outlier_ratio=outliers)
    r = estimate_fundamental(s.x1, s.x2, noise_options(noise))
    assert isinstance(r, FundamentalResult) and r.success, r.ransac.message
    assert isinstance(r.ransac, RansacResult)
    np.testing.assert_allclose(np.linalg.norm(r.F), 1.0)
    assert abs(np.linalg.det(r.F)) < 1e-10
    precision, recall = precision_recall(r.inlier_mask, s.inlier)
    assert precision > 0.9 and recall > 0.9, (precision, recall)
    # The F of the true geometry agrees: its Sampson errors on the found inliers are within the threshold too.
    F_true = np.linalg.inv(K).T @ skew(s.direction) @ s.R @ np.linalg.inv(K)
    assert np.sqrt(np.median(sampson_error(F_true, s.x1[r.inlier_mask], s.x2[r.inlier_mask]))) < max(1.0, 3 * noise)


def test_homography_on_planar_scene():
    s = make_scene(4, noise=0.5, outlier_ratio=0.4, planar=True)
    r = estimate_homography(s.x1, s.x2)
    assert isinstance(r, HomographyResult) and r.success
    precision, recall = precision_recall(r.inlier_mask, s.inlier)
    assert precision > 0.95 and recall > 0.8, (precision, recall)
    # Against the true homography K·(R + t·nᵀ/d)·K⁻¹ of the plane n·X = d: transfer of the true points.
    H_true = K @ (s.R + np.outer(s.t, NORMAL / OFFSET)) @ np.linalg.inv(K)
    clean1 = _project(np.eye(3), np.zeros(3), s.points)[0]
    clean2 = _project(s.R, s.t, s.points)[0]
    for H, tol in ((H_true, 1e-6), (r.H, 1.0)):
        p = np.column_stack([clean1, np.ones(500)]) @ H.T
        np.testing.assert_allclose(p[:, :2] / p[:, 2:], clean2, atol=tol)


def test_estimates_are_seeded():
    s = make_scene(5, noise=1.0, outlier_ratio=0.5)
    a = estimate_essential(s.x1, s.x2, CAMERA, CAMERA, noise_options(1.0, seed=3))
    b = estimate_essential(s.x1, s.x2, CAMERA, CAMERA, noise_options(1.0, seed=3))
    np.testing.assert_array_equal(a.E, b.E)
    np.testing.assert_array_equal(a.inlier_mask, b.inlier_mask)


# ---------------------------------------------------------------------------------------------------------------
# recover_pose
# ---------------------------------------------------------------------------------------------------------------


def test_recover_pose_exact():
    s = make_scene(6, n=100)
    E = skew(s.direction) @ s.R
    pose = recover_pose(E, s.x1, s.x2, CAMERA, CAMERA)
    assert isinstance(pose, RelativePose)
    assert pose.points3d.shape == (100, 3) and pose.in_front.shape == (100,)
    assert pose.triangulation_angle_deg.shape == (100,) and pose.candidate_counts.shape == (4,)
    assert rotation_error_deg(pose.cam2_from_cam1.rotation, s.R) < 1e-6
    np.testing.assert_allclose(pose.cam2_from_cam1.translation, s.direction, atol=1e-8)
    assert pose.in_front.all() and pose.candidate_counts.max() == 100
    np.testing.assert_allclose(pose.points3d, s.points, rtol=1e-6)  # baseline 1, so the scale is right
    centre2 = -s.R.T @ s.t
    a, b = s.points, s.points - centre2
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    np.testing.assert_allclose(pose.triangulation_angle_deg, np.degrees(np.arccos(cos)), atol=1e-6)
    # −E is the same essential matrix.
    pose2 = recover_pose(-E, s.x1, s.x2, CAMERA, CAMERA)
    assert rotation_error_deg(pose2.cam2_from_cam1.rotation, s.R) < 1e-6


def test_recover_pose_with_mask():
    s = make_scene(7, n=50, noise=0.5)
    mask = np.zeros(50, dtype=bool)
    mask[::2] = True
    pose = recover_pose(skew(s.direction) @ s.R, s.x1, s.x2, CAMERA, CAMERA, inlier_mask=mask)
    assert np.all(np.isnan(pose.points3d[~mask])) and np.all(np.isnan(pose.triangulation_angle_deg[~mask]))
    assert not pose.in_front[~mask].any() and pose.in_front[mask].all()
    assert pose.candidate_counts.max() == 25
    none = recover_pose(skew(s.direction) @ s.R, s.x1, s.x2, CAMERA, CAMERA, inlier_mask=np.zeros(50, dtype=bool))
    assert not none.in_front.any() and np.all(np.isnan(none.points3d)) and none.candidate_counts.max() == 0


def test_recover_pose_bad_input():
    s = make_scene(7, n=20)
    E = skew(s.direction) @ s.R
    with pytest.raises(ValueError, match="E"):
        recover_pose(np.eye(4), s.x1, s.x2, CAMERA, CAMERA)
    with pytest.raises(ValueError, match="inlier_mask"):
        recover_pose(E, s.x1, s.x2, CAMERA, CAMERA, inlier_mask=np.ones(19, dtype=bool))
    with pytest.raises(ValueError, match="same number"):
        recover_pose(E, s.x1, s.x2[:-1], CAMERA, CAMERA)
    with pytest.raises(ValueError):
        recover_pose(np.zeros((3, 3)), s.x1, s.x2, CAMERA, CAMERA)  # rank < 2
    with pytest.raises(TypeError, match="camera2"):
        recover_pose(E, s.x1, s.x2, CAMERA, K)


def test_estimate_essential_handles_distortion():
    """Pixels of a distorted camera: unprojection removes the distortion, so the pose is as accurate."""
    s = make_scene(8, n=300, noise=0.3, outlier_ratio=0.3)
    cam = Camera("OPENCV", [FOCAL, FOCAL, CX, CY, -0.15, 0.05, 0.001, -0.001], WIDTH, HEIGHT)
    from raybundle.camera import img_from_cam

    def distort(x):
        y = np.column_stack([(x - [CX, CY]) / FOCAL, np.ones(len(x))])
        return img_from_cam(cam, y).uv

    x1, x2 = distort(s.x1), distort(s.x2)
    r = estimate_essential(x1, x2, cam, cam)
    assert r.success
    assert rotation_error_deg(r.cam2_from_cam1.rotation, s.R) < 0.5
    assert direction_error_deg(r.cam2_from_cam1.translation, s.direction) < 1.5
    assert precision_recall(r.inlier_mask, s.inlier)[1] > 0.9


# ---------------------------------------------------------------------------------------------------------------
# Model selection
# ---------------------------------------------------------------------------------------------------------------


def test_two_view_geometry_calibrated():
    s = make_scene(9, noise=0.5, outlier_ratio=0.3)
    g = estimate_two_view_geometry(s.x1, s.x2, CAMERA, CAMERA)
    assert isinstance(g, TwoViewGeometry)
    assert g.configuration is TwoViewConfiguration.CALIBRATED, g.message
    assert g.F.shape == g.E.shape == (3, 3)
    assert g.inlier_mask.shape == (500,) and g.num_inliers == int(g.inlier_mask.sum())
    assert rotation_error_deg(g.cam2_from_cam1.rotation, s.R) < 0.5
    assert direction_error_deg(g.cam2_from_cam1.translation, s.direction) < 1.0
    assert precision_recall(g.inlier_mask, s.inlier)[0] > 0.95
    assert 3.0 < g.median_triangulation_angle_deg < 12.0
    assert "calibrated" in g.message


def test_two_view_geometry_uncalibrated_without_cameras_or_with_wrong_ones():
    s = make_scene(3, noise=0.5, outlier_ratio=0.3)
    g = estimate_two_view_geometry(s.x1, s.x2)
    assert g.configuration is TwoViewConfiguration.UNCALIBRATED, g.message
    assert g.E is None and g.cam2_from_cam1 is None and g.F is not None
    assert precision_recall(g.inlier_mask, s.inlier)[1] > 0.9
    wrong = Camera("PINHOLE", [600.0, 600.0, CX, CY], WIDTH, HEIGHT)  # true focal 800
    g = estimate_two_view_geometry(s.x1, s.x2, wrong, wrong)
    assert g.configuration is TwoViewConfiguration.UNCALIBRATED, g.message
    assert "do not fit" in g.message


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_two_view_geometry_planar(noise):
    s = make_scene(10, noise=noise, outlier_ratio=0.3, planar=True)
    g = estimate_two_view_geometry(s.x1, s.x2, CAMERA, CAMERA)
    assert g.configuration is TwoViewConfiguration.PLANAR, g.message
    assert g.H is not None and g.cam2_from_cam1 is not None
    precision, recall = precision_recall(g.inlier_mask, s.inlier)
    assert precision > 0.95 and recall > 0.9, (precision, recall)
    # The parallax angle ‖t‖/d: baseline 1 over the plane's distance 7 / ‖n‖.
    assert g.median_triangulation_angle_deg == pytest.approx(np.degrees(np.linalg.norm(NORMAL) / 7.0), abs=0.3)
    g = estimate_two_view_geometry(s.x1, s.x2)
    assert g.configuration is TwoViewConfiguration.PLANAR, g.message
    assert g.cam2_from_cam1 is None and "no cameras" in g.message


@pytest.mark.parametrize("noise", [0.0, 0.5, 1.0])
def test_two_view_geometry_pure_rotation_is_panoramic(noise):
    s = make_scene(11, noise=noise, outlier_ratio=0.3, baseline=0.0)
    g = estimate_two_view_geometry(s.x1, s.x2, CAMERA, CAMERA, noise_options(noise))
    assert g.configuration is TwoViewConfiguration.PANORAMIC, g.message
    assert g.median_triangulation_angle_deg < 0.3
    np.testing.assert_array_equal(g.cam2_from_cam1.translation, np.zeros(3))
    assert rotation_error_deg(g.cam2_from_cam1.rotation, s.R) < 0.1
    precision, recall = precision_recall(g.inlier_mask, s.inlier)
    assert precision > 0.95 and recall > 0.9, (precision, recall)


def test_small_baseline_plane_is_panoramic():
    """A plane seen with a baseline of 1/70 of its distance has ~0.8° of parallax: below 1.5°, so PANORAMIC."""
    s = make_scene(12, noise=0.3, outlier_ratio=0.2, planar=True, baseline=0.1)
    g = estimate_two_view_geometry(s.x1, s.x2, CAMERA, CAMERA)
    assert g.configuration is TwoViewConfiguration.PANORAMIC, g.message
    assert 0.4 < g.median_triangulation_angle_deg < 1.3


@pytest.mark.parametrize("n", [0, 3, 6, 12])
def test_too_few_points_degenerate(n):
    s = make_scene(13, n=max(n, 1))
    x1, x2 = s.x1[:n], s.x2[:n]
    g = estimate_two_view_geometry(x1, x2, CAMERA, CAMERA)
    assert g.configuration is TwoViewConfiguration.DEGENERATE
    assert "degenerate" in g.message and g.num_inliers == 0 and not g.inlier_mask.any()
    assert g.cam2_from_cam1 is None
    if n < 7:
        f = estimate_fundamental(x1, x2)
        assert not f.success and f.F is None and "at least 7" in f.ransac.message
    if n < 5:
        e = estimate_essential(x1, x2, CAMERA, CAMERA)
        assert not e.success and e.E is None and e.cam2_from_cam1 is None and "at least 5" in e.ransac.message
        h = estimate_homography(x1, x2)
        assert not h.success and h.H is None


def test_all_outliers_degenerate():
    rng = np.random.default_rng(14)
    x1 = rng.uniform([0.0, 0.0], [WIDTH - 1, HEIGHT - 1], (150, 2))
    x2 = rng.uniform([0.0, 0.0], [WIDTH - 1, HEIGHT - 1], (150, 2))
    g = estimate_two_view_geometry(x1, x2, CAMERA, CAMERA, TwoViewOptions(max_iterations=2000))
    assert g.configuration is TwoViewConfiguration.DEGENERATE, g.message
    assert "min_inliers" in g.message
    assert "E not fitted" not in g.message  # F ran to max_iterations, which rules nothing out
    # 40 random matches: F and H draw enough samples to rule out 15 inliers before max_iterations, so E (whose
    # inliers would fit one of them) is not fitted.
    g = estimate_two_view_geometry(x1[:40], x2[:40], CAMERA, CAMERA)
    assert g.configuration is TwoViewConfiguration.DEGENERATE, g.message
    assert "E not fitted" in g.message and g.E is None


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_calibrated_pair_with_few_inliers_is_found_where_f_is_not(seed):
    # 80 % outliers: F's 7-point RANSAC runs to max_iterations and finds only 14 to 18 of the 30 inliers, so E
    # must still be fitted (a skip rule on F's count alone lost seed 22).
    s = make_scene(seed, n=150, noise=0.5, outlier_ratio=0.8)
    g = estimate_two_view_geometry(s.x1, s.x2, CAMERA, CAMERA)
    assert g.configuration is TwoViewConfiguration.CALIBRATED, g.message
    assert rotation_error_deg(g.cam2_from_cam1.rotation, s.R) < 1.0
    assert direction_error_deg(g.cam2_from_cam1.translation, s.direction) < 3.0
    precision, recall = precision_recall(g.inlier_mask, s.inlier)
    assert precision > 0.9 and recall > 0.85


def test_collinear_points_fail_without_crashing():
    u = np.linspace(10.0, 600.0, 60)
    x1 = np.column_stack([u, 0.5 * u + 10.0])
    x2 = np.column_stack([u + 5.0, 0.3 * u + 40.0])
    opts = TwoViewOptions(max_iterations=2000)
    f = estimate_fundamental(x1, x2, opts)
    assert not f.success and f.F is None and "degenerate" in f.ransac.message
    h = estimate_homography(x1, x2, opts)
    assert not h.success and h.H is None
    e = estimate_essential(x1, x2, CAMERA, CAMERA, opts)
    assert not e.success and e.cam2_from_cam1 is None
    g = estimate_two_view_geometry(x1, x2, CAMERA, CAMERA, opts)
    assert g.configuration is TwoViewConfiguration.DEGENERATE


@pytest.mark.parametrize(
    "call",
    [
        lambda x1, x2: estimate_fundamental(x1, x2),
        lambda x1, x2: estimate_homography(x1, x2),
        lambda x1, x2: estimate_essential(x1, x2, CAMERA, CAMERA),
        lambda x1, x2: estimate_two_view_geometry(x1, x2),
        lambda x1, x2: estimate_two_view_geometry(x1, x2, CAMERA, CAMERA),
        lambda x1, x2: recover_pose(np.eye(3)[[1, 0, 2]] - np.eye(3), x1, x2, CAMERA, CAMERA),
    ],
)
def test_bad_input_raises_value_error(call):
    s = make_scene(15, n=30)
    with pytest.raises(ValueError, match="non-finite"):
        call(np.where(np.arange(30)[:, None] == 4, np.nan, s.x1), s.x2)
    with pytest.raises(ValueError, match="non-finite"):
        call(s.x1, np.where(np.arange(30)[:, None] == 7, np.inf, s.x2))
    with pytest.raises(ValueError, match="shape"):
        call(s.x1[:, :1], s.x2)
    with pytest.raises(ValueError, match="shape"):
        call(s.x1.ravel(), s.x2)
    with pytest.raises(ValueError, match="same number"):
        call(s.x1, s.x2[:20])


def test_cameras_both_or_neither():
    s = make_scene(15, n=30)
    with pytest.raises(ValueError, match="both cameras"):
        estimate_two_view_geometry(s.x1, s.x2, CAMERA, None)
    with pytest.raises(TypeError, match="camera1"):
        estimate_essential(s.x1, s.x2, K, CAMERA)


# ---------------------------------------------------------------------------------------------------------------
# Real data
# ---------------------------------------------------------------------------------------------------------------


def test_unity_hall_relative_pose(test_data, repo_data):
    import cv2

    from raybundle.io.matching_txt import read_matching_txt

    folder = test_data / "wpi_rbe549_p3data_unityhall"
    Kmat = np.loadtxt(repo_data / "unityhall" / "calibration.txt")
    cam = Camera("PINHOLE", [Kmat[0, 0], Kmat[1, 1], Kmat[0, 2], Kmat[1, 2]], 800, 600)
    pair = read_matching_txt(folder / "matching1.txt")[(1, 2)]
    assert len(pair) == 672
    r = estimate_essential(pair.xy1, pair.xy2, cam, cam)
    assert r.success
    assert r.num_inliers > 450  # measured 546 of 672 (81 %)
    assert r.in_front.sum() > 0.95 * r.num_inliers  # measured 99.6 %
    pose = recover_pose(r.E, pair.xy1, pair.xy2, cam, cam, r.inlier_mask)
    assert rotation_error_deg(pose.cam2_from_cam1.rotation, r.cam2_from_cam1.rotation) < 1e-9
    assert np.sort(pose.candidate_counts)[-2] < 0.5 * pose.candidate_counts.max()  # a clear winner
    E_cv, mask = cv2.findEssentialMat(pair.xy1, pair.xy2, Kmat, cv2.RANSAC, 0.999, 1.0)
    _, R_cv, t_cv, _ = cv2.recoverPose(E_cv, pair.xy1, pair.xy2, Kmat, mask=mask.copy())
    assert rotation_error_deg(r.cam2_from_cam1.rotation, R_cv) < 2.0  # measured 0.54°
    assert direction_error_deg(r.cam2_from_cam1.translation, t_cv.ravel()) < 8.0  # measured 2.7°
    g = estimate_two_view_geometry(pair.xy1, pair.xy2, cam, cam)
    assert g.configuration is TwoViewConfiguration.CALIBRATED, g.message


def test_leuven_sift_relative_pose(test_data):
    import cv2

    folder = test_data / "opencv_samples_leuven_pair"
    # essential_mat_data.txt: the two image names, then the 3×3 K row by row.
    lines = (folder / "essential_mat_data.txt").read_text().split("\n")
    assert lines[:2] == ["leuvenA.jpg", "leuvenB.jpg"]
    Kmat = np.array([[float(v) for v in line.split()] for line in lines[2:5]])
    image1 = cv2.imread(str(folder / lines[0]), cv2.IMREAD_GRAYSCALE)
    image2 = cv2.imread(str(folder / lines[1]), cv2.IMREAD_GRAYSCALE)
    sift = cv2.SIFT_create()
    kp1, d1 = sift.detectAndCompute(image1, None)
    kp2, d2 = sift.detectAndCompute(image2, None)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    x1 = np.array([kp1[m.queryIdx].pt for m in good], dtype=np.float64)
    x2 = np.array([kp2[m.trainIdx].pt for m in good], dtype=np.float64)
    assert len(good) > 200  # measured 345
    cam = Camera("PINHOLE", [Kmat[0, 0], Kmat[1, 1], Kmat[0, 2], Kmat[1, 2]], image1.shape[1], image1.shape[0])
    r = estimate_essential(x1, x2, cam, cam)
    assert r.success
    assert r.num_inliers > 0.5 * len(good)  # measured 232 of 345
    assert r.in_front.sum() > 0.95 * r.num_inliers  # measured 99.6 %
    E_cv, mask = cv2.findEssentialMat(x1, x2, Kmat, cv2.RANSAC, 0.999, 1.0)
    _, R_cv, t_cv, _ = cv2.recoverPose(E_cv, x1, x2, Kmat, mask=mask.copy())
    assert rotation_error_deg(r.cam2_from_cam1.rotation, R_cv) < 2.0  # measured 0.42° of a 23° rotation
    assert direction_error_deg(r.cam2_from_cam1.translation, t_cv.ravel()) < 5.0  # measured 0.9°
