"""Projection of camera-frame points to pixels and back, for every model in ``CAMERA_MODELS``.

Unprojection inverts the distortion by Newton's method on the 2×2 distortion Jacobian (as COLMAP's
iterative undistortion does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle.camera import _kernels
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model


@dataclass
class Projection:
    """uv (N, 2) pixels; d_uv_d_point (N, 2, 3) w.r.t. the camera-frame point; d_uv_d_params (N, 2, K)."""

    uv: np.ndarray
    d_uv_d_point: np.ndarray
    d_uv_d_params: np.ndarray


def img_from_cam(camera: Camera, points_cam) -> Projection:
    """Project camera-frame points (N, 3) to pixels with their analytic Jacobians.

    Points with z == 0 project to NaN.
    """
    pts = as_array("points_cam", points_cam, (None, 3))
    spec = get_camera_model(camera.model)
    expand = spec.expand
    general = expand @ camera.params
    n = pts.shape[0]
    uv = np.empty((n, 2))
    j_pc = np.empty((n, 2, 3))
    j_params = np.empty((n, 2, spec.num_params))
    _kernels.project_points(general, expand, np.ascontiguousarray(pts), uv, j_pc, j_params)
    return Projection(uv, j_pc, j_params)


def project_general(general, points_cam) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3), each under its own general parameters (N, 8).

    The general parameters are fx, fy, cx, cy, k1, k2, p1, p2 (``CameraModel.expand`` maps any model to them).
    Points with z == 0 project to NaN.
    """
    pts = as_array("points_cam", points_cam, (None, 3))
    g = as_array("general", general, (pts.shape[0], 8))
    uv = np.empty((pts.shape[0], 2))
    _kernels.project_batch(np.ascontiguousarray(g), np.ascontiguousarray(pts), uv, np.empty((pts.shape[0], 2, 2)))
    return uv


def unproject(camera: Camera, uv, iterations: int = 20) -> np.ndarray:
    """Map pixels (N, 2) to normalised camera coordinates (N, 2) such that (x, y, 1) projects to uv."""
    pix = as_array("uv", uv, (None, 2))
    g = get_camera_model(camera.model).expand @ camera.params
    general = np.broadcast_to(g, (pix.shape[0], 8)).copy()
    xy = np.column_stack([(pix[:, 0] - g[2]) / g[0], (pix[:, 1] - g[3]) / g[1]])
    if not np.any(g[4:]):
        return xy  # no distortion: the affine inverse is exact
    uv_k = np.empty_like(pix)
    j_xy = np.empty((pix.shape[0], 2, 2))
    for _ in range(iterations):
        _kernels.project_batch(general, np.column_stack([xy, np.ones(xy.shape[0])]), uv_k, j_xy)
        step = np.linalg.solve(j_xy, (uv_k - pix)[..., None])[..., 0] if pix.shape[0] else np.zeros((0, 2))
        xy -= step
        if np.max(np.abs(step), initial=0.0) < 1e-14:
            break
    return xy
