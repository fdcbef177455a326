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
    scene = _figures((tmp_path / "s.html").read_text())["fig-scene"]["data"]
    points = next(t for t in scene if t["name"].startswith("sparse points"))
    assert len(_decode(points["x"])) == 1000 and len(base64.b64decode(points["marker"]["color"]["rgb"])) == 3000
    status = _status((tmp_path / "r.html").read_text())
    # Without report.json, what needs it is marked missing and the rest is drawn.
    assert status["scene"] == status["histograms"] == status["per-image-error"] == status["images"] == "present"
    assert status["match-graph"] == status["failures"] == status["convergence"] == "missing"


def test_a_large_cloud_is_shuffled_so_that_its_first_points_are_a_sample(temple_run, tmp_path):
    from raybundle.io.colmap import read_model

    model = read_model(temple_run / "sparse" / "0")
    xyz = np.array([p.xyz for p in model.points.values()], dtype=np.float32)
    rgb = np.array([p.color for p in model.points.values()], dtype=np.uint8)
    whole = _figures(build_report(load_run(temple_run))[0])["fig-scene"]["data"]
    parts = _figures(build_report(load_run(temple_run), ReportOptions(first_points=500))[0])["fig-scene"]["data"]
    assert not any("rbFirst" in t or "rbLater" in t for t in whole)  # small enough: drawn at once
    points = next(t for t in parts if t["name"].startswith("sparse points"))
    assert points["rbFirst"] == 500 and points["marker"]["symbol"] == "circle"  # 2914 points, drawn at 2.6 px
    shown = np.stack([_decode(points[a]) for a in "xyz"], axis=1)
    colours = np.frombuffer(base64.b64decode(points["marker"]["color"]["rgb"]), np.uint8).reshape(-1, 3)
    # The same points with their own colours, in another order.
    assert not np.array_equal(shown, xyz)
    order = np.lexsort(xyz.T[::-1])
    shown_order = np.lexsort(shown.T[::-1])
    np.testing.assert_array_equal(shown[shown_order], xyz[order])
    np.testing.assert_array_equal(colours[shown_order], rgb[order])
    # The first 500 spread over the cloud like the whole: their centroid within a few percent of its extent.
    extent = np.ptp(xyz, axis=0).max()
    assert np.abs(shown[:500].mean(axis=0) - xyz.mean(axis=0)).max() < 0.05 * extent
    centres = next(t for t in parts if t["name"] == "camera centres")
    assert centres["hoverinfo"] == "skip" and len(centres["rbLater"]["text"]) == len(model.images)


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
    traces = {t["type"] + ":" + t.get("name", "") for t in _figures(text)["fig-scene"]["data"]}
    assert "mesh3d:mesh" in traces and any(t.startswith("scatter3d:dense cloud (3,000") for t in traces)
    mesh = next(t for t in _figures(text)["fig-scene"]["data"] if t["type"] == "mesh3d")
    assert len(_decode(mesh["i"])) == len(sphere.triangles)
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


def test_large_clouds_are_drawn_as_diamonds():
    from raybundle.report.plots import scene_figure

    rng = np.random.default_rng(0)
    for n, symbol in ((19_999, "circle"), (20_000, "diamond")):
        fig = scene_figure(rng.random((n, 3)), rng.integers(0, 255, (n, 3)).astype(np.uint8), [], [], [])
        assert fig["data"][0]["marker"]["symbol"] == symbol
        assert fig["data"][0]["rbFirst"] == 10_000
