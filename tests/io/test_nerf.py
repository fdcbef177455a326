"""Tests for raybundle.io.nerf: transforms.json frames, the OpenGL camera convention, intrinsics, lego poses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from raybundle.geometry.rigid import Rigid3
from raybundle.io.nerf import camera_to_nerf, write_transforms_json
from raybundle.sfm.reconstruction import Reconstruction
from raybundle.synthetic import make_problem
from raybundle.types import Camera


def _rec(model: str = "OPENCV", shared: bool = True) -> Reconstruction:
    scene = make_problem(num_cameras=5, num_points=60, camera_model=model, shared_intrinsics=shared, seed=4)
    rec = Reconstruction.from_bundle_problem(scene.ground_truth)
    rec.add_image("unregistered.png", 1, np.zeros((0, 2)))
    return rec


def test_frames_shape_and_keys(tmp_path):
    rec = _rec()
    write_transforms_json(rec, tmp_path / "transforms.json", image_folder="images")
    doc = json.loads((tmp_path / "transforms.json").read_text())
    assert {"fl_x", "fl_y", "cx", "cy", "w", "h", "camera_model", "k1", "k2", "p1", "p2", "frames"} <= doc.keys()
    assert doc["camera_model"] == "OPENCV" and (doc["w"], doc["h"]) == (1024, 768)
    assert len(doc["frames"]) == 5  # the unregistered image is left out
    for frame, iid in zip(doc["frames"], rec.registered_image_ids(), strict=True):
        assert frame["file_path"] == f"images/{rec.images[iid].name}" and frame["colmap_im_id"] == iid
        M = np.array(frame["transform_matrix"])
        assert M.shape == (4, 4) and M[3].tolist() == [0, 0, 0, 1]
        np.testing.assert_allclose(M[:3, :3].T @ M[:3, :3], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(M[:3, 3], rec.images[iid].projection_center(), atol=1e-12)
    cam = rec.cameras[1]
    assert doc["cx"] == pytest.approx(cam.params[2] + 0.5) and doc["k1"] == pytest.approx(cam.params[4])


def test_opengl_projection_matches_ours(tmp_path):
    """Projecting with the written matrix in the OpenGL convention gives our pixels + 0.5 (pinhole)."""
    rec = _rec("PINHOLE", shared=False)
    write_transforms_json(rec, tmp_path / "t.json", image_folder="")
    doc = json.loads((tmp_path / "t.json").read_text())
    assert "fl_x" not in doc  # per-frame intrinsics when cameras differ
    table = rec.observations()
    for frame in doc["frames"]:
        assert frame["camera_model"] == "PINHOLE" and "k1" not in frame
        iid = frame["colmap_im_id"]
        assert frame["file_path"] == rec.images[iid].name
        w2c = np.linalg.inv(np.array(frame["transform_matrix"]))
        rows = table.image_ids == iid
        X = np.stack([rec.points[p].xyz for p in table.point_ids[rows]])
        x = X @ w2c[:3, :3].T + w2c[:3, 3]
        assert np.all(x[:, 2] < 0)  # OpenGL cameras look down −z
        u = frame["fl_x"] * x[:, 0] / -x[:, 2] + frame["cx"]
        v = -frame["fl_y"] * x[:, 1] / -x[:, 2] + frame["cy"]
        cam = rec.cameras[rec.images[iid].camera_id]
        pc = rec.images[iid].cam_from_world.apply(X)
        ours = cam.params[:2] * pc[:, :2] / pc[:, 2:] + cam.params[2:4]
        np.testing.assert_allclose(np.column_stack([u, v]), ours + 0.5, atol=1e-9)


def test_lego_poses_round_trip(test_data, tmp_path):
    """Poses of the NeRF lego scene, read into a Reconstruction and written again, come back unchanged."""
    src = json.loads((test_data / "nerf_synthetic_lego_train" / "transforms_train.json").read_text())
    w = h = 800
    f = 0.5 * w / np.tan(0.5 * src["camera_angle_x"])
    rec = Reconstruction()
    cid = rec.add_camera(Camera("SIMPLE_PINHOLE", [f, w / 2 - 0.5, h / 2 - 0.5], w, h))
    for frame in src["frames"]:
        c2w = np.array(frame["transform_matrix"]) @ np.diag([1.0, -1.0, -1.0, 1.0])
        R = c2w[:3, :3]
        u, _, vt = np.linalg.svd(R)  # the file holds float32 values; re-orthonormalise
        R = u @ vt
        rec.add_image(frame["file_path"].removeprefix("./train/") + ".png", cid, np.zeros((0, 2)),
                      cam_from_world=Rigid3(R.T, -R.T @ c2w[:3, 3]))
    write_transforms_json(rec, tmp_path / "transforms.json", image_folder="./train")
    out = json.loads((tmp_path / "transforms.json").read_text())
    assert out["fl_x"] == pytest.approx(1111.1110311937682) and out["cx"] == 400.0 and out["w"] == 800
    assert len(out["frames"]) == len(src["frames"]) == 80
    for a, b in zip(src["frames"], out["frames"], strict=True):
        assert b["file_path"] == a["file_path"] + ".png"
        np.testing.assert_allclose(b["transform_matrix"], a["transform_matrix"], atol=1e-6)


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="camera model BAL cannot be written"):
        camera_to_nerf(Camera("BAL", [500.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="positive image size"):
        camera_to_nerf(Camera("PINHOLE", [500.0, 500.0, 1.0, 1.0]))
    rec = Reconstruction()
    rec.add_camera(Camera("PINHOLE", [500.0, 500.0, 1.0, 1.0], 4, 4))
    with pytest.raises(ValueError, match="no registered image"):
        write_transforms_json(rec, tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()
    rec.add_image("a.png", 1, np.zeros((0, 2)), cam_from_world=Rigid3.identity())
    rec.cameras[1] = Camera("BAL", [500.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="BAL"):
        write_transforms_json(rec, tmp_path / "t.json")


def test_simple_radial_maps_to_opencv():
    d = camera_to_nerf(Camera("SIMPLE_RADIAL", [500.0, 10.0, 20.0, 0.03], 40, 30))
    assert d == {"fl_x": 500.0, "fl_y": 500.0, "cx": 10.5, "cy": 20.5, "w": 40, "h": 30, "camera_model": "OPENCV",
                 "k1": 0.03, "k2": 0.0, "p1": 0.0, "p2": 0.0}
