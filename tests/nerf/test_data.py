"""raybundle.nerf.data: rays against a hand pinhole and the camera model, the loaders on the lego subset and on a
small sparse model, the unit box, downscaling and compositing, and the bad-input errors."""

from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pytest
from PIL import Image

from raybundle.camera.camera import Camera
from raybundle.camera.projection import img_from_cam
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.nerf.data import DataOptions, load_dataset, load_sparse_model, load_transforms, pixel_rays

pytest.importorskip("torch")


def test_pixel_rays_match_a_hand_computed_pinhole():
    cam = Camera("PINHOLE", [50.0, 60.0, 19.5, 14.5], 40, 30)
    pose = Rigid3.from_rotvec([0.1, -0.2, 0.3], [0.5, -1.0, 2.0])
    o, d = pixel_rays(cam, pose)
    assert o.shape == d.shape == (1200, 3)
    centre = -pose.rotation.T @ pose.translation
    np.testing.assert_allclose(o, np.broadcast_to(centre, o.shape), atol=1e-12)
    for v, u in [(0, 0), (14, 19), (29, 39), (7, 31)]:
        ray_cam = np.array([(u - 19.5) / 50.0, (v - 14.5) / 60.0, 1.0])
        expect = pose.rotation.T @ ray_cam
        np.testing.assert_allclose(d[v * 40 + u], expect / np.linalg.norm(expect), atol=1e-12)


def test_pixel_rays_reproject_to_their_pixels_through_a_distorted_camera():
    cam = Camera("OPENCV", [300.0, 310.0, 40.0, 30.0, -0.2, 0.05, 0.001, -0.002], 80, 60)
    pose = Rigid3.from_rotvec([0.3, 0.1, -0.1], [0.2, 0.1, 1.0])
    o, d = pixel_rays(cam, pose)
    pts_world = o + 3.0 * d
    uv = img_from_cam(cam, pose.apply(pts_world)).uv
    v, u = np.mgrid[0:60, 0:80]
    np.testing.assert_allclose(uv, np.column_stack([u.ravel(), v.ravel()]), atol=1e-6)


def test_lego_subset_loads_with_the_blender_intrinsics_and_the_unit_box(test_data):
    ds = load_transforms(str(test_data / "lego_tiny"))
    assert len(ds) == 16 and ds.images.shape == (16, 100, 100, 3)
    fx = 0.5 * 100 / math.tan(0.5 * 0.6911112070083618)
    assert ds.cameras[0].model == "PINHOLE"
    np.testing.assert_allclose(ds.cameras[0].params, [fx, fx, 49.5, 49.5])
    # White background under the transparent corners; the object is darker.
    np.testing.assert_allclose(ds.images[:, 0, 0], 1.0)
    assert ds.images[:, 40:60, 40:60].mean() < 0.9
    # The lego cameras sit about 4.03 from the origin, looking at it: the box centre is near the origin and every
    # camera lies outside the unit box, at the same distance from its centre.
    centres = np.array([-p.rotation.T @ p.translation for p in ds.cam_from_scene])
    dist = np.linalg.norm(centres, axis=1)
    assert np.all(dist > 1.5) and np.ptp(dist) < 1e-3
    np.testing.assert_allclose(dist * ds.scale**-1, 4.0311, atol=2e-3)
    assert np.linalg.norm(ds.center) < 0.05 and 0 < ds.near < ds.far


def test_downscale_averages_premultiplied_area_like_opencv(test_data):
    full = load_transforms(str(test_data / "lego_tiny"))
    half = load_transforms(str(test_data / "lego_tiny"), DataOptions(downscale=4))
    assert half.images.shape == (16, 25, 25, 3)
    # Compositing is linear, so area-averaging the composited image is the same as compositing the average.
    ref = cv2.resize(full.images[3], (25, 25), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(half.images[3], ref, atol=2e-6)
    g = half.cameras[0].params
    np.testing.assert_allclose(g, [full.cameras[0].params[0] / 4, full.cameras[0].params[1] / 4, 12.0, 12.0])


def test_background_is_composited_under_alpha(test_data):
    black = load_transforms(str(test_data / "lego_tiny"), DataOptions(background=(0.0, 0.0, 0.0)))
    white = load_transforms(str(test_data / "lego_tiny"))
    rgba = np.asarray(Image.open(test_data / "lego_tiny" / "train" / "r_0.png"), np.float32) / 255
    np.testing.assert_allclose(black.images[0], rgba[..., :3] * rgba[..., 3:], atol=1e-6)
    np.testing.assert_allclose(white.images[0] - black.images[0], np.repeat(1 - rgba[..., 3:], 3, -1), atol=1e-6)


def test_folder_prefers_transforms_train_and_holdout_splits(tmp_path, test_data):
    folder = tmp_path / "lego"
    shutil.copytree(test_data / "lego_tiny", folder)
    doc = json.loads((folder / "transforms_train.json").read_text())
    (folder / "transforms.json").write_text(json.dumps({**doc, "frames": doc["frames"][:3]}))
    assert len(load_dataset(str(folder))) == 16
    assert len(load_dataset(str(folder), DataOptions(transforms="transforms.json"))) == 3
    train, held = load_dataset(str(folder)).split(8)
    assert held.names == ["r_0.png", "r_40.png"] and len(train) == 14


def _write_frames(folder, frames, sizes=None):
    (folder / "img").mkdir(parents=True, exist_ok=True)
    out = []
    for k, f in enumerate(frames):
        w, h = sizes[k] if sizes else (8, 6)
        Image.fromarray(np.full((h, w, 3), 40 * k, np.uint8)).save(folder / "img" / f"f{k}.png")
        out.append({"file_path": f"img/f{k}.png", "transform_matrix": f})
    (folder / "transforms.json").write_text(json.dumps({"fl_x": 10.0, "fl_y": 10.0, "frames": out}, indent=1))
    return folder / "transforms.json"


def _c2w(x):
    m = np.eye(4)
    m[:3, 3] = [x, 0.0, 3.0]
    return m.tolist()


def test_bad_inputs_name_the_file_and_the_frame(tmp_path):
    path = _write_frames(tmp_path / "a", [_c2w(0), _c2w(1), _c2w(2)])
    (tmp_path / "a" / "img" / "f1.png").unlink()
    with pytest.raises(InputError, match=r"transforms.json:\d+: frames\[1\] \(img/f1.png\).*f1.png"):
        load_transforms(str(path))
    path = _write_frames(tmp_path / "b", [_c2w(0), _c2w(1)], sizes=[(8, 6), (10, 6)])
    with pytest.raises(InputError, match=r"transforms.json.*f1.png.*10 x 6") as err:
        load_transforms(str(path))
    assert err.value.path == str(path)
    path = _write_frames(tmp_path / "c", [_c2w(0), _c2w(1)])
    with pytest.raises(InputError, match="leaves no frame to train on"):
        load_transforms(str(path)).split(1)
    (tmp_path / "d").mkdir()
    with pytest.raises(MissingInputError, match=r"no transforms_train\.json or transforms\.json"):
        load_dataset(str(tmp_path / "d"))
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "frames": []}))
    with pytest.raises(InputError, match="'frames' is empty"):
        load_transforms(str(path))


def _sparse_model(tmp_path, registered=True, distortion=0.0):
    from raybundle.io.colmap import write_model
    from raybundle.scene.reconstruction import Reconstruction

    rec = Reconstruction()
    model = "SIMPLE_RADIAL"
    cid = rec.add_camera(Camera(model, [40.0, 23.5, 15.5, distortion], 48, 32))
    rng = np.random.default_rng(0)
    images = tmp_path / "images"
    images.mkdir()
    for k in range(3):
        name = f"v{k}.png"
        Image.fromarray(rng.integers(0, 255, (32, 48, 3), dtype=np.uint8)).save(images / name)
        pose = Rigid3.from_rotvec([0, 0.1 * k, 0], [0.2 * k, 0, 4.0]) if registered else None
        rec.add_image(name, cid, np.zeros((0, 2)), cam_from_world=pose)
    if registered:
        for p in rng.normal(0, 1, (40, 3)):
            rec.add_point(p, [])
    out = tmp_path / "sparse"
    write_model(rec, out, binary=False)
    return out, images


def test_sparse_model_is_undistorted_to_pinhole_with_the_points_box(tmp_path):
    model, images = _sparse_model(tmp_path, distortion=0.05)
    ds = load_sparse_model(str(model), str(images))
    assert len(ds) == 3 and ds.images.shape == (3, 32, 48, 3)
    assert ds.cameras[0].model == "PINHOLE"
    np.testing.assert_allclose(ds.cameras[0].params, [40.0, 40.0, 23.5, 15.5])
    raw = np.asarray(Image.open(images / "v1.png"), np.float32) / 255
    K = np.array([[40.0, 0, 23.5], [0, 40.0, 15.5], [0, 0, 1]])
    dist = np.array([0.05, 0, 0, 0])
    inside = cv2.undistort(np.ones((32, 48), np.float32), K, dist) > 0.999  # pinhole pixels the photo covers
    assert 0.8 < inside.mean() < 1.0
    np.testing.assert_allclose(ds.images[1][inside], cv2.undistort(raw, K, dist)[inside], atol=1e-5)
    # The box: the 1st..99th percentiles of the sparse points, padded by 10 %.
    from raybundle.io.colmap import read_model

    xyz = np.array([p.xyz for p in read_model(str(model)).points.values()])
    lo, hi = np.percentile(xyz, 1, axis=0), np.percentile(xyz, 99, axis=0)
    np.testing.assert_allclose(ds.center, (lo + hi) / 2)
    assert ds.scale == pytest.approx(1.0 / (0.55 * np.max(hi - lo)))


def test_sparse_model_without_registered_images_is_refused(tmp_path):
    model, images = _sparse_model(tmp_path, registered=False)
    with pytest.raises(InputError, match="no registered image"):
        load_sparse_model(str(model), str(images))
