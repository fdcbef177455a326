"""NeRF ``transforms.json`` files (nerfstudio / instant-ngp / the NeRF Blender sets): write and read.

The layout is nerfstudio's (``nerfstudio/process_data/colmap_utils.py``, ``colmap_to_json``): one entry per
frame with ``file_path`` and ``transform_matrix``, the 4×4 camera-to-world matrix in the OpenGL/Blender camera
convention (x right, y up, z backward, so the y and z axes of raybundle's camera are negated), and the
intrinsics ``fl_x, fl_y, cx, cy, w, h, camera_model`` (+ ``k1, k2, p1, p2`` for "OPENCV"), at the top level
when every image shares one camera and per frame otherwise. Pixels follow nerfstudio, which samples pixel
centres at +0.5 like COLMAP: the principal point is written with the +0.5 shift. The world frame is the
reconstruction's, unchanged (nerfstudio's own COLMAP import also re-orients the world; this writer does not).

``read_transforms_json`` reads that layout back, and also the original NeRF Blender sets' (``nerf_synthetic``,
``transforms_{train,val,test}.json``: ``camera_angle_x`` instead of focal lengths, ``file_path`` without the
``.png``), returning raybundle cameras and cam_from_world poses (+z forward, y down).
"""

from __future__ import annotations

import json
import json.scanner
import math
import os
import posixpath
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import GENERAL_PARAMS, get_camera_model
from raybundle.errors import InputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io._rotation import rotation_from_file
from raybundle.io._text import read_text
from raybundle.io.atomic import atomic_write
from raybundle.io.images import IMAGE_EXTENSIONS
from raybundle.scene.reconstruction import Reconstruction

__all__ = ["NERF_CAMERA_MODELS", "NerfFrame", "camera_to_nerf", "read_transforms_json", "write_transforms_json"]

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
    Frames are in image-id order and carry ``colmap_im_id``. ValueError if no image is registered, a camera
    cannot be exported (see ``camera_to_nerf``) or a value is not finite (cameras and poses refuse NaN when they
    are made; the JSON is strict all the same, and nothing is written then).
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
    try:
        text = json.dumps(doc, indent=2, allow_nan=False)
    except ValueError as exc:
        raise ValueError(f"{os.fspath(path)}: not written, a camera or pose holds a non-finite value ({exc})") \
            from None
    with atomic_write(path, "w") as f:
        f.write(text + "\n")


# ------------------------------------------------------------------------------------------------------ reading

# Intrinsics keys a frame may override; distortion keys raybundle's OPENCV model lacks must be zero.
_INTRINSIC_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_model", "k1", "k2", "p1", "p2", "k3", "k4",
                   "camera_angle_x", "camera_angle_y")
_EXTRA_DISTORTION = ("k3", "k4")


class NerfFrame(NamedTuple):
    """One frame of a transforms.json: its ``Camera`` and ``cam_from_world`` ``Rigid3`` (raybundle conventions)."""

    camera: Camera
    cam_from_world: Rigid3


def _load_json_with_lines(path: str) -> tuple[object, Callable[[object], int | None]]:
    """The parsed document and a function giving the line where a parsed JSON object (dict) starts.

    The pure-Python scanner is used so that each object's offset can be recorded; transforms.json files are small.
    """
    text = read_text(path)
    starts: dict[int, tuple[object, int]] = {}
    decoder = json.JSONDecoder()
    parse_object = decoder.parse_object

    def recording(s_and_end, *args):
        obj, end = parse_object(s_and_end, *args)
        starts[id(obj)] = (obj, s_and_end[1] - 1)
        return obj, end

    decoder.parse_object = recording
    decoder.scan_once = json.scanner.py_make_scanner(decoder)
    try:
        doc = decoder.decode(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON: {exc.msg}", exc.lineno) from None

    def line_of(obj) -> int | None:
        hit = starts.get(id(obj))
        return None if hit is None or hit[0] is not obj else text.count("\n", 0, hit[1]) + 1

    return doc, line_of


def _number(path: str, line: int | None, where: str, values: dict, key: str, positive: bool = False) -> float:
    v = values.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (positive and v <= 0):
        raise InputError(path, f"{where}{key} must be a {'positive ' if positive else ''}finite number, got {v!r}",
                         line)
    return float(v)


def _image_size(path: str, line: int | None, where: str, intr: dict, image_path: str,
                image_size: tuple[int, int] | None) -> tuple[int, int]:
    if "w" in intr or "h" in intr:
        w, h = (_number(path, line, where, intr, k, positive=True) for k in ("w", "h"))
        if w != int(w) or h != int(h):
            raise InputError(path, f"{where}w and h must be whole numbers of pixels, got {w:g} x {h:g}", line)
        return int(w), int(h)
    if image_size is not None:
        return int(image_size[0]), int(image_size[1])
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(image_path) as img:  # reads the header only
            return img.size
    except (OSError, UnidentifiedImageError) as exc:
        raise InputError(path, f"{where}no w/h given and the image size cannot be read from {image_path} ({exc}); "
                               "pass image_size", line) from None


def _camera(path: str, line: int | None, where: str, intr: dict, size: tuple[int, int]) -> Camera:
    w, h = size
    if "fl_x" in intr or "camera_model" in intr:
        model = intr.get("camera_model", "OPENCV")
        if model not in ("PINHOLE", "OPENCV"):
            raise InputError(path, f"{where}camera_model {model!r} is not supported; supported: PINHOLE, OPENCV",
                             line)
        fx = _number(path, line, where, intr, "fl_x", positive=True)
        fy = _number(path, line, where, intr, "fl_y", positive=True) if "fl_y" in intr else fx
        # nerfstudio puts the top-left pixel centre at 0.5, raybundle at 0; w/2 when cx, cy are left out.
        cx = (_number(path, line, where, intr, "cx") if "cx" in intr else w / 2) - _PIXEL_SHIFT
        cy = (_number(path, line, where, intr, "cy") if "cy" in intr else h / 2) - _PIXEL_SHIFT
        dist = [_number(path, line, where, intr, k) if k in intr else 0.0 for k in GENERAL_PARAMS[4:]]
        for k in _EXTRA_DISTORTION:
            if k in intr and _number(path, line, where, intr, k) != 0.0:
                raise InputError(path, f"{where}{k} = {intr[k]!r}: raybundle's OPENCV model has no {k}", line)
        if model == "OPENCV" and any(dist):
            return Camera("OPENCV", [fx, fy, cx, cy, *dist], w, h)
        return Camera("PINHOLE", [fx, fy, cx, cy], w, h)
    if "camera_angle_x" not in intr:
        raise InputError(path, f"{where}no intrinsics: neither fl_x nor camera_angle_x", line)
    # NeRF Blender sets: the field of view across the width; Blender renders the principal point at the centre.
    ax = _number(path, line, where, intr, "camera_angle_x", positive=True)
    fx = 0.5 * w / math.tan(0.5 * ax)
    cx, cy = w / 2 - _PIXEL_SHIFT, h / 2 - _PIXEL_SHIFT
    if "camera_angle_y" in intr:
        fy = 0.5 * h / math.tan(0.5 * _number(path, line, where, intr, "camera_angle_y", positive=True))
        return Camera("PINHOLE", [fx, fy, cx, cy], w, h)
    return Camera("SIMPLE_PINHOLE", [fx, cx, cy], w, h)


def _frame_path(file_path: str) -> str:
    """``./train/r_0`` → ``./train/r_0.png``: the Blender sets leave the extension out (NeRF's loader adds .png)."""
    file_path = file_path.replace("\\", "/")
    return file_path if file_path.lower().endswith(IMAGE_EXTENSIONS) else file_path + ".png"


def read_transforms_json(path: str | os.PathLike, image_size: tuple[int, int] | None = None
                         ) -> dict[str, NerfFrame]:
    """{image file name: NerfFrame(camera, cam_from_world)} from a transforms.json, in the order of its frames.

    Intrinsics are taken from each frame, falling back on the top level: nerfstudio's ``fl_x, fl_y, cx, cy, w, h,
    camera_model`` (PINHOLE or OPENCV with k1 k2 p1 p2; cx, cy lose the +0.5 pixel shift), or the Blender sets'
    ``camera_angle_x`` (and ``camera_angle_y``): SIMPLE_PINHOLE, principal point at the image centre. Without
    ``w``/``h`` the size comes from ``image_size`` (w, h) or else from the image file's header. ``transform_matrix``
    (4, 4) or (3, 4) is camera-to-world in the OpenGL/Blender camera convention (x right, y up, z backward); its
    y and z camera axes are negated to give raybundle's (+z forward, y down), and its rotation, stored with float32
    precision in the Blender sets, is made exactly orthonormal. Names are the base names of ``file_path`` (with
    ``.png`` added when it has no image extension).

    Raises MissingInputError for a missing file and InputError naming the file and the line of the offending
    JSON object for invalid JSON, a missing or malformed ``frames``, ``file_path`` or ``transform_matrix``, a
    matrix whose rotation is not one, unsupported camera models or distortion, and repeated names.
    """
    path = os.fspath(path)
    doc, line_of = _load_json_with_lines(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list):
        raise InputError(path, "expected a JSON object with a 'frames' list", line_of(doc) if doc else 1)
    if not doc["frames"]:
        raise InputError(path, "'frames' is empty", line_of(doc))
    top = {k: doc[k] for k in _INTRINSIC_KEYS if k in doc}
    folder = os.path.dirname(path)
    out: dict[str, NerfFrame] = {}
    for k, frame in enumerate(doc["frames"]):
        line = line_of(frame)
        if not isinstance(frame, dict):
            raise InputError(path, f"frames[{k}] is not an object", line_of(doc))
        file_path = frame.get("file_path")
        if not isinstance(file_path, str) or not file_path:
            raise InputError(path, f"frames[{k}] has no file_path", line)
        where = f"frames[{k}] ({file_path}): "
        frame_file = _frame_path(file_path)
        name = posixpath.basename(frame_file)
        if name in out:
            raise InputError(path, f"{where}image {name!r} appears twice", line)
        try:
            M = np.array(frame.get("transform_matrix"), dtype=np.float64)
        except (TypeError, ValueError):
            M = np.empty(0)
        if M.shape not in ((4, 4), (3, 4)) or not np.all(np.isfinite(M)):
            raise InputError(path, f"{where}transform_matrix must be a finite 4 × 4 (or 3 × 4) matrix", line)
        if M.shape == (4, 4) and np.max(np.abs(M[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-6:
            raise InputError(path, f"{where}transform_matrix's last row must be 0 0 0 1, got {M[3].tolist()}", line)
        try:
            R_world_from_cam = rotation_from_file(M[:3, :3] @ _GL_FROM_CV[:3, :3])
        except ValueError as exc:
            raise InputError(path, f"{where}transform_matrix's rotation is {exc}", line) from None
        center = M[:3, 3]
        intr = {**top, **{key: frame[key] for key in _INTRINSIC_KEYS if key in frame}}
        size = _image_size(path, line, where, intr, os.path.join(folder, frame_file), image_size)
        camera = _camera(path, line, where, intr, size)
        out[name] = NerfFrame(camera, Rigid3(R_world_from_cam.T, -R_world_from_cam.T @ center))
    return out
