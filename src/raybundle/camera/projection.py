"""Projection of camera-frame points to pixels and back, for every model in ``CAMERA_MODELS``.

Unprojection inverts the distortion by Newton's method on the 2×2 distortion Jacobian (as COLMAP's
iterative undistortion does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle.camera import _kernels
from raybundle.camera.models import get_camera_model
from raybundle.types import Camera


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


def unproject(camera: Camera, uv, iterations: int = 20) -> np.ndarray:
    """Map pixels (N, 2) to normalised camera coordinates (N, 2) such that (x, y, 1) projects to uv."""
    pix = as_array("uv", uv, (None, 2))
    g = get_camera_model(camera.model).expand @ camera.params
    target = np.column_stack([(pix[:, 0] - g[2]) / g[0], (pix[:, 1] - g[3]) / g[1]])
    xy = target.copy()
    for _ in range(iterations):
        x, y = xy[:, 0], xy[:, 1]
        k1, k2, p1, p2 = g[4:8]
        r2 = x * x + y * y
        d = 1 + r2 * (k1 + k2 * r2)
        fx = x * d + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - target[:, 0]
        fy = y * d + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - target[:, 1]
        dd = k1 + 2 * k2 * r2
        a = d + 2 * x * x * dd + 2 * p1 * y + 6 * p2 * x
        b = 2 * x * y * dd + 2 * p1 * x + 2 * p2 * y
        c = d + 2 * y * y * dd + 6 * p1 * y + 2 * p2 * x
        det = a * c - b * b
        step_x = (c * fx - b * fy) / det
        step_y = (a * fy - b * fx) / det
        xy -= np.column_stack([step_x, step_y])
        if np.max(np.abs(np.concatenate([step_x, step_y])), initial=0.0) < 1e-14:
            break
    return xy
