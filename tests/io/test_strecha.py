"""Strecha ``.camera`` ground-truth files (tests/data/strecha_Herz-Jesus-P8: 3 of the 8 real files)."""

from pathlib import Path

import numpy as np
import pytest

from raybundle.camera.projection import img_from_cam
from raybundle.errors import InputError, MissingInputError
from raybundle.io.strecha import read_strecha_camera, read_strecha_cameras

DATA = Path(__file__).resolve().parents[1] / "data" / "strecha_Herz-Jesus-P8"
GOOD = (DATA / "0000.jpg.camera").read_text().splitlines()


def test_reads_the_folder_by_image_name():
    cams = read_strecha_cameras(DATA)
    assert list(cams) == ["0000.jpg", "0001.jpg", "0002.jpg"]
    c = cams["0000.jpg"]
    assert c.camera.model == "PINHOLE" and (c.width, c.height) == (3072, 2048)
    np.testing.assert_allclose(c.camera.params, [2759.48, 2764.16, 1520.69, 1006.81])
    assert c.K.shape == (3, 3) and c.radial.shape == (3,) and c.projection_matrix().shape == (3, 4)
    np.testing.assert_allclose(c.center, [-6.71999, -14.2551, 0.279539], atol=1e-9)


def test_pose_is_orthonormal_and_matches_the_projection_matrix():
    """x ~ K·Rᵀ·(X − C) from the raw numbers equals raybundle's projection of cam_from_world · X."""
    rng = np.random.default_rng(0)
    for name, cam in read_strecha_cameras(DATA).items():
        raw = np.loadtxt(DATA / f"{name}.camera", max_rows=8, usecols=(0, 1, 2))
        K, R, C = raw[:3], raw[4:7], raw[7]
        R_cw = cam.cam_from_world.rotation
        np.testing.assert_allclose(R_cw @ R_cw.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R_cw) == pytest.approx(1.0)
        np.testing.assert_allclose(R_cw, R.T, atol=2e-6)  # the file's R, made exactly orthonormal
        X = C + 10.0 * R[:, 2] + rng.normal(scale=2.0, size=(20, 3))  # in front of the camera
        P = K @ R.T @ np.hstack([np.eye(3), -C[:, None]])
        x = np.hstack([X, np.ones((20, 1))]) @ P.T
        expected = x[:, :2] / x[:, 2:]
        ours = img_from_cam(cam.camera, cam.cam_from_world.apply(X)).uv
        np.testing.assert_allclose(ours, expected, atol=0.02)  # px; the file's R is orthonormal to ~1e-6
        pp = np.hstack([X, np.ones((20, 1))]) @ cam.projection_matrix().T
        np.testing.assert_allclose(pp[:, :2] / pp[:, 2:], expected, atol=0.02)


def _write(tmp_path, lines):
    path = tmp_path / "a.jpg.camera"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("line, text, match", [
    (1, "2759.48 0", ":1: expected 3 numbers"),
    (2, "0 2764.16 x", ":2: a value is not a number"),
    (1, "2759.48 1.5 1520.69", ":1: K has skew"),
    (3, "0 0 2", ":3: K must be upper triangular"),
    (4, "0 0 0.1", ":4: radial term k3"),
    (5, "1 1 1", ":5: R .* not a rotation"),
    (9, "3072 -2", ":9: image size"),
    (8, "nan 0 0", ":8: a value is not finite"),
])
def test_malformed_files_name_the_line(tmp_path, line, text, match):
    lines = list(GOOD)
    lines[line - 1] = text
    with pytest.raises(InputError, match=match):
        read_strecha_camera(_write(tmp_path, lines))


def test_wrong_line_count_and_missing_inputs(tmp_path):
    with pytest.raises(InputError, match="expected 9 non-empty lines"):
        read_strecha_camera(_write(tmp_path, GOOD[:8]))
    with pytest.raises(MissingInputError):
        read_strecha_camera(tmp_path / "nope.jpg.camera")
    with pytest.raises(MissingInputError):
        read_strecha_cameras(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"no \.camera files"):
        read_strecha_cameras(tmp_path / "empty")


def test_radial_terms_give_an_opencv_camera(tmp_path):
    lines = list(GOOD)
    lines[3] = "-0.1 0.02 0"
    cam = read_strecha_camera(_write(tmp_path, lines))
    assert cam.camera.model == "OPENCV"
    np.testing.assert_allclose(cam.camera.params[4:], [-0.1, 0.02, 0.0, 0.0])
