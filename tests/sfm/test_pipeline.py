"""The whole pipeline on real photographs with ground-truth cameras (Middlebury templeSparseRing)."""

import numpy as np
import pytest

from raybundle.io.images import list_images
from raybundle.io.middlebury import read_middlebury_par
from raybundle.registration.evaluate import align_and_compare_poses
from raybundle.sfm.pipeline import SfmOptions, camera_from_calibration, camera_from_prior, reconstruct_images


def test_temple_sparse_ring_against_ground_truth(test_data, tmp_path):
    folder = test_data / "middlebury_templeSparseRing"
    truth = read_middlebury_par(folder / "templeSR_par.txt")
    result = reconstruct_images(list_images(folder), SfmOptions(), workspace=str(tmp_path))
    rec = result.mapping.best
    # The sparse ring's 22.5° steps and weak texture are hard for SIFT: COLMAP registers 13 of 16 here, we all 16
    # in one model. The 1.2·max(w, h) focal prior is half the true one, so the pairs' rotations are biased alike
    # and the ring's loop does not close: the view-graph filter drops the pair that closes it, and without that
    # pair the mapper made two models (13 + 3); the pipeline then maps again with every pair.
    assert rec.num_registered_images == 16 and len(result.mapping.models) == 1
    assert result.pairs["view_graph"]["num_pairs"] == result.match_statistics["num_pairs_verified"]
    poses = {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()}
    cmp = align_and_compare_poses(poses, {name: cam.cam_from_world for name, cam in truth.items()})
    ring_radius = np.median(np.linalg.norm(np.stack([c.cam_from_world.inverse().translation
                                                      for c in truth.values()]), axis=1))
    assert cmp.median_rotation_error_deg < 1.5  # pycolmap 4.2.1 with defaults: 1.09° on this machine
    assert cmp.median_center_error < 0.02 * ring_radius
    f_true = truth["templeSR0001.png"].K[0, 0]
    assert abs(rec.cameras[1].params[0] / f_true - 1) < 0.05  # self-calibrated from a 1.2·max(w, h) prior


def test_camera_helpers():
    cam = camera_from_prior("SIMPLE_RADIAL", 700.0, 640, 480)
    np.testing.assert_allclose(cam.params, [700.0, 319.5, 239.5, 0.0])
    K = np.array([[500.0, 0, 300], [0, 510.0, 200], [0, 0, 1]])
    np.testing.assert_allclose(camera_from_calibration(K, "PINHOLE", 640, 480).params, [500, 510, 300, 200])
    np.testing.assert_allclose(camera_from_calibration(K, "SIMPLE_PINHOLE", 640, 480).params, [505, 300, 200])
    with pytest.raises(ValueError):
        camera_from_prior("NOPE", 1.0, 2, 2)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="matcher"):
        SfmOptions(matcher="vocab").check()
    with pytest.raises(ValueError, match="max_num_features"):
        SfmOptions(max_num_features=0).check()


def test_focal_prior_from_the_pairs_fundamental_matrices():
    from types import SimpleNamespace

    from raybundle.geometry.rotation import rotvec_to_matrix, skew
    from raybundle.sfm.pipeline import _focal_priors_from_pairs

    f, w, h = 900.0, 800, 600
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    rng = np.random.default_rng(0)
    pairs = {}
    for k in range(4):  # general motions: not the critical ring configuration
        R = rotvec_to_matrix(rng.normal(0, 0.15, 3))
        t = rng.normal(0, 1, 3)
        F = np.linalg.inv(K).T @ skew(t) @ R @ np.linalg.inv(K)
        pairs[(0, k + 1)] = SimpleNamespace(geometry=SimpleNamespace(F=F))
    cameras = {1: camera_from_prior("SIMPLE_RADIAL", 1.2 * w, w, h)}
    lines = []
    _focal_priors_from_pairs(cameras, [1] * 5, [None] * 5, SimpleNamespace(pairs=pairs), lines.append)
    assert cameras[1].params[0] == pytest.approx(f, rel=1e-6)
    assert "median of 4 pairs" in lines[0]
    exif = {1: camera_from_prior("SIMPLE_RADIAL", 1.2 * w, w, h)}
    _focal_priors_from_pairs(exif, [1] * 5, [700.0] * 5, SimpleNamespace(pairs=pairs), lines.append)
    assert exif[1].params[0] == 1.2 * w  # an EXIF prior is kept


def test_feature_options_and_presets():
    from raybundle.features.detect import FeatureOptions
    from raybundle.sfm.pipeline import preset_options

    assert SfmOptions().feature_options() == FeatureOptions()
    assert SfmOptions(max_num_features=100).feature_options().max_num_features == 100
    opts = SfmOptions(features=FeatureOptions(upright=True, max_image_size=800))
    assert opts.feature_options().upright and opts.feature_options().max_image_size == 800
    with pytest.raises(ValueError, match="max_image_size"):
        SfmOptions(features=FeatureOptions(max_image_size=0)).check()
    with pytest.raises(ValueError, match="features"):
        SfmOptions(features={"upright": True}).check()
    fast = preset_options("fast", matcher="sequential")
    assert fast.matcher == "sequential" and fast.features.max_image_size == 1600
    assert preset_options("default") == SfmOptions()
    with pytest.raises(ValueError, match="preset"):
        preset_options("turbo")
