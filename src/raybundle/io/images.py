"""Image files: decode with OpenCV, read the EXIF focal length with Pillow.

Errors name the file, so a pipeline can report a bad image and go on with the others.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from raybundle.errors import InputError, MissingInputError

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp")
# Images above this many pixels are refused before decoding: a 161 KB PNG can declare 12000 × 12000 pixels, and
# decoding it, then building a scale space, takes gigabytes. RAYBUNDLE_MAX_IMAGE_PIXELS overrides it.
DEFAULT_MAX_IMAGE_PIXELS = 100_000_000


def max_image_pixels() -> int:
    """The pixel limit of ``read_image``: ``RAYBUNDLE_MAX_IMAGE_PIXELS`` or 100 MP."""
    try:
        return int(float(os.environ.get("RAYBUNDLE_MAX_IMAGE_PIXELS", DEFAULT_MAX_IMAGE_PIXELS)))
    except ValueError:
        return DEFAULT_MAX_IMAGE_PIXELS


def image_size(path: str | os.PathLike) -> tuple[int, int] | None:
    """(width, height) from the file's header, without decoding the pixels; None when Pillow cannot parse it
    (``read_image`` then judges the file). Raises MissingInputError when the file does not exist."""
    from PIL import Image, UnidentifiedImageError

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # the caller judges the size
            with Image.open(path) as img:  # reads the header only
                return int(img.size[0]), int(img.size[1])
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, Image.DecompressionBombError):
        return None


def read_image(path: str | os.PathLike, grayscale: bool = True, max_pixels: int | None = None) -> np.ndarray:
    """Decode an image file: (H, W) uint8 when ``grayscale``, else (H, W, 3) uint8 in RGB order.

    max_pixels: refuse (InputError, before decoding) an image whose header declares more pixels (default
    ``max_image_pixels()``, 100 MP). Raises MissingInputError if the file does not exist and InputError if it
    cannot be decoded.
    """
    import cv2  # here, so that importing raybundle.io does not load OpenCV

    path = os.fspath(path)
    size = image_size(path)
    limit = max_image_pixels() if max_pixels is None else max_pixels
    if size is not None and size[0] * size[1] > limit:
        raise InputError(path, f"is {size[0]} × {size[1]} = {size[0] * size[1] / 1e6:.0f} MP, above the limit of "
                               f"{limit / 1e6:.0f} MP (RAYBUNDLE_MAX_IMAGE_PIXELS raises it); skipped")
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


# EXIF tags (EXIF 2.32, CIPA DC-008): the Exif sub-IFD pointer and the focal-length tags inside it.
_EXIF_IFD = 0x8769
_FOCAL_LENGTH = 0x920A
_FOCAL_LENGTH_35MM = 0xA405
_FOCAL_PLANE_X_RESOLUTION = 0xA20E
_FOCAL_PLANE_RESOLUTION_UNIT = 0xA210
_PIXEL_X_DIMENSION = 0xA002
_PIXEL_Y_DIMENSION = 0xA003
# FocalPlaneResolutionUnit: 2 inch (the default), 3 centimetre, 4 millimetre, 5 micrometre; in millimetres.
_RESOLUTION_UNIT_MM = {1: 25.4, 2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}


def exif_focal_length_px(path: str | os.PathLike, width: int, height: int) -> float | None:
    """The focal length in pixels that the image's EXIF tags imply, or None when they do not give one.

    width, height: the image size in pixels. In order of preference:
    - FocalLengthIn35mmFilm f35 (mm): f_px = f35 / 36 · max(width, height), taking the long side of the image as
      the 36 mm side of a full-frame sensor;
    - FocalLength f (mm) with FocalPlaneXResolution r (pixels per FocalPlaneResolutionUnit): f_px = f · r / unit,
      rescaled by max(width, height) / max(PixelXDimension, PixelYDimension) when the file was resized after the
      tags were written.
    Tags that are missing, zero or not finite are skipped; a file Pillow cannot parse gives None. Raises
    MissingInputError when the file does not exist and ValueError for a non-positive width or height.
    """
    from PIL import Image, UnidentifiedImageError

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    if not (int(width) > 0 and int(height) > 0):
        raise ValueError(f"width and height must be positive, got {width} x {height}")
    try:
        with Image.open(path) as img:
            exif = img.getexif()
            tags = dict(exif)
            tags.update(exif.get_ifd(_EXIF_IFD))
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError):
        return None  # unparsable metadata means no prior, not a bad image: read_image judges the pixels
    long_side = float(max(int(width), int(height)))
    f35 = _positive(tags.get(_FOCAL_LENGTH_35MM))
    if f35 is not None:
        return f35 / 36.0 * long_side
    focal_mm = _positive(tags.get(_FOCAL_LENGTH))
    resolution = _positive(tags.get(_FOCAL_PLANE_X_RESOLUTION))
    unit_mm = _RESOLUTION_UNIT_MM.get(_int_or_none(tags.get(_FOCAL_PLANE_RESOLUTION_UNIT, 2)))
    if focal_mm is None or resolution is None or unit_mm is None:
        return None
    f_px = focal_mm * resolution / unit_mm
    tagged = [_positive(tags.get(_PIXEL_X_DIMENSION)), _positive(tags.get(_PIXEL_Y_DIMENSION))]
    if all(v is not None for v in tagged):
        f_px *= long_side / max(tagged)
    return f_px


def _positive(value) -> float | None:
    """A finite positive float from an EXIF value (int, float or Pillow rational), else None."""
    try:
        v = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def _int_or_none(value) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None
