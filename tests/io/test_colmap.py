"""Tests for raybundle.io.colmap: text and binary round trips, pycolmap in both directions, malformed files."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io.colmap import detect_model_format, read_model, write_model
from raybundle.scene.reconstruction import Reconstruction
from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
from raybundle.synthetic.bundle import make_problem

pycolmap = pytest.importorskip("pycolmap")


def _synthetic(model: str = "OPENCV", seed: int = 1) -> Reconstruction:
    scene = make_problem(num_cameras=6, num_points=150, camera_model=model, noise_px=0.5, seed=seed)
    problem = scene.ground_truth
    if model == "OPENCV":  # give the tangential terms values so they are checked too
        for k, cam in enumerate(problem.cameras):
            cam.params[6:8] = [1e-4 * (k + 1), -2e-4]
            cam.params[1] *= 1.01
    rng = np.random.default_rng(seed)
    rec = reconstruction_from_bundle_problem(problem, colors=rng.integers(0, 256, (problem.num_points, 3)))
    # A keypoint without a 3D point in every image, and an unregistered image.
    for img in rec.images.values():
        img.keypoints = np.vstack([img.keypoints, [[12.25, 7.75]]])
        img.point3d_ids = np.append(img.point3d_ids, -1)
    rec.add_image("unregistered.png", 1, np.array([[1.0, 2.0]]))
    rec.update_point_errors()
    return rec


@pytest.fixture(scope="module")
def rec() -> Reconstruction:
    return _synthetic()


def _assert_same(a: Reconstruction, b: Reconstruction, atol: float = 1e-12) -> None:
    assert a.cameras.keys() == b.cameras.keys()
    for cid in a.cameras:
        ca, cb = a.cameras[cid], b.cameras[cid]
        assert (ca.model, ca.width, ca.height) == (cb.model, cb.width, cb.height)
        np.testing.assert_allclose(ca.params, cb.params, atol=atol, rtol=0)
    assert a.registered_image_ids() == b.registered_image_ids()
    for iid in a.registered_image_ids():
        ia, ib = a.images[iid], b.images[iid]
        assert (ia.name, ia.camera_id) == (ib.name, ib.camera_id)
        np.testing.assert_allclose(ia.keypoints, ib.keypoints, atol=atol, rtol=0)
        np.testing.assert_array_equal(ia.point3d_ids, ib.point3d_ids)
        np.testing.assert_allclose(ia.cam_from_world.matrix(), ib.cam_from_world.matrix(), atol=1e-12)
    assert a.points.keys() == b.points.keys()
    for pid in a.points:
        pa, pb = a.points[pid], b.points[pid]
        np.testing.assert_allclose(pa.xyz, pb.xyz, atol=atol, rtol=0)
        assert pa.color.tolist() == pb.color.tolist() and pa.error == pytest.approx(pb.error, abs=1e-9)
        assert pa.track() == pb.track()


def _pose(T) -> np.ndarray:
    """4x4 cam_from_world of a pycolmap Rigid3d."""
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = T.rotation.matrix(), T.translation
    return M


# -------------------------------------------------------------------------------------------- own round trips


@pytest.mark.parametrize("binary", [True, False])
def test_round_trip(rec, tmp_path, binary):
    write_model(rec, tmp_path / "m", binary=binary)
    names = sorted(p.name for p in (tmp_path / "m").iterdir())
    ext = "bin" if binary else "txt"
    assert names == [f"cameras.{ext}", f"images.{ext}", f"points3D.{ext}"]  # no temporary files left
    assert detect_model_format(tmp_path / "m") == ext
    back = read_model(tmp_path / "m")
    _assert_same(rec, back)
    assert back.num_images == rec.num_images - 1  # the unregistered image is not written, as in COLMAP
    assert back.mean_reprojection_error == pytest.approx(rec.mean_reprojection_error, abs=1e-12)


def test_text_file_content_uses_colmap_conventions(tmp_path):
    rec = Reconstruction()
    rec.add_camera(Camera("SIMPLE_RADIAL", [500.0, 319.5, 239.5, 0.01], 640, 480), camera_id=3)
    rec.add_image("a b.png", 3, np.array([[0.0, 0.0], [10.0, 20.0]]), image_id=5,
                  cam_from_world=Rigid3.from_rotvec([0.0, 0.0, np.pi / 2], [1.0, 2.0, 3.0]))
    rec.add_image("c.png", 3, np.array([[4.0, 5.0]]), image_id=6, cam_from_world=Rigid3.identity())
    rec.add_point([0.0, 0.0, 5.0], [(5, 1), (6, 0)], color=[1, 2, 3], point_id=9)
    write_model(rec, tmp_path, binary=False)
    cams = [s for s in (tmp_path / "cameras.txt").read_text().splitlines() if not s.startswith("#")]
    assert cams == ["3 SIMPLE_RADIAL 640 480 500.0 320.0 240.0 0.01"]  # principal point +0.5
    imgs = [s for s in (tmp_path / "images.txt").read_text().splitlines() if not s.startswith("#")]
    q = [float(v) for v in imgs[0].split()[1:5]]
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-15)  # qw qx qy qz
    assert imgs[0].endswith(" 3 a b.png") and imgs[1] == "0.5 0.5 -1 10.5 20.5 9"
    pts = [s for s in (tmp_path / "points3D.txt").read_text().splitlines() if not s.startswith("#")]
    assert pts == ["9 0.0 0.0 5.0 1 2 3 -1.0 5 1 6 0"]
    back = read_model(tmp_path)
    assert back.images[5].name == "a b.png"
    _assert_same(rec, back)


def test_binary_layout_matches_colmap(tmp_path):
    rec = Reconstruction()
    rec.add_camera(Camera("PINHOLE", [500.0, 501.0, 319.5, 239.5], 640, 480))
    write_model(rec, tmp_path)
    data = (tmp_path / "cameras.bin").read_bytes()
    assert struct.unpack("<QiiQQ4d", data) == (1, 1, 1, 640, 480, 500.0, 501.0, 320.0, 240.0)


def test_prefers_binary_and_reads_text_when_asked(rec, tmp_path):
    write_model(rec, tmp_path, binary=False)
    small = Reconstruction()
    small.add_camera(Camera("PINHOLE", [1.0, 1.0, 0.0, 0.0], 2, 2))
    write_model(small, tmp_path, binary=True)
    assert read_model(tmp_path).num_cameras == 1
    assert read_model(tmp_path, fmt="txt").num_points == rec.num_points
    with pytest.raises(ValueError, match="fmt must be"):
        read_model(tmp_path, fmt="json")


def test_write_rejects_bal_cameras(tmp_path):
    rec = Reconstruction()
    rec.add_camera(Camera("BAL", [500.0, 0.0, 0.0]), camera_id=4)
    with pytest.raises(ValueError, match="camera 4 has model BAL, which COLMAP files cannot hold"):
        write_model(rec, tmp_path)
    assert not (tmp_path / "cameras.bin").exists()


# ------------------------------------------------------------------------------------------------- pycolmap


@pytest.mark.parametrize("binary", [True, False])
def test_pycolmap_reads_ours(rec, tmp_path, binary):
    write_model(rec, tmp_path, binary=binary)
    ref = pycolmap.Reconstruction(str(tmp_path))
    assert ref.num_cameras() == rec.num_cameras and ref.num_points3D() == rec.num_points
    assert ref.num_reg_images() == rec.num_registered_images
    for cid, cam in rec.cameras.items():
        rc = ref.cameras[cid]
        assert rc.model.name == cam.model and (rc.width, rc.height) == (cam.width, cam.height)
        expect = cam.params.copy()
        expect[2:4] += 0.5  # OPENCV: fx fy cx cy ...
        np.testing.assert_allclose(rc.params, expect, atol=1e-12, rtol=0)
    for iid in rec.registered_image_ids():
        img, ri = rec.images[iid], ref.images[iid]
        assert ri.name == img.name and ri.camera_id == img.camera_id
        np.testing.assert_allclose(_pose(ri.cam_from_world()), img.cam_from_world.matrix(), atol=1e-12)
        xy = np.array([p.xy for p in ri.points2D])
        np.testing.assert_allclose(xy, img.keypoints + 0.5, atol=1e-12)
        ids = np.array([p.point3D_id if p.has_point3D() else -1 for p in ri.points2D])
        np.testing.assert_array_equal(ids, img.point3d_ids)
    for pid, p in rec.points.items():
        rp = ref.points3D[pid]
        np.testing.assert_allclose(rp.xyz, p.xyz, atol=1e-12)
        assert rp.color.tolist() == p.color.tolist()
        assert [(e.image_id, e.point2D_idx) for e in rp.track.elements] == p.track()
    # Reprojection errors computed by pycolmap, per observation and per point.
    table, ours = rec.observations(), rec.reprojection_errors()
    theirs = np.empty_like(ours)
    for k, (pid, iid, kp) in enumerate(zip(table.point_ids, table.image_ids, table.keypoint_indices, strict=True)):
        ri = ref.images[int(iid)]
        uv = ri.project_point(ref.points3D[int(pid)].xyz)
        theirs[k] = np.linalg.norm(uv - ri.points2D[int(kp)].xy)
    np.testing.assert_allclose(theirs, ours, atol=1e-8)
    ref.update_point_3d_errors()
    for pid in list(rec.points)[:40]:
        assert ref.points3D[pid].error == pytest.approx(rec.points[pid].error, abs=1e-8)


def _pycolmap_model(seed: int = 5):
    """A small pycolmap reconstruction built with pycolmap alone: 3 camera models, 4 images, 30 points."""
    rng = np.random.default_rng(seed)
    ref = pycolmap.Reconstruction()
    cams = [
        pycolmap.Camera(model="SIMPLE_PINHOLE", width=640, height=480, params=[520.0, 320.0, 240.0], camera_id=1),
        pycolmap.Camera(model="RADIAL", width=800, height=600, params=[610.0, 401.0, 299.0, -0.02, 0.003],
                        camera_id=2),
        pycolmap.Camera(model="PINHOLE", width=1024, height=768, params=[700.0, 705.0, 510.0, 385.0], camera_id=7),
    ]
    for c in cams:
        ref.add_camera_with_trivial_rig(c)
    X = rng.uniform(-1, 1, (30, 3)) + np.array([0.0, 0.0, 6.0])
    for iid, cid in zip([1, 2, 3, 10], [1, 2, 7, 2], strict=True):
        rot = pycolmap.Rotation3d(rng.normal(0, 0.05, 3))
        T = pycolmap.Rigid3d(rot, rng.normal(0, 0.2, 3))
        cam = ref.cameras[cid]
        pc = X @ T.rotation.matrix().T + T.translation
        uv = cam.img_from_cam(pc) + rng.normal(0, 0.3, (30, 2))
        pts2d = [pycolmap.Point2D(xy) for xy in uv] + [pycolmap.Point2D(np.array([5.0, 6.0]))]
        ref.add_image_with_trivial_frame(pycolmap.Image(name=f"img_{iid}.jpg", points2D=pts2d, camera_id=cid,
                                                        image_id=iid), T)
    for j in range(30):
        track = pycolmap.Track()
        for iid in ([1, 2, 3, 10] if j % 3 else [2, 10]):
            track.add_element(iid, j)
        ref.add_point3D(X[j], track, rng.integers(0, 256, 3).astype(np.uint8))
    ref.update_point_3d_errors()
    return ref


@pytest.mark.parametrize("binary", [True, False])
def test_we_read_pycolmap(tmp_path, binary):
    ref = _pycolmap_model()
    (ref.write_binary if binary else ref.write_text)(str(tmp_path))
    rec = read_model(tmp_path)
    assert rec.num_cameras == 3 and rec.registered_image_ids() == [1, 2, 3, 10] and rec.num_points == 30
    for cid, rc in ref.cameras.items():
        cam = rec.cameras[cid]
        assert cam.model == rc.model.name and (cam.width, cam.height) == (rc.width, rc.height)
        expect = np.array(rc.params)
        expect[list(rc.principal_point_idxs())] -= 0.5
        np.testing.assert_allclose(cam.params, expect, atol=1e-12, rtol=0)
    for iid, ri in ref.images.items():
        img = rec.images[iid]
        assert img.name == ri.name and img.camera_id == ri.camera_id
        np.testing.assert_allclose(img.cam_from_world.matrix(), _pose(ri.cam_from_world()), atol=1e-12)
        np.testing.assert_allclose(img.keypoints, np.array([p.xy for p in ri.points2D]) - 0.5, atol=1e-12)
        assert img.point3d_ids[-1] == -1
    errors = []
    for pid, rp in ref.points3D.items():
        p = rec.points[pid]
        np.testing.assert_allclose(p.xyz, rp.xyz, atol=1e-12)
        assert p.track() == [(e.image_id, e.point2D_idx) for e in rp.track.elements]
        assert p.color.tolist() == rp.color.tolist() and p.error == pytest.approx(rp.error, abs=1e-9)
        errors.append(rp.error)
    # Our reprojection errors agree with the ones pycolmap stored.
    stored = {pid: rec.points[pid].error for pid in rec.points}
    rec.update_point_errors()
    for pid, e in stored.items():
        assert rec.points[pid].error == pytest.approx(e, abs=1e-8)
    assert 0.1 < np.mean(errors) < 0.8


def test_pycolmap_rewrites_ours(rec, tmp_path):
    """ours -> pycolmap reads -> pycolmap writes (binary) -> we read: unchanged."""
    write_model(rec, tmp_path / "ours", binary=False)
    ref = pycolmap.Reconstruction(str(tmp_path / "ours"))
    (tmp_path / "theirs").mkdir()
    ref.write_binary(str(tmp_path / "theirs"))
    _assert_same(rec, read_model(tmp_path / "theirs"), atol=1e-9)


# ------------------------------------------------------------------------------------------- malformed input


def _tiny(tmp_path: Path, binary: bool) -> Path:
    rec = Reconstruction()
    rec.add_camera(Camera("SIMPLE_PINHOLE", [500.0, 319.5, 239.5], 640, 480))
    for j in range(2):
        rec.add_image(f"{j}.png", 1, np.array([[1.0, 2.0], [3.0, 4.0]]), cam_from_world=Rigid3.identity())
    rec.add_point([0.0, 0.0, 1.0], [(1, 0), (2, 1)])
    write_model(rec, tmp_path, binary=binary)
    return tmp_path


def _replace_line(path: Path, lineno: int, text: str) -> None:
    lines = path.read_text().splitlines()
    lines[lineno - 1] = text
    path.write_text("\n".join(lines) + "\n")


def _data_lineno(path: Path, k: int) -> int:
    """1-based line number of the k-th non-comment line."""
    lines = path.read_text().splitlines()
    return [n for n, s in enumerate(lines, 1) if not s.startswith("#")][k]


@pytest.mark.parametrize(
    ("file", "k", "text", "message"),
    [
        ("cameras.txt", 0, "1 FOV 640 480 500 320 240 0.1", "camera model FOV is not supported by raybundle"),
        ("cameras.txt", 0, "1 MAGIC 640 480 500 320 240", "unknown camera model 'MAGIC'"),
        ("cameras.txt", 0, "1 SIMPLE_PINHOLE 640 480 500 320", r"SIMPLE_PINHOLE takes 3 parameters \(f, cx, cy\)"),
        ("cameras.txt", 0, "x SIMPLE_PINHOLE 640 480 500 320 240", "expected an integer CAMERA_ID, found 'x'"),
        ("cameras.txt", 0, "1 SIMPLE_PINHOLE 640 480 500 320 nan", "PARAMS must be finite"),
        ("images.txt", 0, "1 1 0 0 0 0 0 0 9 0.png", "image 1 uses camera 9"),
        ("images.txt", 0, "1 1 0 0 0 0 0", "expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'"),
        ("images.txt", 0, "1 0 0 0 0 0 0 0 1 0.png", "quaternion QW QX QY QZ is zero"),
        ("images.txt", 1, "1.5 2.5 1 3.5", "POINTS2D must be triples"),
        ("images.txt", 1, "1.5 2.5 1 3.5 4.5 x", "expected an integer POINT3D_ID, found 'x'"),
        ("images.txt", 1, "1.5 2.5 -1 3.5 4.5 -1", "keypoint 0 has POINT3D_ID -1, but the points3D file gives"),
        ("points3D.txt", 0, "1 0 0 1 0 0 0 -1 1 0 2 7", r"track names keypoint 7 of image 2, out of range \[0, 2\)"),
        ("points3D.txt", 0, "1 0 0 1 0 0 0 -1 1 0 5 1", "track names image 5, which the images file does not"),
        ("points3D.txt", 0, "1 0 0 1 0 0 0 -1 1 0 2", "found 11 fields"),
        ("points3D.txt", 0, "1 0 0 1 0 300 0 -1 1 0 2 1", r"R G B must lie in \[0, 255\]"),
        ("points3D.txt", 0, "1 0 0 1 0 0 0 -1 1 0 1 0", "keypoint 0 of image 1 is observed by two points"),
    ],
)
def test_bad_text_lines_name_file_and_line(tmp_path, file, k, text, message):
    folder = _tiny(tmp_path, binary=False)
    lineno = _data_lineno(folder / file, k) if not (file == "images.txt" and k == 1) else \
        _data_lineno(folder / file, 0) + 1
    _replace_line(folder / file, lineno, text)
    with pytest.raises(InputError, match=message) as info:
        read_model(folder)
    expect_line = lineno
    if "gives" in message:  # the mismatch is reported at the image's keypoint line
        expect_line = _data_lineno(folder / file, 0) + 1
    assert info.value.path == str(folder / file) and info.value.line == expect_line
    assert str(info.value).startswith(f"{folder / file}:{expect_line}: ")


def test_image_without_keypoints_has_blank_line(tmp_path):
    rec = Reconstruction()
    rec.add_camera(Camera("SIMPLE_PINHOLE", [500.0, 319.5, 239.5], 640, 480))
    rec.add_image("empty.png", 1, np.zeros((0, 2)), cam_from_world=Rigid3.identity())
    rec.add_image("one.png", 1, np.array([[1.0, 2.0]]), cam_from_world=Rigid3.identity())
    write_model(rec, tmp_path, binary=False)
    back = read_model(tmp_path)
    assert back.images[1].num_keypoints == 0 and back.images[2].num_keypoints == 1


@pytest.mark.parametrize("file", ["cameras.bin", "images.bin", "points3D.bin"])
def test_truncated_binary_names_file_record_and_offset(tmp_path, file):
    folder = _tiny(tmp_path, binary=True)
    data = (folder / file).read_bytes()
    (folder / file).write_bytes(data[:-3])
    with pytest.raises(InputError, match=r"record \d+ at byte \d+: truncated file") as info:
        read_model(folder)
    assert info.value.path == str(folder / file)
    (folder / file).write_bytes(data + b"\0\0")
    with pytest.raises(InputError, match=r"byte \d+: 2 unexpected bytes after the last record"):
        read_model(folder)
    (folder / file).write_bytes(data[:4])
    with pytest.raises(InputError, match="header at byte 0: truncated file"):
        read_model(folder)


def test_binary_unknown_model_and_bad_index(tmp_path):
    folder = _tiny(tmp_path, binary=True)
    cams = bytearray((folder / "cameras.bin").read_bytes())
    cams[12:16] = struct.pack("<i", 6)  # model id of the first camera record -> FULL_OPENCV
    (folder / "cameras.bin").write_bytes(bytes(cams))
    with pytest.raises(InputError, match="record 0 at byte 8: camera model FULL_OPENCV is not supported"):
        read_model(folder)
    cams[12:16] = struct.pack("<i", 99)
    (folder / "cameras.bin").write_bytes(bytes(cams))
    with pytest.raises(InputError, match="unknown camera model id 99"):
        read_model(folder)
    folder = _tiny(tmp_path / "b", binary=True)
    pts = bytearray((folder / "points3D.bin").read_bytes())
    pts[-4:] = struct.pack("<I", 5)  # last track element's keypoint index
    (folder / "points3D.bin").write_bytes(bytes(pts))
    with pytest.raises(InputError, match=r"record 0 at byte 8: point 1: track names keypoint 5 of image 2"):
        read_model(folder)


def test_missing_files(tmp_path):
    with pytest.raises(MissingInputError, match="no such folder"):
        read_model(tmp_path / "nope")
    with pytest.raises(MissingInputError, match="no COLMAP model"):
        read_model(tmp_path)
    folder = _tiny(tmp_path / "m", binary=True)
    (folder / "points3D.bin").unlink()
    with pytest.raises(MissingInputError):
        read_model(folder, fmt="bin")


def test_many_points_round_trip(tmp_path):
    scene = make_problem(num_cameras=30, num_points=20000, camera_model="SIMPLE_RADIAL", seed=2)  # ~100k obs
    rec = reconstruction_from_bundle_problem(scene.ground_truth)
    for binary in (True, False):
        write_model(rec, tmp_path / str(binary), binary=binary)
        back = read_model(tmp_path / str(binary))
        assert back.num_observations == rec.num_observations
        assert back.num_points == rec.num_points
