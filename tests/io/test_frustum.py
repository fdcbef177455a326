"""Tests for raybundle.io.ply.camera_frustum_wireframe: the pyramid's corners project back onto the image corners."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.camera import img_from_cam
from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.io.ply import Wireframe, camera_frustum_wireframe

POSE = Rigid3.from_rotvec([0.1, -0.3, 0.2], [0.5, -1.0, 2.0])


@pytest.mark.parametrize(
    "camera",
    [
        Camera("PINHOLE", [500.0, 520.0, 319.5, 239.5], 640, 480),
        Camera("OPENCV", [500.0, 510.0, 300.0, 250.0, -0.1, 0.01, 1e-3, -1e-3], 640, 480),
    ],
)
def test_corners_reproject_to_the_image_corners(camera):
    wire = camera_frustum_wireframe(camera, POSE, 0.3)
    assert isinstance(wire, Wireframe)
    vertices, edges = wire
    assert vertices.shape == (5, 3) and edges.shape == (8, 2)
    assert np.allclose(vertices[0], POSE.inverse().translation)  # the camera centre
    cam = POSE.apply(vertices[1:])
    assert np.allclose(cam[:, 2], 0.3)
    expected = [[-0.5, -0.5], [639.5, -0.5], [639.5, 479.5], [-0.5, 479.5]]
    assert np.allclose(img_from_cam(camera, cam).uv, expected, atol=1e-6)
    # every vertex is used; the centre joins all four corners
    assert set(edges.ravel()) == set(range(5)) and sorted(edges[edges[:, 0] == 0, 1]) == [1, 2, 3, 4]


def test_bad_input():
    cam = Camera("SIMPLE_PINHOLE", [500.0, 320.0, 240.0], 640, 480)
    with pytest.raises(ValueError, match="size"):
        camera_frustum_wireframe(cam, POSE, 0.0)
    with pytest.raises(ValueError, match="image size"):
        camera_frustum_wireframe(Camera("SIMPLE_PINHOLE", [500.0, 320.0, 240.0]), POSE, 1.0)
    with pytest.raises(TypeError, match="cam_from_world"):
        camera_frustum_wireframe(cam, np.eye(4), 1.0)
