"""NeRF training data: posed images from a transforms.json folder or a sparse model, as rays in a unit box.

Two sources give the same ``NerfDataset``:

- a transforms.json folder (Blender / instant-ngp / nerfstudio conventions, read by ``raybundle.io.nerf``):
  ``transforms_train.json`` where it exists, else ``transforms.json``; RGBA images are composited on a background;
- a COLMAP or raybundle sparse model (``sparse/N`` of a ``raybundle sfm`` run) with its images, undistorted to
  pinhole (OpenCV's ``undistort`` with the same focal lengths and principal point).

The world is mapped into the scene box [-1, 1]^3 by ``x_scene = (x_world - center) * scale``: from the sparse
points (their 1st..99th percentiles, padded) when there are any, else from the cameras (the point closest to every
optical axis, and the half-width the cameras' field of view covers there). Images are downscaled by an integer
factor by area averaging (premultiplied alpha, so edges stay right). Pixels follow raybundle: the top-left pixel
centre is at (0, 0).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3

__all__ = [
    "DataOptions",
    "NerfDataset",
    "find_transforms",
    "load_dataset",
    "load_sparse_model",
    "load_transforms",
    "pixel_rays",
]

log = logging.getLogger(__name__)


@dataclass
class DataOptions:
    """How images become training data.

    downscale: integer factor (area averaging). background: RGB in [0, 1] under transparent pixels.
    holdout_every: keep every N-th frame (0, N, 2N, ...) back for evaluation; 0 keeps none.
    transforms: the transforms file to read in a folder (default transforms_train.json, else transforms.json).
    """

    downscale: int = 1
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    holdout_every: int = 0
    transforms: str | None = None


@dataclass
class NerfDataset:
    """Posed images in scene coordinates (the unit box).

    images (N, H, W, 3) float32 in [0, 1]; cameras: N pinhole ``Camera`` (PINHOLE or SIMPLE_PINHOLE) at the
    images' size; cam_from_scene: N ``Rigid3``; names: N image names. center (3,), scale: x_scene =
    (x_world - center) * scale. near, far: depth range over all pixels (scene units). source: what was read.
    """

    images: np.ndarray
    cameras: list[Camera]
    cam_from_scene: list[Rigid3]
    names: list[str]
    center: np.ndarray
    scale: float
    near: float = 0.0
    far: float = 0.0
    source: str = ""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def height(self) -> int:
        return int(self.images.shape[1])

    @property
    def width(self) -> int:
        return int(self.images.shape[2])

    def subset(self, indices) -> NerfDataset:
        """The frames at ``indices`` (same box)."""
        idx = [int(i) for i in indices]
        return NerfDataset(
            self.images[idx],
            [self.cameras[i] for i in idx],
            [self.cam_from_scene[i] for i in idx],
            [self.names[i] for i in idx],
            self.center,
            self.scale,
            self.near,
            self.far,
            self.source,
            self.background,
            dict(self.extra),
        )

    def split(self, holdout_every: int) -> tuple[NerfDataset, NerfDataset | None]:
        """(train, held out): every ``holdout_every``-th frame (0, N, 2N, ...) is held out; 0 holds out none."""
        if holdout_every <= 0:
            return self, None
        held = [i for i in range(len(self)) if i % holdout_every == 0]
        train = [i for i in range(len(self)) if i % holdout_every != 0]
        if not train:
            raise InputError(
                self.source, f"--holdout-every {holdout_every} leaves no frame to train on ({len(self)} frames)"
            )
        return self.subset(train), self.subset(held)

    def rays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origins (N·H·W, 3), unit directions (N·H·W, 3), colours (N·H·W, 3)) float32, image after image."""
        o, d = zip(*(pixel_rays(c, p) for c, p in zip(self.cameras, self.cam_from_scene, strict=True)), strict=True)
        return (
            np.concatenate(o).astype(np.float32),
            np.concatenate(d).astype(np.float32),
            self.images.reshape(-1, 3).astype(np.float32),
        )


def pixel_rays(camera: Camera, cam_from_world: Rigid3) -> tuple[np.ndarray, np.ndarray]:
    """Rays through every pixel centre of ``camera``, row-major: origins (H·W, 3) and unit directions (H·W, 3) in
    world coordinates (float64). Through the camera model's exact inverse, distortion included."""
    from raybundle.camera.projection import unproject

    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    xy = unproject(camera, np.column_stack([u.ravel(), v.ravel()]))
    d_cam = np.column_stack([xy, np.ones(len(xy))])
    d = d_cam @ cam_from_world.rotation  # R^T d for each row
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origin = -cam_from_world.rotation.T @ cam_from_world.translation
    return np.broadcast_to(origin, d.shape).copy(), d


# --------------------------------------------------------------------------------------------------- images


def _read_rgba(path: str, source: str, where: str) -> np.ndarray:
    """(H, W, 4) float32 in [0, 1] with alpha (1 where the file has none)."""
    from PIL import Image, UnidentifiedImageError

    if not os.path.isfile(path):
        raise MissingInputError(source, f"{where}image {path} does not exist")
    try:
        with Image.open(path) as img:
            arr = np.asarray(img.convert("RGBA"), dtype=np.float32) / 255.0
    except (OSError, UnidentifiedImageError) as exc:
        raise InputError(source, f"{where}cannot read image {path} ({exc})") from None
    return arr


def _downscale_area(rgba: np.ndarray, factor: int, background, source: str, where: str) -> np.ndarray:
    """Composite premultiplied RGBA on ``background`` after averaging ``factor`` × ``factor`` blocks: (h, w, 3)."""
    h, w = rgba.shape[0] // factor, rgba.shape[1] // factor
    if h == 0 or w == 0:
        raise InputError(
            source, f"{where}image of {rgba.shape[1]} x {rgba.shape[0]} px is smaller than --downscale {factor}"
        )
    premult = np.concatenate([rgba[..., :3] * rgba[..., 3:], rgba[..., 3:]], axis=-1)[: h * factor, : w * factor]
    small = premult.reshape(h, factor, w, factor, 4).mean(axis=(1, 3))
    return small[..., :3] + np.asarray(background, np.float32) * (1.0 - small[..., 3:])


def _scaled_camera(camera: Camera, factor: int, width: int, height: int) -> Camera:
    """``camera`` for images downscaled by ``factor``: pixel centres map by (u + 0.5) / factor - 0.5."""
    g = get_camera_model(camera.model).expand @ camera.params
    fx, fy, cx, cy = g[0] / factor, g[1] / factor, (g[2] + 0.5) / factor - 0.5, (g[3] + 0.5) / factor - 0.5
    if camera.model == "SIMPLE_PINHOLE":
        return Camera("SIMPLE_PINHOLE", [fx, cx, cy], width, height)
    return Camera("PINHOLE", [fx, fy, cx, cy], width, height)


def _undistorted(rgba: np.ndarray, camera: Camera) -> tuple[np.ndarray, Camera]:
    """The image resampled to the pinhole camera with the same focal lengths and principal point."""
    g = get_camera_model(camera.model).expand @ camera.params
    pinhole = Camera("PINHOLE", g[:4], camera.width, camera.height)
    if not np.any(g[4:]):
        return rgba, pinhole
    import cv2

    K = np.array([[g[0], 0, g[2]], [0, g[1], g[3]], [0, 0, 1.0]])
    return cv2.undistort(rgba, K, g[4:8]), pinhole


# --------------------------------------------------------------------------------------------------- the box


def _box_from_cameras(cameras: list[Camera], cam_from_world: list[Rigid3]) -> tuple[np.ndarray, float]:
    """(center, half-width): the point closest to every optical axis, and the half-width of the field of view
    there (mean over cameras): the box the cameras frame."""
    A, b, centres, axes = np.zeros((3, 3)), np.zeros(3), [], []
    for pose in cam_from_world:
        c = -pose.rotation.T @ pose.translation
        a = pose.rotation[2]  # optical axis in world coordinates
        P = np.eye(3) - np.outer(a, a)
        A += P
        b += P @ c
        centres.append(c)
        axes.append(a)
    centres = np.array(centres)
    if np.linalg.cond(A) > 1e8:  # parallel axes (a forward-facing capture): look at the mean depth ahead
        center = centres.mean(axis=0) + np.mean(axes, axis=0) * np.linalg.norm(np.ptp(centres, axis=0))
    else:
        center = np.linalg.solve(A, b)
    halves = []
    for camera, c in zip(cameras, centres, strict=True):
        g = get_camera_model(camera.model).expand @ camera.params
        tan_half = 0.5 * max(camera.width / g[0], camera.height / g[1])
        halves.append(np.linalg.norm(c - center) * tan_half)
    return center, float(np.mean(halves))


def _box_from_points(xyz: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = np.percentile(xyz, 1, axis=0), np.percentile(xyz, 99, axis=0)
    return 0.5 * (lo + hi), float(0.5 * np.max(hi - lo) * 1.1)


def _near_far(ds: NerfDataset) -> tuple[float, float]:
    """Depth range of the box [-1, 1]^3 over the cameras' centres: (distance to the box, to its far corner)."""
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    near, far = np.inf, 0.0
    for pose in ds.cam_from_scene:
        c = -pose.rotation.T @ pose.translation
        outside = np.maximum(np.abs(c) - 1.0, 0.0)
        near = min(near, float(np.linalg.norm(outside)))
        far = max(far, float(np.max(np.linalg.norm(corners - c, axis=1))))
    return max(near, 1e-3), far


def _assemble(images, cameras, poses, names, source, center, half, background, extra=None) -> NerfDataset:
    scale = 1.0 / half
    cam_from_scene = [Rigid3(p.rotation, p.translation + p.rotation @ center) for p in poses]
    # x_cam = R (x_scene / scale + center) + t: keep R, put the scale into the translation (scene units).
    cam_from_scene = [Rigid3(p.rotation, p.translation * scale) for p in cam_from_scene]
    ds = NerfDataset(
        np.stack(images).astype(np.float32),
        cameras,
        cam_from_scene,
        names,
        np.asarray(center),
        float(scale),
        source=source,
        background=tuple(float(x) for x in background),
        extra=extra or {},
    )
    ds.near, ds.far = _near_far(ds)
    return ds


def _check_sizes(sizes: list[tuple[int, int]], names: list[str], source: str) -> None:
    for (w, h), name in zip(sizes, names, strict=True):
        if (w, h) != sizes[0]:
            raise InputError(
                source,
                f"frame {name}: image is {w} x {h} px but {names[0]} is {sizes[0][0]} x "
                f"{sizes[0][1]}; NeRF needs images of one size",
            )


# --------------------------------------------------------------------------------------------- the loaders


def find_transforms(folder: str, transforms: str | None = None) -> str:
    """The transforms file of a folder: ``transforms`` if given (relative to the folder), else
    transforms_train.json, else transforms.json. MissingInputError if there is none."""
    if transforms is not None:
        path = (
            transforms if os.path.isabs(transforms) or os.path.exists(transforms) else os.path.join(folder, transforms)
        )
        if not os.path.isfile(path):
            raise MissingInputError(path)
        return path
    for name in ("transforms_train.json", "transforms.json"):
        path = os.path.join(folder, name)
        if os.path.isfile(path):
            return path
    raise MissingInputError(
        os.path.join(folder, "transforms.json"), "no transforms_train.json or transforms.json in this folder"
    )


def load_transforms(
    path: str, options: DataOptions | None = None, box: tuple[np.ndarray, float] | None = None
) -> NerfDataset:
    """A transforms.json file (or a folder holding one) as a ``NerfDataset``.

    box: (center, half-width) in world units to reuse another dataset's normalisation (evaluation views must share
    the training box); default from the cameras, or ``aabb_scale``-free Blender sets alike.
    """
    import json

    from raybundle.io.nerf import _frame_path, read_transforms_json

    options = options or DataOptions()
    if os.path.isdir(path):
        path = find_transforms(path, options.transforms)
    frames = read_transforms_json(path)
    with open(path, encoding="utf-8") as fh:
        doc = json.load(fh)
    folder = os.path.dirname(path)
    files = [_frame_path(f["file_path"]) for f in doc["frames"]]
    images, cameras, poses, names, sizes = [], [], [], [], []
    for k, ((name, frame), file) in enumerate(zip(frames.items(), files, strict=True)):
        where = f"frames[{k}] ({name}): "
        rgba = _read_rgba(os.path.join(folder, file), path, where)
        if (rgba.shape[1], rgba.shape[0]) != (frame.camera.width, frame.camera.height):
            raise InputError(
                path,
                f"{where}the image is {rgba.shape[1]} x {rgba.shape[0]} px, the file says "
                f"{frame.camera.width} x {frame.camera.height}",
            )
        rgba, camera = _undistorted(rgba, frame.camera)
        sizes.append((rgba.shape[1], rgba.shape[0]))
        names.append(name)
        small = _downscale_area(rgba, options.downscale, options.background, path, where)
        images.append(small)
        cameras.append(_scaled_camera(camera, options.downscale, small.shape[1], small.shape[0]))
        poses.append(frame.cam_from_world)
    _check_sizes(sizes, names, path)
    if box is None:
        box = _box_from_cameras(cameras, poses)
    return _assemble(images, cameras, poses, names, path, box[0], box[1], options.background)


def load_sparse_model(
    model_dir: str, image_dir: str, options: DataOptions | None = None, box: tuple[np.ndarray, float] | None = None
) -> NerfDataset:
    """A COLMAP / raybundle sparse model (``model_dir``: cameras, images, points3D in .bin or .txt) and its images
    (``image_dir``) as a ``NerfDataset``, undistorted to pinhole; the box from the sparse points."""
    from raybundle.io.colmap import read_model

    options = options or DataOptions()
    rec = read_model(model_dir)
    ids = rec.registered_image_ids()
    if not ids:
        raise InputError(model_dir, "the model has no registered image")
    images, cameras, poses, names, sizes = [], [], [], [], []
    for i in ids:
        img = rec.images[i]
        where = f"image {img.name} (id {i}): "
        rgba = _read_rgba(os.path.join(image_dir, img.name), model_dir, where)
        cam = rec.camera(img.camera_id)
        if (rgba.shape[1], rgba.shape[0]) != (cam.width, cam.height):
            raise InputError(
                model_dir,
                f"{where}the image is {rgba.shape[1]} x {rgba.shape[0]} px, its camera {cam.width} x {cam.height}",
            )
        rgba, pinhole = _undistorted(rgba, cam)
        sizes.append((rgba.shape[1], rgba.shape[0]))
        names.append(img.name)
        small = _downscale_area(rgba, options.downscale, options.background, model_dir, where)
        images.append(small)
        cameras.append(_scaled_camera(pinhole, options.downscale, small.shape[1], small.shape[0]))
        poses.append(img.cam_from_world)
    _check_sizes(sizes, names, model_dir)
    if box is None:
        xyz = np.array([p.xyz for p in rec.points.values()]) if rec.points else np.empty((0, 3))
        box = _box_from_points(xyz) if len(xyz) >= 10 else _box_from_cameras(cameras, poses)
    return _assemble(
        images, cameras, poses, names, model_dir, box[0], box[1], options.background, {"num_points": len(rec.points)}
    )


def _sfm_model_dir(folder: str) -> str | None:
    """The largest model of a ``raybundle sfm`` output (sparse/N), or a folder that is a model itself."""
    for name in ("cameras.bin", "cameras.txt"):
        if os.path.isfile(os.path.join(folder, name)):
            return folder
    sparse = os.path.join(folder, "sparse")
    if os.path.isdir(sparse):
        models = sorted(d for d in os.listdir(sparse) if d.isdigit())
        if models:
            return os.path.join(sparse, models[0])  # raybundle sfm writes the largest model as sparse/0
    return None


def load_dataset(
    path: str,
    options: DataOptions | None = None,
    image_dir: str | None = None,
    box: tuple[np.ndarray, float] | None = None,
) -> NerfDataset:
    """Whatever ``path`` holds: a transforms file, a folder with one, a sparse model, or a ``raybundle sfm`` output
    (its sparse/0 and the image folder in its report.json, or ``image_dir``)."""
    options = options or DataOptions()
    if os.path.isfile(path):
        return load_transforms(path, options, box)
    if not os.path.isdir(path):
        raise MissingInputError(path)
    has_transforms = options.transforms is not None or any(
        os.path.isfile(os.path.join(path, n)) for n in ("transforms_train.json", "transforms.json")
    )
    model = _sfm_model_dir(path)
    # A raybundle sfm output has both sparse/ and transforms.json: read the model, whose points give the box.
    sfm_output = os.path.isfile(os.path.join(path, "report.json")) and os.path.isdir(os.path.join(path, "sparse"))
    if model is not None and (image_dir is not None or not has_transforms or sfm_output) and options.transforms is None:
        return load_sparse_model(model, image_dir or _sfm_image_dir(path), options, box)
    return load_transforms(path, options, box)


def _sfm_image_dir(folder: str) -> str:
    """The image folder of a ``raybundle sfm`` output: ``images_dir`` in its report.json, else an images/ beside."""
    import json

    report = os.path.join(folder, "report.json")
    try:
        with open(report, encoding="utf-8") as fh:
            images = json.load(fh).get("images_dir")
    except (OSError, ValueError, AttributeError):
        images = None
    if isinstance(images, str):
        for candidate in (images, os.path.join(folder, images)):
            if os.path.isdir(candidate):
                return candidate
    if os.path.isdir(os.path.join(folder, "images")):
        return os.path.join(folder, "images")
    raise InputError(folder, "a sparse model without its images: pass the image folder (--images DIR)")


def ray_count(ds: NerfDataset) -> int:
    return len(ds) * ds.height * ds.width
