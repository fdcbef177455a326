"""Undistortion into a dense workspace: every registered image of a model becomes a PINHOLE image, as COLMAP's
``image_undistorter`` does (here the focal lengths and principal point are kept, and pixels that map outside the
distorted image are black).

Resampling is OpenCV's ``remap`` (bilinear) through ``initUndistortRectifyMap``; keypoints move with
``undistortPoints``, so the undistorted model's tracks stay consistent with its images. ``max_image_size`` shrinks
images (area averaging) and scales the cameras with them, keeping the pixel-centre convention (centre of the
top-left pixel at 0).
"""

from __future__ import annotations

import copy
import logging
import os
from dataclasses import dataclass, field

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.dense.workspace import Workspace
from raybundle.errors import InputError
from raybundle.io.colmap import write_model
from raybundle.io.images import read_image
from raybundle.scene.reconstruction import Reconstruction

__all__ = ["UndistortOptions", "UndistortSummary", "pinhole_camera", "undistort"]

log = logging.getLogger(__name__)


@dataclass
class UndistortOptions:
    """max_image_size: shrink images so that neither side exceeds it (None: keep the size)."""

    max_image_size: int | None = None

    def check(self) -> None:
        if self.max_image_size is not None and int(self.max_image_size) < 16:
            raise ValueError(f"max_image_size must be at least 16 px or None, got {self.max_image_size}")


@dataclass
class UndistortSummary:
    """workspace; reconstruction: the PINHOLE model written to ``sparse/``; skipped: {image name: why};
    seconds."""

    workspace: Workspace
    reconstruction: Reconstruction
    skipped: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0


def _general(camera: Camera) -> np.ndarray:
    """The eight general parameters fx, fy, cx, cy, k1, k2, p1, p2 of a camera."""
    return get_camera_model(camera.model).expand @ camera.params


def pinhole_camera(camera: Camera, max_image_size: int | None = None) -> Camera:
    """The PINHOLE camera an image of ``camera`` becomes: same focal lengths and principal point, scaled when the
    longer side exceeds ``max_image_size``."""
    fx, fy, cx, cy = _general(camera)[:4]
    w, h = camera.width, camera.height
    if w <= 0 or h <= 0:
        raise ValueError(f"camera has no image size ({w} x {h})")
    scale = 1.0 if not max_image_size else min(1.0, max_image_size / max(w, h))
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    sx, sy = nw / w, nh / h
    # Scaling keeps the pixel edges in place: an edge at −0.5 maps to −0.5.
    return Camera("PINHOLE", [fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5], nw, nh)


def _k(camera: Camera) -> np.ndarray:
    fx, fy, cx, cy = _general(camera)[:4]
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def undistort(reconstruction: Reconstruction, images_dir: str | os.PathLike, output_dir: str | os.PathLike,
              options: UndistortOptions | None = None) -> UndistortSummary:
    """Write the dense workspace ``output_dir`` (images/ and sparse/) for the registered images of a model.

    An image missing from ``images_dir`` or that cannot be decoded is skipped with a warning (and left out of the
    workspace's model); InputError when no image is left.
    """
    import time

    import cv2

    options = options or UndistortOptions()
    options.check()
    t0 = time.perf_counter()
    ws = Workspace(output_dir)
    ws.make_dirs()
    rec = copy.deepcopy(reconstruction)
    new_cameras: dict[int, Camera] = {}
    maps: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    skipped: dict[str, str] = {}
    for iid in rec.registered_image_ids():
        img = rec.images[iid]
        src = os.path.join(os.fspath(images_dir), img.name)
        try:
            pixels = read_image(src, grayscale=False)
        except InputError as exc:
            log.warning("skipping image %s: %s", img.name, exc)
            skipped[img.name] = str(exc)
            rec.deregister_image(iid)
            continue
        cam = rec.cameras[img.camera_id]
        if cam.width <= 0 or cam.height <= 0:
            cam = Camera(cam.model, cam.params, pixels.shape[1], pixels.shape[0])
        if (pixels.shape[1], pixels.shape[0]) != (cam.width, cam.height):
            msg = (f"image is {pixels.shape[1]}x{pixels.shape[0]} but camera {img.camera_id} is "
                   f"{cam.width}x{cam.height}")
            log.warning("skipping image %s: %s", img.name, msg)
            skipped[img.name] = msg
            rec.deregister_image(iid)
            continue
        new = new_cameras.get(img.camera_id)
        if new is None:
            new = new_cameras[img.camera_id] = pinhole_camera(cam, options.max_image_size)
            g = _general(cam)
            dist = np.array([g[4], g[5], g[6], g[7]])
            maps[img.camera_id] = cv2.initUndistortRectifyMap(_k(cam), dist, None, _k(new), (new.width, new.height),
                                                              cv2.CV_32FC1)
        g = _general(cam)
        if np.any(g[4:] != 0) or (new.width, new.height) != (cam.width, cam.height):
            mx, my = maps[img.camera_id]
            if (new.width, new.height) != (cam.width, cam.height):
                # Area-average first so that shrinking does not alias, then undistort at the new size.
                small = cv2.resize(pixels, (new.width, new.height), interpolation=cv2.INTER_AREA)
                scale = np.array([new.width / cam.width, new.height / cam.height])
                mx = (mx + 0.5) * scale[0] - 0.5
                my = (my + 0.5) * scale[1] - 0.5
                pixels = cv2.remap(small, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT)
            else:
                pixels = cv2.remap(pixels, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            if img.num_keypoints:
                kp = cv2.undistortPoints(img.keypoints.reshape(-1, 1, 2), _k(cam), np.array(g[4:]), P=_k(new))
                img.keypoints = kp.reshape(-1, 2).astype(np.float64)
        out = ws.image_path(img.name)
        os.makedirs(os.path.dirname(out), exist_ok=True)
        _write_image(out, pixels)
    if not rec.registered_image_ids():
        raise InputError(os.fspath(images_dir), "none of the model's images could be read")
    for cid, new in new_cameras.items():
        rec.cameras[cid] = new
    for cid in [c for c in rec.cameras if c not in new_cameras]:
        # Cameras of skipped images only: keep them PINHOLE so that the model stays one of PINHOLE cameras.
        cam = rec.cameras[cid]
        if cam.width > 0:
            rec.cameras[cid] = pinhole_camera(cam, options.max_image_size)
    write_model(rec, ws.sparse_dir, binary=True)
    return UndistortSummary(ws, rec, skipped, time.perf_counter() - t0)


def _write_image(path: str, rgb: np.ndarray) -> None:
    """Write an RGB image atomically in the format its extension names."""
    import cv2

    from raybundle.io.atomic import atomic_write

    ext = os.path.splitext(path)[1] or ".png"
    params = [cv2.IMWRITE_JPEG_QUALITY, 100] if ext.lower() in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"OpenCV cannot encode {ext} images ({path})")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.tobytes())
