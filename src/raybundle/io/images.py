"""Image files: decode with OpenCV, read the EXIF focal length with Pillow.

Errors name the file, so a pipeline can report a bad image and go on with the others.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from raybundle.errors import InputError, MissingInputError

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp")


def read_image(path: str | os.PathLike, grayscale: bool = True) -> np.ndarray:
    """Decode an image file: (H, W) uint8 when ``grayscale``, else (H, W, 3) uint8 in RGB order.

    Raises MissingInputError if the file does not exist and InputError if it cannot be decoded.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    # cv2.imread returns None for unreadable files instead of raising; imdecode on the bytes behaves the same but
    # also copes with non-ASCII paths.
    data = np.fromfile(path, dtype=np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR
    image = cv2.imdecode(data, flag) if data.size else None
    if image is None:
        raise InputError(path, "cannot decode the image (corrupt or not an image)")
    if image.dtype != np.uint8:  # 16-bit PNG/TIFF
        image = (image / 257).astype(np.uint8)
    return image if grayscale else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def list_images(folder: str | os.PathLike) -> list[str]:
    """Image files directly inside ``folder`` (by extension), sorted by name."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise MissingInputError(folder, "no such folder")
    return sorted(os.path.join(folder, n) for n in os.listdir(folder)
                  if n.lower().endswith(IMAGE_EXTENSIONS) and os.path.isfile(os.path.join(folder, n)))
