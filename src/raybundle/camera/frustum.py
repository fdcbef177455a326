"""Camera frustums as wireframes (a pyramid from the centre to the image corners) for drawing poses in a viewer."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from raybundle.camera.projection import unproject
from raybundle.geometry.rigid import Rigid3
from raybundle.types import Camera

__all__ = ["Wireframe", "camera_frustum_wireframe"]

# Centre (vertex 0) to each corner, then around the image border (corners 1..4 clockwise from top-left).
_EDGES = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1]], dtype=np.int64)


class Wireframe(NamedTuple):
    """vertices (V, 3) world points; edges (E, 2) int indices into them (unpacks as ``vertices, edges``)."""

    vertices: np.ndarray
    edges: np.ndarray


def camera_frustum_wireframe(camera: Camera, cam_from_world: Rigid3, size: float) -> Wireframe:
    """The viewing pyramid of a camera: vertices (5, 3), edges (8, 2).

    Vertex 0 is the camera centre; vertices 1–4 are the outer corners of the image (pixel coordinates −0.5 and
    width − 0.5, height − 0.5, as pixel centres sit at integers), top-left, top-right, bottom-right, bottom-left,
    back-projected through the camera model (distortion included) to depth ``size`` (z = size in the camera
    frame, world units). Raises ValueError for a camera without an image size, a non-positive or non-finite
    size; TypeError for arguments of the wrong type.
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    if not isinstance(cam_from_world, Rigid3):
        raise TypeError(f"cam_from_world must be a Rigid3, got {type(cam_from_world).__name__}")
    if not (isinstance(size, int | float | np.number) and np.isfinite(size) and size > 0):
        raise ValueError(f"size must be positive and finite, got {size!r}")
    if camera.width <= 0 or camera.height <= 0:
        raise ValueError(f"the camera has no image size ({camera.width} x {camera.height}): the corners are unknown")
    w, h = camera.width - 0.5, camera.height - 0.5
    corners = np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])
    xy = unproject(camera, corners)
    cam = np.vstack([np.zeros(3), float(size) * np.column_stack([xy, np.ones(4)])])
    return Wireframe(cam_from_world.inverse().apply(cam), _EDGES.copy())
