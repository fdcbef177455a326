"""Tests for raybundle.io.nerf: transforms.json frames, the OpenGL camera convention, intrinsics, lego poses,
and the reader (round trip, the real lego file in tests/data, errors with their line)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io.nerf import camera_to_nerf, read_transforms_json, write_transforms_json
from raybundle.scene.reconstruction import Reconstruction
from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
from raybundle.synthetic.bundle import make_problem


def _rec(model: str = "OPENCV", shared: bool = True) -> Reconstruction:
    scene = make_problem(num_cameras=5, num_points=60, camera_model=model, shared_intrinsics=shared, seed=4)
    rec = reconstruction_from_bundle_problem(scene.ground_truth)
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


# ------------------------------------------------------------------------------------------------ reading

LEGO = Path(__file__).resolve().parents[1] / "data" / "nerf_synthetic_lego_train" / "transforms_train.json"


@pytest.mark.parametrize("model, shared", [("OPENCV", True), ("PINHOLE", False), ("SIMPLE_RADIAL", True)])
def test_writer_reader_round_trip(tmp_path, model, shared):
    rec = _rec(model, shared)
    write_transforms_json(rec, tmp_path / "transforms.json", image_folder="images")
    frames = read_transforms_json(tmp_path / "transforms.json")
    ids = rec.registered_image_ids()
    assert list(frames) == [rec.images[i].name for i in ids]
    for i in ids:
        img = rec.images[i]
        frame = frames[img.name]
        camera, pose = frame  # a (Camera, Rigid3) tuple
        assert camera is frame.camera and pose is frame.cam_from_world
        np.testing.assert_allclose(pose.rotation, img.cam_from_world.rotation, atol=1e-12)
        np.testing.assert_allclose(pose.translation, img.cam_from_world.translation, atol=1e-9)
        ours = rec.camera(img.camera_id)
        spec = lambda c: get_camera_model(c.model).expand @ c.params  # noqa: E731
        np.testing.assert_allclose(spec(camera), spec(ours), atol=1e-12)
        assert (camera.width, camera.height) == (ours.width, ours.height)


def test_reads_the_lego_frames():
    frames = read_transforms_json(LEGO, image_size=(800, 800))
    assert len(frames) == 80 and list(frames)[:3] == ["r_0.png", "r_1.png", "r_2.png"]
    cam = frames["r_0.png"].camera
    assert cam.model == "SIMPLE_PINHOLE" and (cam.width, cam.height) == (800, 800)
    np.testing.assert_allclose(cam.params, [400 / np.tan(0.6911112070083618 / 2), 399.5, 399.5])
    src = json.loads(LEGO.read_text())["frames"][0]
    np.testing.assert_allclose(frames["r_0.png"].cam_from_world.inverse().translation,
                               np.array(src["transform_matrix"])[:3, 3], atol=1e-12)


def test_lego_cameras_look_at_the_origin():
    """Known geometry: every lego camera sits about 4 units from the origin, and its +z axis (raybundle's optical
    axis) passes through the origin, which projects to the image centre."""
    for frame in read_transforms_json(LEGO, image_size=(800, 800)).values():
        pose = frame.cam_from_world
        R = pose.rotation
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.norm(pose.inverse().translation) == pytest.approx(4.03, abs=0.01)
        origin = pose.apply(np.zeros(3))
        assert origin[2] > 3.9  # in front, along +z
        np.testing.assert_allclose(origin[:2], 0.0, atol=1e-5)
        # world "up" (+z in Blender) points up in the image: raybundle's y (down) has a negative component.
        assert R[1] @ [0.0, 0.0, 1.0] < 0


def test_image_size_from_the_image_header(tmp_path):
    from PIL import Image

    doc = {"camera_angle_x": 0.5, "frames": [{"file_path": "./train/r_0", "transform_matrix": np.eye(4).tolist()}]}
    (tmp_path / "t.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"t\.json:1: .*no w/h given"):
        read_transforms_json(tmp_path / "t.json")
    (tmp_path / "train").mkdir()
    Image.new("RGBA", (64, 48)).save(tmp_path / "train" / "r_0.png")
    cam = read_transforms_json(tmp_path / "t.json")["r_0.png"].camera
    assert (cam.width, cam.height) == (64, 48) and cam.params[1:].tolist() == [31.5, 23.5]


def _doc_with(tmp_path, **frame_changes) -> Path:
    frame = {"file_path": "a.png", "transform_matrix": np.eye(4).tolist(), **frame_changes}
    doc = {"fl_x": 100.0, "w": 64, "h": 48, "frames": [{"file_path": "b.png", "transform_matrix": np.eye(4).tolist()},
                                                        frame]}
    path = tmp_path / "t.json"
    path.write_text(json.dumps(doc, indent=1))
    return path


@pytest.mark.parametrize("changes, match", [
    ({"transform_matrix": [[1, 0], [0, 1]]}, "4 × 4"),
    ({"transform_matrix": (2 * np.eye(4)).tolist()}, "last row"),
    ({"transform_matrix": np.diag([1.0, 1.0, 2.0, 1.0]).tolist()}, "not a rotation"),
    ({"transform_matrix": np.diag([1.0, 1.0, -1.0, 1.0]).tolist()}, "reflection"),
    ({"file_path": "b.png"}, "appears twice"),
    ({"camera_model": "OPENCV_FISHEYE"}, "not supported"),
    ({"k3": 0.1}, "no k3"),
    ({"fl_x": -1}, "fl_x must be a positive"),
])
def test_malformed_frames_name_the_line(tmp_path, changes, match):
    path = _doc_with(tmp_path, **changes)
    starts = [i for i, line in enumerate(path.read_text().splitlines(), 1) if '"file_path"' in line]
    start = starts[1] - 1  # the line of the second frame's "{"
    with pytest.raises(InputError, match=rf"t\.json:{start}: frames\[1\] .*{match}"):
        read_transforms_json(path)


def test_bad_documents(tmp_path):
    path = tmp_path / "t.json"
    path.write_text('{"frames": [\n  {"file_path": "a"},\n  oops\n]}')
    with pytest.raises(InputError, match=r"t\.json:3: not valid JSON"):
        read_transforms_json(path)
    path.write_text('{"camera_angle_x": 1}')
    with pytest.raises(InputError, match="'frames' list"):
        read_transforms_json(path)
    path.write_text('{"frames": [\n{"transform_matrix": []}]}')
    with pytest.raises(InputError, match=r"t\.json:2: frames\[0\] has no file_path"):
        read_transforms_json(path)
    with pytest.raises(MissingInputError):
        read_transforms_json(tmp_path / "missing.json")



def test_the_json_is_strict(tmp_path):
    """Cameras and poses refuse NaN when made; a value changed in place afterwards is refused on writing, and
    the earlier file is left as it was."""
    rec = _rec()
    write_transforms_json(rec, tmp_path / "t.json")
    before = (tmp_path / "t.json").read_bytes()
    rec.cameras[1].params[0] = np.inf
    with np.errstate(invalid="ignore"), pytest.raises(ValueError, match=r"t\.json: not written, a camera or pose"):
        write_transforms_json(rec, tmp_path / "t.json")
    assert (tmp_path / "t.json").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["t.json"]
