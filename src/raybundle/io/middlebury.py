"""Reader for the camera files of the Middlebury multi-view stereo data sets (``*_par.txt``; Seitz, Curless,
Diebel, Scharstein & Szeliski, CVPR 2006).

The first line is the number of images; each later line is ``name k11 k12 k13 k21 ... k33 r11 ... r33 t1 t2 t3``
with the projection P = K·[R | t], i.e. R, t are cam_from_world in raybundle's convention.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3


@dataclass(frozen=True, eq=False)
class MiddleburyCamera:
    """K (3, 3) and cam_from_world of one image."""

    K: np.ndarray
    cam_from_world: Rigid3


def read_middlebury_par(path: str | os.PathLike) -> dict[str, MiddleburyCamera]:
    """{image name: MiddleburyCamera}; InputError naming the file and line for a malformed file."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    with open(path, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().splitlines()
    if not lines or not lines[0].strip().isdigit():
        raise InputError(path, "the first line must be the number of images", 1)
    count = int(lines[0])
    cameras: dict[str, MiddleburyCamera] = {}
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 22:
            raise InputError(path, f"expected a name and 21 numbers, got {len(fields)} fields", number)
        try:
            values = np.array([float(v) for v in fields[1:]])
        except ValueError:
            raise InputError(path, "a value is not a number", number) from None
        if not np.all(np.isfinite(values)):
            raise InputError(path, "a value is not finite", number)
        try:
            pose = Rigid3(values[9:18].reshape(3, 3), values[18:21])
        except ValueError as exc:
            raise InputError(path, f"R is not a rotation ({exc})", number) from None
        cameras[fields[0]] = MiddleburyCamera(values[:9].reshape(3, 3), pose)
    if len(cameras) != count:
        raise InputError(path, f"the header announces {count} images, the file lists {len(cameras)}")
    return cameras
