"""The numba absolute-pose kernels against the numpy projection they replace in RANSAC's inner loop."""

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import img_from_cam
from raybundle.geometry import _pose_kernels
from raybundle.geometry.rotation import rotvec_to_matrix


def test_pose_squared_errors_match_numpy_projection_with_distortion():
    rng = np.random.default_rng(3)
    camera = Camera("OPENCV", np.array([700.0, 710.0, 320.0, 240.0, -0.1, 0.02, 1e-3, -2e-3]), 640, 480)
    R, t = rotvec_to_matrix(np.array([0.1, -0.2, 0.05])), np.array([0.3, -0.1, 5.0])
    X = rng.uniform(-2.0, 2.0, (200, 3))
    X[:5] = (np.array([0.0, 0.0, -1.0]) - t) @ R  # camera-frame depth −1: behind the camera
    uv = rng.uniform(0.0, 640.0, (200, 2))
    out = np.empty(200)
    general = get_camera_model(camera.model).expand @ camera.params
    _pose_kernels.pose_squared_errors(general, R, t, X, uv, out)
    expected = np.sum((img_from_cam(camera, X @ R.T + t).uv - uv) ** 2, axis=1)
    assert np.all(np.isinf(out[:5]))
    np.testing.assert_allclose(out[5:], expected[5:], rtol=1e-12)


def test_pnp_batch_picks_the_p3p_pose_that_fits_the_fourth_point():
    from raybundle.geometry.absolute_pose import AbsolutePoseEstimator
    from raybundle.geometry.pnp import p3p

    rng = np.random.default_rng(4)
    camera = Camera("PINHOLE", np.array([600.0, 600.0, 320.0, 240.0]), 640, 480)
    R, t = rotvec_to_matrix(np.array([0.2, 0.1, -0.3])), np.array([0.1, 0.2, 6.0])
    X = rng.uniform(-2.0, 2.0, (60, 3))
    uv = img_from_cam(camera, X @ R.T + t).uv + rng.normal(0.0, 0.5, (60, 2))
    est = AbsolutePoseEstimator(X, uv, camera)
    samples = np.array([rng.choice(60, 4, replace=False) for _ in range(20)])
    samples[0, :3] = [5, 5, 5]  # a degenerate sample (repeated point) gives no pose
    models, owner = est.estimate_batch(samples)
    assert 0 not in owner.tolist() and len(models) == len(owner) >= 15
    for model, b in zip(models, owner.tolist(), strict=True):
        s = samples[b]
        candidates = p3p(X[s[:3]], est.bearings[s[:3]])
        fourth = [np.sum((img_from_cam(camera, X[s[3:]] @ c.R.T + c.t).uv - uv[s[3:]]) ** 2) for c in candidates]
        expected = candidates[int(np.argmin(fourth))]
        np.testing.assert_allclose(model[:, :3], expected.R, atol=1e-12)
        np.testing.assert_allclose(model[:, 3], expected.t, atol=1e-12)
    sq = est.residuals_batch(models)
    for m in range(len(models)):
        np.testing.assert_allclose(sq[m], est.residuals(models[m]), rtol=1e-12)
