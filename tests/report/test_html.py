"""The HTML report: every section present or marked missing, the figures' data checked against independent
computations (pycolmap, OpenCV), the size at 200k points, strict JSON and no network."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from raybundle.report.html import SECTIONS, ReportOptions, build_report, image_statistics, psnr_curve, write_report
from raybundle.report.plots import distortion_displacement
from raybundle.report.run import load_run


def _figures(text: str) -> dict:
    block = re.search(r'<script type="application/json" id="rb-figures">(.*?)</script>', text, re.S).group(1)
    return json.loads(block.replace("<\\/", "</"))  # json.loads refuses NaN/Infinity: the JSON is strict


def scene_of(text: str) -> dict:
    """The 3-D view's payload in a report's text (``raybundle.report.scene3d.scene_payload``)."""
    block = re.search(r'<script type="application/json" id="rb-scene">(.*?)</script>', text, re.S).group(1)
    return json.loads(block.replace("<\\/", "</"))


def blob(b64: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype=dtype)


def _decode(typed: dict) -> np.ndarray:
    dtype = {"f4": np.float32, "f8": np.float64, "i4": np.int32}[typed["dtype"]]
    arr = np.frombuffer(base64.b64decode(typed["bdata"]), dtype=dtype)
    return arr.reshape([int(n) for n in typed["shape"].split(",")]) if "shape" in typed else arr


def _status(text: str) -> dict[str, str]:
    return dict(re.findall(r'<section id="([a-z0-9-]+)" class="section" data-status="(\w+)"', text))


def test_the_sfm_report_holds_every_section(temple_run):
    summary = write_report(temple_run)
    text = (temple_run / "report.html").read_text()
    status = _status(text)
    assert list(status) == [sid for sid, _ in SECTIONS]
    assert {k for k, v in status.items() if v == "missing"} == {"calibration", "nerf"}
    assert summary.missing.keys() == {"calibration", "nerf"} and summary.points_shown == 2914
    # Offline: plotly.js is inline and nothing is fetched from anywhere.
    assert "Plotly" in text and not re.search(r'<script[^>]+src=|<link[^>]+href="http', text)
    assert len(re.findall(r'src="data:image/jpeg;base64,', text)) == 16  # a thumbnail per image
    figures = _figures(text)
    # The heat map holds the verified inliers of report.json's pairs, symmetric, empty elsewhere.
    z = _decode(figures["fig-match-graph"]["data"][0]["z"])
    pairs = json.loads((temple_run / "report.json").read_text())["match_graph"]["pairs"]
    assert z.shape == (16, 16) and np.count_nonzero(np.isfinite(z)) == 2 * len(pairs)
    for i, j, n in pairs:
        assert z[i, j] == z[j, i] == n
    # Convergence: one curve pair per global adjustment, costs falling.
    conv = figures["fig-convergence"]["data"]
    assert len(conv) == 2 * 15 and conv[-1]["y"][-1] <= conv[-1]["y"][0]


def test_per_image_errors_agree_with_pycolmap(temple_run):
    pycolmap = pytest.importorskip("pycolmap")
    run = load_run(temple_run)
    ours = image_statistics(run.model)
    ref = pycolmap.Reconstruction(str(temple_run / "sparse" / "0"))
    for iid, image in ref.images.items():
        errors = [np.linalg.norm(image.project_point(ref.points3D[p.point3D_id].xyz) - p.xy)
                  for p in image.points2D if p.has_point3D()]
        assert ours[iid][0] == len(errors)
        assert ours[iid][1] == pytest.approx(np.mean(errors), rel=1e-6)


def test_points_are_subsampled_and_a_bare_model_is_a_run(temple_run, tmp_path):
    import shutil

    shutil.copytree(temple_run / "sparse", tmp_path / "bare" / "sparse")  # the model without report.json
    full = write_report(tmp_path / "bare", tmp_path / "r.html")
    small = write_report(tmp_path / "bare", tmp_path / "s.html", ReportOptions(max_points=1000))
    assert (full.points_total, full.points_shown) == (2914, 2914)
    assert (small.points_total, small.points_shown) == (2914, 1000) and small.size_bytes < full.size_bytes
    points = next(c for c in scene_of((tmp_path / "s.html").read_text())["clouds"] if c["id"] == "sparse")
    assert points["count"] == 1000 and len(blob(points["positions"], "<f4")) == 3000
    assert len(blob(points["colors"], np.uint8)) == 3000
    status = _status((tmp_path / "r.html").read_text())
    # Without report.json, what needs it is marked missing and the rest is drawn.
    assert status["scene"] == status["histograms"] == status["per-image-error"] == status["images"] == "present"
    assert status["match-graph"] == status["failures"] == status["convergence"] == "missing"


def test_calibration_section_and_its_distortion_field_match_opencv(tmp_path):
    cv2 = pytest.importorskip("cv2")
    from raybundle.camera.camera import Camera

    params = [800.0, 790.0, 321.0, 238.0, -0.21, 0.05, 0.001, -0.0005]
    report = {"model": "OPENCV", "param_names": ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"], "params": params,
              "width": 640, "height": 480, "rms_px": 0.2, "num_views": 3,
              "per_view_rms_px": {"a.png": 0.1, "b.png": 0.3, "c.png": 0.2}, "std": {}}
    (tmp_path / "calibration.json").write_text(json.dumps(report))
    text, summary = build_report(load_run(tmp_path))
    assert summary.sections["calibration"] == "present"
    figures = _figures(text)
    assert figures["fig-calibration-views"]["data"][0]["y"] == [0.1, 0.3, 0.2]
    grid, shift = distortion_displacement(Camera("OPENCV", np.array(params), 640, 480), 80)
    K = np.array([[params[0], 0, params[2]], [0, params[1], params[3]], [0, 0, 1]])
    rays = np.column_stack([(grid - K[:2, 2]) / [params[0], params[1]], np.ones(len(grid))])
    ref, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, np.array(params[4:]))
    np.testing.assert_allclose(grid + shift, ref[:, 0], atol=1e-6)


def test_dense_cloud_mesh_and_nerf_sections(temple_run):
    o3d = pytest.importorskip("open3d")
    from raybundle.io.ply import write_ply

    rng = np.random.default_rng(1)
    (temple_run / "dense").mkdir()
    write_ply(temple_run / "dense" / "fused.ply", rng.normal(size=(3000, 3)), np.full((3000, 3), 90, np.uint8))
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.05)
    o3d.io.write_triangle_mesh(str(temple_run / "mesh.ply"), sphere)
    (temple_run / "nerf").mkdir()
    history = [{"step": s, "psnr": 10 + s / 100} for s in range(0, 500, 100)]
    (temple_run / "nerf" / "report.json").write_text(json.dumps({"history": history, "test_psnr": 14.2}))
    text, summary = build_report(load_run(temple_run))
    assert all(v == "present" for k, v in summary.sections.items() if k != "calibration")
    scene = scene_of(text)
    dense = next(c for c in scene["clouds"] if c["id"] == "dense")
    assert dense["count"] == 3000 and dense["label"].startswith("dense cloud (3,000")
    faces = blob(scene["mesh"]["faces"], "<u4").reshape(-1, 3)
    vertices = blob(scene["mesh"]["positions"], "<f4").reshape(-1, 3) + scene["origin"]
    assert scene["mesh"]["count"] == len(faces) == len(sphere.triangles)
    np.testing.assert_array_equal(faces, np.asarray(sphere.triangles))
    np.testing.assert_allclose(vertices, np.asarray(sphere.vertices), atol=1e-5)
    assert _figures(text)["fig-nerf-psnr"]["data"][0]["y"] == [10, 11, 12, 13, 14]


@pytest.mark.parametrize("report, expected", [
    ({"eval": {"psnr": [20.0, 21.5, 22.0]}}, ([0, 1, 2], [20.0, 21.5, 22.0], "evaluation")),
    ({"psnr_curve": [[10, 15.0], [20, 18.0]]}, ([10, 20], [15.0, 18.0], "step")),
    ({"log": [{"seconds": 1.0, "heldout_psnr": 9.0}, {"seconds": 2.0, "heldout_psnr": 12.0}]},
     ([1.0, 2.0], [9.0, 12.0], "seconds")),
    ({"psnr": 25.0}, None),
])
def test_psnr_curves_of_any_shape(report, expected):
    assert psnr_curve(report) == (None if expected is None else expected)
