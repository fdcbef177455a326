"""The 3-D view's payload (raybundle.report.scene3d): the points, colours, frusta and camera order it carries,
checked against the model and the wireframe helper; the page that draws it is tested in test_browser.py."""

from __future__ import annotations

import numpy as np

from raybundle.io.colmap import read_model
from raybundle.io.ply import camera_frustum_wireframe
from raybundle.report.html import ReportOptions, build_report
from raybundle.report.plots import PLASMA, frustum_size
from raybundle.report.run import load_run
from raybundle.report.scene3d import order_colors, point_size, scene_payload

from .test_html import blob, scene_of


def _xyz(cloud: dict, origin) -> np.ndarray:
    return blob(cloud["positions"], "<f4").reshape(-1, 3) + origin


def test_a_cloud_is_shuffled_so_that_its_first_points_are_a_uniform_sample(temple_run):
    model = read_model(temple_run / "sparse" / "0")
    xyz = np.array([p.xyz for p in model.points.values()])
    rgb = np.array([p.color for p in model.points.values()], dtype=np.uint8)
    whole = scene_of(build_report(load_run(temple_run))[0])
    parts = scene_of(build_report(load_run(temple_run), ReportOptions(first_points=500))[0])
    assert whole["clouds"][0]["first"] == 2914  # small enough: the first frame draws it all
    points = parts["clouds"][0]
    assert points["id"] == "sparse" and points["first"] == 500 and points["count"] == 2914
    shown = _xyz(points, parts["origin"])
    colours = blob(points["colors"], np.uint8).reshape(-1, 3)
    # The same points with their own colours (float32 relative to the origin), in another order.
    order, shown_order = np.argsort(xyz[:, 0]), np.argsort(shown[:, 0])
    extent = np.ptp(xyz, axis=0).max()
    np.testing.assert_allclose(shown[shown_order], xyz[order], atol=1e-6 * extent)
    np.testing.assert_array_equal(colours[shown_order], rgb[order])
    assert not np.allclose(shown, xyz, atol=1e-6 * extent)
    # The first 500 spread over the cloud like the whole: their centroid within a few percent of its extent.
    assert np.abs(shown[:500].mean(axis=0) - xyz.mean(axis=0)).max() < 0.05 * extent


def test_frusta_and_centres_follow_the_registration_order(temple_run):
    run = load_run(temple_run)
    scene = scene_of(build_report(run)[0])
    cams = scene["cameras"]
    order = run.sfm["models"][0]["registration_order"]
    assert cams["count"] == 16 and cams["names"] == [f"#{k + 1} {n}" for k, n in enumerate(order)]
    rec = run.model
    by_name = {rec.images[i].name: rec.images[i] for i in rec.registered_image_ids()}
    centres = blob(cams["centres"], "<f4").reshape(-1, 3) + scene["origin"]
    expected = np.array([by_name[n].cam_from_world.inverse().translation for n in order])
    np.testing.assert_allclose(centres, expected, atol=1e-5)
    # Every frustum edge is a pair of vertices: 8 edges a camera, the wireframe of io.ply, in order.
    segments = blob(cams["segments"], "<f4").reshape(-1, 2, 3) + scene["origin"]
    assert segments.shape == (16 * 8, 2, 3)
    points = np.array([p.xyz for p in rec.points.values()])
    size = frustum_size(points, expected)
    first = by_name[order[0]]
    wire = camera_frustum_wireframe(rec.cameras[first.camera_id], first.cam_from_world, size)
    np.testing.assert_allclose(segments[:8], wire.vertices[wire.edges], atol=1e-5)
    # Colours: the first camera at the start of the plasma scale, the last at its end.
    colours = blob(cams["centre_colors"], np.uint8).reshape(-1, 3)
    assert colours[0].tolist() == [int(PLASMA[0][1][k:k + 2], 16) for k in (1, 3, 5)]
    assert colours[-1].tolist() == [int(PLASMA[-1][1][k:k + 2], 16) for k in (1, 3, 5)]
    seg_colours = blob(cams["segment_colors"], np.uint8).reshape(-1, 2, 3)
    assert (seg_colours[:8] == colours[0]).all() and (seg_colours[-8:] == colours[-1]).all()


def test_first_frame_shares_and_point_sizes():
    rng = np.random.default_rng(0)
    for n, size in ((19_999, 3.0), (20_000, 2.0), (150_000, 1.5)):
        assert point_size(n) == size
    sparse = rng.random((30_000, 3))
    dense = (rng.random((90_000, 3)), None)
    payload = scene_payload(sparse, None, [], [], [], dense=dense, first=10_000)
    firsts = {c["id"]: c["first"] for c in payload["clouds"]}
    assert firsts == {"dense": 7_500, "sparse": 2_500}  # in proportion to the clouds' sizes
    assert payload["cameras"] is None and payload["mesh"] is None
    assert all(c["colors"] is None and len(c["color"]) == 3 for c in payload["clouds"])
    # The view looks at the middle of the points from outside them.
    assert np.allclose(payload["origin"], np.median(np.vstack([sparse, dense[0]]), axis=0))
    assert abs(np.linalg.norm(payload["view"]["eye"]) - 1) < 1e-9 and payload["radius"] > 0.5


def test_order_colours_span_the_scale():
    def rgb(stop):
        return np.array([int(PLASMA[stop][1][k:k + 2], 16) for k in (1, 3, 5)])

    colours = order_colors(5)
    assert colours.shape == (5, 3) and colours.dtype == np.uint8
    assert order_colors(1).shape == (1, 3) and order_colors(0).shape == (0, 3)
    # Order 2 of 5 sits at 0.5 on the scale, half way between the stops at 0.4 and 0.6.
    assert np.abs(colours[2].astype(int) - (rgb(2) + rgb(3)) / 2).max() <= 0.5
    assert (colours[0] == rgb(0)).all() and (colours[4] == rgb(-1)).all()
