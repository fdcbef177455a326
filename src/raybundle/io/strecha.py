"""Reader for the ground-truth camera files of the Strecha et al. multi-view benchmark (``*.camera``).

C. Strecha, W. von Hansen, L. Van Gool, P. Fua, U. Thoennessen, "On Benchmarking Camera Calibration and Multi-View
Stereo for High Resolution Imagery", CVPR 2008 (Herz-Jesus-P8, entry-P10, fountain-P11, ...). One file per image,
named after it plus ``.camera`` (``0000.jpg.camera``), with 26 numbers on 9 lines::

    K          3 lines of 3 (fx s cx / 0 fy cy / 0 0 1)
    radial     1 line of 3 (k1 k2 k3; 0 0 0 in the published sets, whose images are undistorted)
    R          3 lines of 3: the camera-to-world rotation (its columns are the camera axes in the world)
    C          1 line of 3: the camera centre in the world
    w h        1 line: the image size in pixels

The projection is P = K·Rᵀ·[I | −C], so cam_from_world is (Rᵀ, −Rᵀ·C) in raybundle's convention (+z forward,
y down). K is taken as written, with pixel (0, 0) the centre of the top-left pixel as in raybundle (the files do not
say; half a pixel is far below their 3072 × 2048 images' ground-truth accuracy).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io._rotation import rotation_from_file
from raybundle.io._text import read_lines

__all__ = ["CAMERA_SUFFIX", "StrechaCamera", "read_strecha_camera", "read_strecha_cameras"]

CAMERA_SUFFIX = ".camera"
# Number of values on each of the 9 lines.
_LAYOUT = (3, 3, 3, 3, 3, 3, 3, 3, 2)


@dataclass(frozen=True, eq=False)
class StrechaCamera:
    """One image's ground truth.

    camera: ``Camera`` PINHOLE (fx, fy, cx, cy), or OPENCV (fx, fy, cx, cy, k1, k2, 0, 0) when the file has
    radial terms, with the image size; cam_from_world: ``Rigid3`` (rotation Rᵀ, translation −Rᵀ·C); K (3, 3) and
    radial (3,) as written.
    """

    camera: Camera
    cam_from_world: Rigid3
    K: np.ndarray
    radial: np.ndarray

    @property
    def width(self) -> int:
        return self.camera.width

    @property
    def height(self) -> int:
        return self.camera.height

    @property
    def center(self) -> np.ndarray:
        """Camera centre C (3,) in world coordinates."""
        return self.cam_from_world.inverse().translation

    def projection_matrix(self) -> np.ndarray:
        """P (3, 4) = K·[Rᵀ | −Rᵀ·C] (pixels, no distortion)."""
        return self.K @ self.cam_from_world.matrix()[:3]


def read_strecha_camera(path: str | os.PathLike) -> StrechaCamera:
    """One ``.camera`` file. MissingInputError when absent; InputError naming the file and line for a wrong
    number of values, a value that is not a finite number, a K with skew or a wrong last row, an R that is not a
    rotation, a k3 (no raybundle model has it) or a non-positive image size."""
    path = os.fspath(path)
    rows = [(number, line.split()) for number, line in enumerate(read_lines(path), start=1) if line.strip()]
    if len(rows) != len(_LAYOUT):
        raise InputError(path, f"expected {len(_LAYOUT)} non-empty lines (K, radial, R, C, size), got {len(rows)}")
    values = []
    for (number, fields), count in zip(rows, _LAYOUT, strict=True):
        if len(fields) != count:
            raise InputError(path, f"expected {count} numbers, got {len(fields)}", number)
        try:
            row = np.array([float(v) for v in fields])
        except ValueError:
            raise InputError(path, "a value is not a number", number) from None
        if not np.all(np.isfinite(row)):
            raise InputError(path, "a value is not finite", number)
        values.append(row)
    line = [number for number, _ in rows]
    K = np.array(values[0:3])
    if K[0, 1] != 0.0:
        raise InputError(path, f"K has skew {K[0, 1]:g}; raybundle's camera models have none", line[0])
    if K[1, 0] != 0.0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise InputError(path, "K must be upper triangular with last row 0 0 1", line[1] if K[1, 0] else line[2])
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(path, "focal lengths must be positive", line[0] if not K[0, 0] > 0 else line[1])
    radial = values[3]
    if radial[2] != 0.0:
        raise InputError(path, f"radial term k3 = {radial[2]:g}: no raybundle camera model has a third radial term",
                         line[3])
    try:
        R = rotation_from_file(np.array(values[4:7]))
    except ValueError as exc:
        raise InputError(path, f"R (lines {line[4]}-{line[6]}) is {exc}", line[4]) from None
    C = values[7]
    w, h = values[8]
    if not (w == int(w) and h == int(h) and w > 0 and h > 0):
        raise InputError(path, f"image size must be two positive integers, got {w:g} {h:g}", line[8])
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if np.any(radial != 0.0):
        camera = Camera("OPENCV", [fx, fy, cx, cy, radial[0], radial[1], 0.0, 0.0], int(w), int(h))
    else:
        camera = Camera("PINHOLE", [fx, fy, cx, cy], int(w), int(h))
    K.flags.writeable = False
    radial.flags.writeable = False
    return StrechaCamera(camera, Rigid3(R.T, -R.T @ C), K, radial)


def read_strecha_cameras(folder: str | os.PathLike) -> dict[str, StrechaCamera]:
    """Every ``*.camera`` file directly in ``folder``, keyed by image file name (``0000.jpg.camera`` →
    ``0000.jpg``), sorted by name. MissingInputError for a missing folder, InputError when it has no ``.camera``
    file, and the errors of ``read_strecha_camera``."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise MissingInputError(folder, "no such folder")
    names = sorted(n for n in os.listdir(folder) if n.endswith(CAMERA_SUFFIX) and len(n) > len(CAMERA_SUFFIX))
    if not names:
        raise InputError(folder, f"no {CAMERA_SUFFIX} files in this folder")
    return {n.removesuffix(CAMERA_SUFFIX): read_strecha_camera(os.path.join(folder, n)) for n in names}
