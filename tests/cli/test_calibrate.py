"""``raybundle calibrate``: calibrate from a few of OpenCV's sample chessboard images, skipping a non-image and a
board-less image by name; exit codes; the camera file, report and COLMAP line."""

from __future__ import annotations

import contextlib
import io
import json

import cv2
import numpy as np
import pytest

from raybundle.calibration import board_points, calibrate_camera, detect_chessboard
from raybundle.cli import EXIT_BAD_INPUT, EXIT_OK, main
from raybundle.io.images import read_image

NAMES = ["left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg", "left06.jpg", "left07.jpg"]


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def inputs(test_data, tmp_path_factory):
    folder = test_data / "opencv_samples_chessboard_stereo"
    images = [str(folder / n) for n in NAMES]
    extra = tmp_path_factory.mktemp("calib_inputs")
    not_image = extra / "notes.jpg"
    not_image.write_text("this is not an image\n")
    blank = extra / "blank.png"
    rng = np.random.default_rng(0)
    cv2.imwrite(str(blank), cv2.GaussianBlur(rng.integers(0, 255, (480, 640), dtype=np.uint8), (0, 0), 3))
    return images, str(not_image), str(blank)


def test_calibrates_and_skips_bad_images(inputs, tmp_path):
    images, not_image, blank = inputs
    out_json, report = tmp_path / "out" / "camera.json", tmp_path / "report.json"
    code, out, err = _run(["calibrate", *images, not_image, blank, "--board", "9x6", "--square", "0.025",
                           "-o", str(out_json), "--report", str(report)])
    assert code == EXIT_OK, err
    assert not_image in err and "cannot decode" in err
    assert blank in err and "no 9x6 chessboard" in err
    cam = json.loads(out_json.read_text())
    assert cam["model"] == "OPENCV" and (cam["width"], cam["height"]) == (640, 480)
    assert cam["param_names"] == ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]
    assert set(cam["std"]) == set(cam["param_names"]) and set(cam["per_view_rms_px"]) == set(images)
    # The library on the same images gives the same camera.
    corners = [detect_chessboard(read_image(p), (9, 6)) for p in images]
    ref = calibrate_camera(corners, board_points((9, 6), 0.025), (640, 480))
    np.testing.assert_allclose(cam["params"], ref.camera.params, rtol=1e-9, atol=1e-12)
    assert cam["rms_px"] == pytest.approx(ref.rms, rel=1e-9) and cam["rms_px"] < 0.5
    # COLMAP's line: cx, cy shifted by +0.5.
    line = cam["colmap_camera_line"].split()
    assert line[:4] == ["1", "OPENCV", "640", "480"]
    np.testing.assert_allclose([float(v) for v in line[4:]], ref.camera.params + np.array([0, 0, 0.5, 0.5, 0, 0, 0, 0]),
                               rtol=1e-9)
    assert cam["colmap_camera_line"] in out and "RMS" in out
    rep = json.loads(report.read_text())
    assert rep["num_views"] == len(images) and len(rep["images_skipped"]) == 2
    assert len(rep["cam_from_board"]) == len(images) and rep["solver"]["termination"] == "CONVERGENCE"


def test_json_quiet_and_fixed_params(inputs):
    images, _, _ = inputs
    code, out, err = _run(["calibrate", *images[:4], "--fix", "p1,p2", "--json"])
    assert code == EXIT_OK, err
    rep = json.loads(out)
    assert rep["params"][6:] == [0.0, 0.0] and rep["fixed_params"] == ["p1", "p2"]
    code, out, err = _run(["calibrate", *images[:4], "--quiet"])
    assert code == EXIT_OK and out == "" and err == ""


def test_too_few_views_is_bad_input(inputs, tmp_path):
    images, not_image, blank = inputs
    target = tmp_path / "camera.json"
    code, _, err = _run(["calibrate", *images[:2], not_image, blank, "-o", str(target)])
    assert code == EXIT_BAD_INPUT
    assert "only 2 of 4 images" in err and "at least 3" in err
    assert not target.exists()


def test_bad_arguments(inputs, tmp_path):
    images, _, _ = inputs
    with contextlib.redirect_stderr(io.StringIO()), pytest.raises(SystemExit) as exc:
        main(["calibrate", *images, "--board", "9by6"])
    assert exc.value.code == 2
    with contextlib.redirect_stderr(io.StringIO()), pytest.raises(SystemExit):
        main(["calibrate", *images, "--square", "-1"])
    code, _, err = _run(["calibrate", *images, "--fix", "k3"])
    assert code == EXIT_BAD_INPUT and "k3" in err
    code, _, err = _run(["calibrate", *images, "-o", str(tmp_path)])
    assert code == EXIT_BAD_INPUT and "is a folder" in err
    code, _, err = _run(["calibrate", str(tmp_path / "missing.png"), *images[:2]])
    assert code == EXIT_BAD_INPUT and "missing.png" in err
