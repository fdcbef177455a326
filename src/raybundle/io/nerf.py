"""Write a reconstruction's registered images as a NeRF ``transforms.json`` (nerfstudio / instant-ngp).

The layout is nerfstudio's (``nerfstudio/process_data/colmap_utils.py``, ``colmap_to_json``): one entry per
frame with ``file_path`` and ``transform_matrix``, the 4×4 camera-to-world matrix in the OpenGL/Blender camera
convention (x right, y up, z backward, so the y and z axes of raybundle's camera are negated), and the
intrinsics ``fl_x, fl_y, cx, cy, w, h, camera_model`` (+ ``k1, k2, p1, p2`` for "OPENCV"), at the top level
when every image shares one camera and per frame otherwise. Pixels follow nerfstudio, which samples pixel
centres at +0.5 like COLMAP: the principal point is written with the +0.5 shift. The world frame is the
reconstruction's, unchanged (nerfstudio's own COLMAP import also re-orients the world; this writer does not).
"""

from __future__ import annotations

import json
import os
import posixpath
from collections.abc import Callable

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import GENERAL_PARAMS, get_camera_model
from raybundle.io.atomic import atomic_write
from raybundle.scene.reconstruction import Reconstruction

__all__ = ["NERF_CAMERA_MODELS", "camera_to_nerf", "write_transforms_json"]

# OpenGL camera axes in raybundle's camera frame: x_gl = x, y_gl = −y, z_gl = −z.
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
# The shift from raybundle pixels (top-left pixel centre at 0) to nerfstudio's (at 0.5).
_PIXEL_SHIFT = 0.5


def _pinhole(general: np.ndarray) -> dict:
    return {"camera_model": "PINHOLE"}


def _opencv(general: np.ndarray) -> dict:
    return {"camera_model": "OPENCV", **{k: float(v) for k, v in zip(GENERAL_PARAMS[4:], general[4:], strict=True)}}


# raybundle model -> how its distortion is written; models without an entry cannot be exported.
NERF_CAMERA_MODELS: dict[str, Callable[[np.ndarray], dict]] = {
    "SIMPLE_PINHOLE": _pinhole,
    "PINHOLE": _pinhole,
    "SIMPLE_RADIAL": _opencv,
    "RADIAL": _opencv,
    "OPENCV": _opencv,
}


def camera_to_nerf(camera: Camera) -> dict:
    """nerfstudio intrinsics of ``camera``: fl_x, fl_y, cx, cy (+0.5 px), w, h, camera_model (+ k1 k2 p1 p2).

    ValueError for models nerfstudio's PINHOLE/OPENCV cannot express (BAL) and for unknown image sizes.
    """
    if camera.model not in NERF_CAMERA_MODELS:
        raise ValueError(f"camera model {camera.model} cannot be written to transforms.json; "
                         f"supported: {', '.join(NERF_CAMERA_MODELS)}")
    if camera.width <= 0 or camera.height <= 0:
        raise ValueError(f"camera needs a positive image size for transforms.json, got {camera.width} x "
                         f"{camera.height}")
    g = get_camera_model(camera.model).expand @ camera.params
    out = {"fl_x": float(g[0]), "fl_y": float(g[1]), "cx": float(g[2] + _PIXEL_SHIFT),
           "cy": float(g[3] + _PIXEL_SHIFT), "w": int(camera.width), "h": int(camera.height)}
    out.update(NERF_CAMERA_MODELS[camera.model](g))
    return out


def write_transforms_json(rec: Reconstruction, path: str | os.PathLike, image_folder: str = "images") -> None:
    """Write the registered images of ``rec`` to ``path`` as a nerfstudio/instant-ngp transforms.json, atomically.

    image_folder: prefix of each ``file_path`` (posix, relative to the json file; "" for bare names).
    Frames are in image-id order and carry ``colmap_im_id``. ValueError if no image is registered or a
    camera cannot be exported (see ``camera_to_nerf``).
    """
    ids = rec.registered_image_ids()
    if not ids:
        raise ValueError("the reconstruction has no registered image to write")
    cam_ids = sorted({rec.images[i].camera_id for i in ids})
    intrinsics = {c: camera_to_nerf(rec.camera(c)) for c in cam_ids}
    shared = len(cam_ids) == 1
    doc: dict = dict(intrinsics[cam_ids[0]]) if shared else {}
    frames = []
    for i in ids:
        img = rec.images[i]
        c2w = np.linalg.inv(img.cam_from_world.matrix()) @ _GL_FROM_CV
        c2w[3] = [0.0, 0.0, 0.0, 1.0]
        frame = {"file_path": posixpath.join(image_folder, img.name) if image_folder else img.name,
                 "transform_matrix": c2w.tolist(), "colmap_im_id": int(i)}
        if not shared:
            frame.update(intrinsics[img.camera_id])
        frames.append(frame)
    doc["frames"] = frames
    with atomic_write(path, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
