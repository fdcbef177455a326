"""Undistortion into a dense workspace, against OpenCV's projection of the same points."""

from __future__ import annotations

import cv2
import numpy as np

from raybundle.camera.camera import Camera
from raybundle.dense.undistort import UndistortOptions, pinhole_camera, undistort
from raybundle.dense.workspace import Workspace
from raybundle.geometry.rigid import Rigid3
from raybundle.io.colmap import read_model
from raybundle.scene.reconstruction import Reconstruction


def _checker(w, h, k_dist, cam_k):
    """A distorted image of a fine chequerboard plane at z = 1 in front of an OPENCV camera, made by warping the
    undistorted picture with OpenCV's own distortion (independent of raybundle's maps)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    und = cv2.undistortPoints(np.dstack([xs, ys]).reshape(-1, 1, 2), cam_k, k_dist, P=cam_k).reshape(h, w, 2)
    board = (((und[..., 0] // 8) + (und[..., 1] // 8)) % 2 * 200 + 30).astype(np.uint8)
    return np.dstack([board] * 3)


def test_radial_images_become_pinhole_and_points_keep_their_pixels(tmp_path):
    w, h = 160, 120
    params = [150.0, 152.0, 79.5, 59.5, -0.2, 0.05, 0.001, -0.002]
    cam = Camera("OPENCV", params, w, h)
    K = np.array([[150.0, 0, 79.5], [0, 152.0, 59.5], [0, 0, 1]])
    dist = np.array(params[4:])
    rec = Reconstruction()
    cid = rec.add_camera(cam)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.4, 0.4, 30), rng.uniform(-0.3, 0.3, 30), np.full(30, 1.0)])
    proj, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    iid = rec.add_image("a.png", cid, proj.reshape(-1, 2), cam_from_world=Rigid3.identity())
    for k in range(30):
        rec.add_point(pts[k], [(iid, k)])
    (tmp_path / "in").mkdir()
    cv2.imwrite(str(tmp_path / "in" / "a.png"), _checker(w, h, dist, K))
    summary = undistort(rec, tmp_path / "in", tmp_path / "dense")
    ws = Workspace(tmp_path / "dense")
    model = read_model(ws.sparse_dir)
    new = model.cameras[cid]
    assert new.model == "PINHOLE"
    np.testing.assert_allclose(new.params, [150.0, 152.0, 79.5, 59.5], atol=1e-9)
    # Undistorted keypoints are the pinhole projections of the points.
    pinhole = pts[:, :2] / pts[:, 2:] * [150.0, 152.0] + [79.5, 59.5]
    np.testing.assert_allclose(model.images[iid].keypoints, pinhole, atol=1e-3)
    # The undistorted image is the straight chequerboard.
    out = cv2.imread(ws.image_path("a.png"), cv2.IMREAD_GRAYSCALE).astype(float)
    ys, xs = np.mgrid[0:h, 0:w]
    expected = (((xs // 8) + (ys // 8)) % 2 * 200 + 30).astype(float)
    interior = (np.abs(xs % 8 - 3.5) < 2.5) & (np.abs(ys % 8 - 3.5) < 2.5)
    assert np.median(np.abs(out - expected)[interior]) < 2.0
    assert not summary.skipped


def test_missing_image_is_skipped_and_scaling_keeps_pixel_edges(tmp_path):
    cam = Camera("SIMPLE_RADIAL", [100.0, 63.5, 47.5, 0.0], 128, 96)
    small = pinhole_camera(cam, 64)
    assert (small.width, small.height) == (64, 48)
    np.testing.assert_allclose(small.params, [50.0, 50.0, 31.5, 23.5])
    rec = Reconstruction()
    cid = rec.add_camera(cam)
    a = rec.add_image("a.png", cid, np.zeros((1, 2)), cam_from_world=Rigid3.identity())
    b = rec.add_image("b.png", cid, np.zeros((1, 2)), cam_from_world=Rigid3.identity())
    rec.add_point([0, 0, 1.0], [(a, 0), (b, 0)])
    (tmp_path / "in").mkdir()
    cv2.imwrite(str(tmp_path / "in" / "a.png"), np.full((96, 128, 3), 100, np.uint8))
    summary = undistort(rec, tmp_path / "in", tmp_path / "dense", UndistortOptions(max_image_size=64))
    assert list(summary.skipped) == ["b.png"]
    assert summary.reconstruction.registered_image_ids() == [a]
    assert cv2.imread(str(tmp_path / "dense" / "images" / "a.png")).shape == (48, 64, 3)
