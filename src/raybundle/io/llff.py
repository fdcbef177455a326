"""Reader for LLFF's ``poses_bounds.npy`` (Mildenhall et al., "Local Light Field Fusion", SIGGRAPH 2019), the
camera file of the forward-facing NeRF scenes (``nerf_llff_data``: fern, flower, ...).

The file is a float64 array (N, 17), one row per image in the sorted order of the image names (LLFF's
``imgs2poses.py`` writes COLMAP's poses that way). Each row is a 3 × 5 matrix, row-major, ``[c0 c1 c2 | C | hwf]``:
the camera-to-world rotation's columns in LLFF's camera axis order (down, right, backwards), the camera centre C
in the world, and (height, width, focal) of the full-size images in pixels; then the near and far scene depth
bounds of that view. In raybundle's camera frame (x right, y down, z forward) the axes are x = c1, y = c0,
z = −c2. The principal point is the image centre (LLFF drops COLMAP's radial term), which is (w − 1)/2, (h − 1)/2
with raybundle's pixel centres at integers. The poses come from COLMAP: a reference, not ground truth.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io._rotation import rotation_from_file

__all__ = ["LlffPose", "read_llff_poses"]


@dataclass(frozen=True, eq=False)
class LlffPose:
    """One image's row: camera (``Camera`` SIMPLE_PINHOLE at the downscaled size), cam_from_world (``Rigid3``),
    near and far depth bounds (world units)."""

    camera: Camera
    cam_from_world: Rigid3
    near: float
    far: float


def read_llff_poses(path: str | os.PathLike, image_names: Sequence[str], downscale: float = 8
                    ) -> dict[str, LlffPose]:
    """{image name: LlffPose} from a poses_bounds.npy; row k belongs to ``image_names[k]``.

    image_names: the N image names in LLFF's order, the sorted file names of the image folder. downscale: how
    much smaller the images used are than the full-size ones the focal length is for (8 for ``images_8``, 1 for
    ``images``); the camera's size is (w, h) / downscale, rounded. Raises MissingInputError for a missing file,
    ValueError for a non-positive downscale, and InputError naming the file and the row (as ``row k``, 1-based)
    for a file that is not an (N, 17) float array, N ≠ len(image_names), repeated names, a value that is not
    finite, a rotation that is not one, a non-positive size or focal length, or bounds that are not
    0 < near < far.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    if not (isinstance(downscale, int | float) and np.isfinite(downscale) and downscale > 0):
        raise ValueError(f"downscale must be a positive number, got {downscale!r}")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read as a .npy array: {exc}") from None
    if data.ndim != 2 or data.shape[1] != 17 or not np.issubdtype(data.dtype, np.floating):
        raise InputError(path, f"expected a float array of shape (N, 17), got {data.dtype} {data.shape}")
    names = list(image_names)
    if len(names) != data.shape[0]:
        raise InputError(path, f"the file has {data.shape[0]} rows for {len(names)} image names")
    if len(set(names)) != len(names):
        raise InputError(path, "image_names has repeated names")
    out: dict[str, LlffPose] = {}
    for k, (name, row) in enumerate(zip(names, data.astype(np.float64), strict=True), start=1):
        where = f"row {k} ({name}): "
        if not np.all(np.isfinite(row)):
            raise InputError(path, where + "a value is not finite")
        pose = row[:15].reshape(3, 5)
        down, right, back = pose[:, 0], pose[:, 1], pose[:, 2]
        try:
            R = rotation_from_file(np.column_stack([right, down, -back]))  # world_from_cam, x right, y down, z fwd
        except ValueError as exc:
            raise InputError(path, f"{where}the rotation is {exc}") from None
        h, w, f = pose[:, 4] / downscale
        if not (h > 0 and w > 0 and f > 0):
            raise InputError(path, f"{where}height, width and focal must be positive, got {pose[:, 4].tolist()}")
        near, far = float(row[15]), float(row[16])
        if not 0 < near < far:
            raise InputError(path, f"{where}bounds must satisfy 0 < near < far, got {near:g}, {far:g}")
        width, height = round(w), round(h)
        camera = Camera("SIMPLE_PINHOLE", [f, w / 2 - 0.5, h / 2 - 0.5], width, height)
        out[name] = LlffPose(camera, Rigid3(R.T, -R.T @ pose[:, 3]), near, far)
    return out
