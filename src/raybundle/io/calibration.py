"""Reader for a camera calibration matrix K stored as text: three rows of three numbers (like the RBE549 seed's
``calibration.txt``), separated by spaces, tabs or commas."""

from __future__ import annotations

import os

import numpy as np

from raybundle.errors import InputError, MissingInputError


def read_calibration(path: str | os.PathLike) -> np.ndarray:
    """K (3, 3) from a text file; InputError naming the file and line for anything but a valid upper-triangular
    K with positive focal lengths and K[2] = (0, 0, 1)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    rows, lines = [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, start=1):
            text = line.split("#", 1)[0].replace(",", " ").strip()
            if not text:
                continue
            try:
                values = [float(v) for v in text.split()]
            except ValueError:
                raise InputError(path, f"expected three numbers, got {line.strip()!r}", number) from None
            if len(values) != 3 or not all(np.isfinite(values)):
                raise InputError(path, f"expected three finite numbers, got {line.strip()!r}", number)
            rows.append(values)
            lines.append(number)
    if len(rows) != 3:
        raise InputError(path, f"expected 3 rows of K, found {len(rows)}")
    K = np.array(rows)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(path, "the focal lengths K[0, 0] and K[1, 1] must be positive", lines[0])
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise InputError(path, "K must be upper triangular with last row 0 0 1", lines[2])
    return K


# A K whose field of view lies outside these bounds (degrees, on either axis) is a K for another image size or a typo
# (f = 5.3 px: a focal length in millimetres).
MIN_FOV_DEG, MAX_FOV_DEG = 5.0, 170.0
# Lenses put the principal point near the image centre (a few per cent off); one a third of the image away belongs
# to a K of another size (an 800 × 600 K on 400 × 300 images puts it at the right edge).
MAX_PRINCIPAL_OFFSET = 1.0 / 3.0


def scale_calibration(K: np.ndarray, from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """K (3, 3) of images ``from_size`` (width, height) rescaled to ``to_size``, with the pixel-centre convention
    of raybundle (the top-left pixel's centre at (0, 0)): u' = s·(u + 0.5) − 0.5."""
    sx, sy = to_size[0] / from_size[0], to_size[1] / from_size[1]
    out = np.array(K, dtype=np.float64)
    out[0, :] *= sx
    out[1, :] *= sy
    out[0, 2] += 0.5 * sx - 0.5
    out[1, 2] += 0.5 * sy - 0.5
    return out


def check_calibration(path: str | os.PathLike, K: np.ndarray, size: tuple[int, int]) -> None:
    """InputError naming ``path`` unless K (3, 3) suits images of ``size`` (width, height): its principal point
    inside the image, at most a third of the image from its centre, and a field of view between 5° and 170° on
    both axes."""
    w, h = size
    cx, cy = float(K[0, 2]), float(K[1, 2])
    hint = " (a K for another image size? --calibration-size W H rescales it)"
    if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
        raise InputError(path, f"principal point ({cx:g}, {cy:g}) lies outside the {w} × {h} images{hint}")
    if abs(cx - (w - 1) / 2) > w * MAX_PRINCIPAL_OFFSET or abs(cy - (h - 1) / 2) > h * MAX_PRINCIPAL_OFFSET:
        raise InputError(path, f"principal point ({cx:g}, {cy:g}) lies more than a third of the image from the "
                               f"centre of the {w} × {h} images{hint}")
    for axis, f, n in (("horizontal", float(K[0, 0]), w), ("vertical", float(K[1, 1]), h)):
        fov = float(np.degrees(2.0 * np.arctan2(n / 2.0, f)))
        if not MIN_FOV_DEG <= fov <= MAX_FOV_DEG:
            raise InputError(path, f"focal length {f:g} px gives a {axis} field of view of {fov:.1f}° on the "
                                   f"{w} × {h} images, outside {MIN_FOV_DEG:g}°..{MAX_FOV_DEG:g}°{hint}")
