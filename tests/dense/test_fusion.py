"""Fusion of depth maps (``raybundle.dense.fusion``) on exact synthetic maps: the free-space check drops a
floating patch that three views agree on and the others see through, and keeps the true surface."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from raybundle.dense.fusion import FusionOptions, free_space_violations, fuse
from raybundle.dense.workspace import Workspace
from raybundle.io.colmap import write_model
from raybundle.io.colmap_dense import write_array
from raybundle.synthetic.dense_scene import make_dense_scene


def _pinhole(rec, iid):
    cam = rec.cameras[rec.images[iid].camera_id]
    fx, fy, cx, cy = cam.params[:4]
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def _floater(scene, views, size=0.12, offset=0.35):
    """Paint into ``views``' maps a square patch that floats ``offset`` in front of the sphere, as seen from the
    middle one, facing it; returns the patch's centre (3,) and half-size."""
    rec = scene.reconstruction
    middle = rec.images[views[len(views) // 2]]
    eye = middle.projection_center()
    centre_s, radius = scene.sphere
    towards = (eye - centre_s) / np.linalg.norm(eye - centre_s)
    centre = centre_s + (radius + offset) * towards
    a = np.cross(towards, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(towards, a)
    s = np.linspace(-size, size, 160)
    grid = centre + s[:, None, None] * a + s[None, :, None] * b
    samples = grid.reshape(-1, 3)
    for iid in views:
        img = rec.images[iid]
        cam = img.cam_from_world.apply(samples)
        uv = cam @ _pinhole(rec, iid).T
        u = np.floor(uv[:, 0] / uv[:, 2] + 0.5).astype(int)
        v = np.floor(uv[:, 1] / uv[:, 2] + 0.5).astype(int)
        scene.depths[iid][v, u] = cam[:, 2]
        scene.normals[iid][v, u] = img.cam_from_world.rotation @ towards
    return centre, size


def _workspace(root, scene) -> Workspace:
    ws = Workspace(root)
    ws.make_dirs()
    rec = scene.reconstruction
    write_model(rec, ws.sparse_dir)
    for iid in rec.registered_image_ids():
        name = rec.images[iid].name
        cv2.imwrite(ws.image_path(name), cv2.cvtColor(scene.images[iid], cv2.COLOR_RGB2BGR))
        write_array(ws.depth_map_path(name, "geometric"), scene.depths[iid].astype(np.float32))
        write_array(ws.normal_map_path(name, "geometric"), scene.normals[iid].astype(np.float32))
    return ws


@pytest.fixture(scope="module")
def floating(tmp_path_factory):
    scene = make_dense_scene(width=160, height=120, num_cameras=7, num_points=200)
    ids = scene.reconstruction.registered_image_ids()
    centre, half = _floater(scene, ids[2:5])  # the others, on both sides, see the sphere and wall behind it
    return _workspace(tmp_path_factory.mktemp("fusion") / "dense", scene), centre, half


def _on_patch(points, centre, half):
    return np.linalg.norm(points - centre, axis=1) < 1.5 * half


def test_free_space_check_drops_a_patch_that_other_views_see_through(floating):
    ws, centre, half = floating
    kept = fuse(ws, FusionOptions(free_space_views=0))
    checked = fuse(ws)
    # Without the check, the patch that three views agree on becomes points; with it, none of them is left.
    assert _on_patch(kept.cloud.points, centre, half).sum() > 100  # measured 144
    assert _on_patch(checked.cloud.points, centre, half).sum() == 0
    assert checked.free_space_dropped >= _on_patch(kept.cloud.points, centre, half).sum()
    # The true surface stays whole: the check runs after fusion, and on exact maps it drops nothing but the patch,
    # so the cloud is the unchecked one less the patch, point for point, with the same visibility.
    true_kept = ~_on_patch(kept.cloud.points, centre, half)
    assert checked.num_points == true_kept.sum()
    assert np.array_equal(checked.cloud.points, kept.cloud.points[true_kept])
    assert np.array_equal(checked.cloud.colors, kept.cloud.colors[true_kept])
    kept_vis = [v for v, keep in zip(kept.cloud.visibility, true_kept, strict=True) if keep]
    assert all(np.array_equal(a, b) for a, b in zip(checked.cloud.visibility, kept_vis, strict=True))

def test_free_space_violations_counts_only_the_views_that_see_behind_the_point():
    # One camera at the origin looking down +z at a wall at depth 10 (an exact map), a point at depth 5 in front of
    # it, one at depth 12 behind it, and one that the camera itself took part in.
    k = np.array([[50.0, 0, 20], [0, 50.0, 15], [0, 0, 1]])
    depths = np.full((1, 31, 41), 10.0, np.float32)
    points = np.array([[0.0, 0, 5], [0, 0, 12], [0, 0, 5], [0, 0, 9.99], [100, 0, 5]])
    visible = np.array([[False], [False], [True], [False], [False]])
    count = free_space_violations(points, visible, depths, np.array([[31, 41]]), k[None], np.eye(3)[None],
                                  np.zeros((1, 3)), 0.005)
    # In front: counted; behind: not; taking part: not; within the margin: not; outside the image: not.
    assert count.tolist() == [1, 0, 0, 0, 0]
    # A point on an occluding edge that lands on the background pixel beside its own surface is not counted.
    depths[0, :, 21:] = 20.0
    edge = np.array([[1 * 10.0 / 50.0, 0, 10.0]])  # projects to column 21, whose left neighbour sees depth 10
    assert free_space_violations(edge, np.zeros((1, 1), bool), depths, np.array([[31, 41]]), k[None],
                                 np.eye(3)[None], np.zeros((1, 3)), 0.005).tolist() == [0]
    # An empty pixel (depth 0) proves nothing.
    depths[0] = 0.0
    assert free_space_violations(points, visible, depths, np.array([[31, 41]]), k[None], np.eye(3)[None],
                                 np.zeros((1, 3)), 0.005).tolist() == [0, 0, 0, 0, 0]
