"""Reader for the RBE549 ``matchingI.txt`` correspondence files (WPI RBE/CS549 SfM project data).

File ``matchingI.txt`` lists features of image I that are matched in later images. The first line is
``nFeatures: N``; each later line is ``n R G B u_I v_I  j1 u_j1 v_j1 ...`` with n the number of images the feature
appears in, so n − 1 (image id, u, v) triples follow. Image ids are 1-based as in the file names. Pixel
coordinates are passed through as the file gives them.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raybundle.errors import InputError, MissingInputError
from raybundle.io._text import is_float, read_lines


@dataclass
class PairMatches:
    """Correspondences between two images: xy1 (K, 2) in image1, xy2 (K, 2) in image2, colours (K, 3) uint8.

    feature (K,) is the row of the feature in its matching file (0-based, header excluded), so features seen in
    several pairs can be chained into tracks.
    """

    image1: int
    image2: int
    xy1: np.ndarray
    xy2: np.ndarray
    colors: np.ndarray
    feature: np.ndarray

    def __len__(self) -> int:
        return int(self.xy1.shape[0])


_NAME = re.compile(r"matching(\d+)\.txt$")


def _image_id_from_name(path: Path) -> int:
    m = _NAME.search(path.name)
    if not m:
        raise InputError(path, "cannot tell the image id: expected a file named matchingI.txt")
    return int(m.group(1))


# Coordinates may be 0- or 1-based (the seed's are MATLAB's), so a point may sit up to this far outside the
# 0-based pixel grid [-0.5, size - 0.5] and still be inside its image.
_BOUNDS_MARGIN_PX = 1.0


def read_matching_txt(path: str | os.PathLike, image_id: int | None = None,
                      image_sizes: list[tuple[int, int]] | None = None) -> dict[tuple[int, int], PairMatches]:
    """Read one ``matchingI.txt``: {(I, j): PairMatches} for every later image j it matches.

    ``image_id`` defaults to the I in the file name. image_sizes: (width, height) of images 1..N, when known:
    then image ids above N and coordinates outside their image (by more than a pixel) are errors too. Raises
    InputError naming the file and line for a missing header, a row whose field count disagrees with its n, a
    non-numeric or non-finite value, a colour outside 0..255, or an image id < 1 or equal to I.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(path)
    current = _image_id_from_name(path) if image_id is None else int(image_id)
    n_images = None if image_sizes is None else len(image_sizes)
    if n_images is not None and not 1 <= current <= n_images:
        raise InputError(path, f"names image {current}, but {n_images} images are given")

    def check_inside(image: int, u: float, v: float, number: int) -> None:
        if image_sizes is None:
            return
        w, h = image_sizes[image - 1]
        lo = -0.5 - _BOUNDS_MARGIN_PX
        if not (lo <= u <= w - 0.5 + _BOUNDS_MARGIN_PX and lo <= v <= h - 0.5 + _BOUNDS_MARGIN_PX):
            raise InputError(path, f"point ({u:g}, {v:g}) lies outside image {image} ({w} × {h} px)", number)

    lines = read_lines(path)
    if not lines or not lines[0].startswith("nFeatures:"):
        raise InputError(path, "expected a header 'nFeatures: N'", 1)
    pairs: dict[int, list] = {}
    for number, text in enumerate(lines[1:], start=2):
        fields = text.split()
        if not fields:
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not is_float(f))
            raise InputError(path, f"expected a number, found {bad!r}", number) from None
        if not np.all(np.isfinite(values)):
            raise InputError(path, "non-finite value", number)
        n = values[0]
        if n != int(n) or n < 2:
            raise InputError(path, f"expected the number of images (an integer ≥ 2) first, found {fields[0]!r}",
                             number)
        n = int(n)
        expected = 6 + 3 * (n - 1)
        if len(values) != expected:
            raise InputError(path, f"a feature seen in {n} images needs {expected} values "
                                   f"(n R G B u v, then {n - 1} × 'image u v'), found {len(values)}", number)
        rgb = values[1:4]
        if any(c < 0 or c > 255 or c != int(c) for c in rgb):
            raise InputError(path, f"colour {rgb} is not three integers in 0..255", number)
        check_inside(current, values[4], values[5], number)
        for k in range(n - 1):
            other, u, v = values[6 + 3 * k: 9 + 3 * k]
            if other != int(other) or other < 1 or other == current:
                raise InputError(path, f"image id {fields[6 + 3 * k]!r} must be an integer ≥ 1 other than "
                                       f"{current}", number)
            if n_images is not None and other > n_images:
                raise InputError(path, f"image id {int(other)} is beyond the {n_images} images given", number)
            check_inside(int(other), u, v, number)
            pairs.setdefault(int(other), []).append((values[4], values[5], u, v, *rgb, number - 2))
    out = {}
    for other, rows in sorted(pairs.items()):
        arr = np.array(rows)
        out[(current, other)] = PairMatches(current, other, arr[:, 0:2], arr[:, 2:4], arr[:, 4:7].astype(np.uint8),
                                            arr[:, 7].astype(np.int64))
    return out


def read_matching_folder(folder: str | os.PathLike,
                         image_sizes: list[tuple[int, int]] | None = None) -> dict[tuple[int, int], PairMatches]:
    """Read every ``matching*.txt`` of a folder into one {(i, j): PairMatches} (i < j as the files list them);
    image_sizes as for ``read_matching_txt``."""
    folder = Path(folder)
    files = sorted(folder.glob("matching*.txt"), key=_image_id_from_name)
    if not files:
        raise InputError(folder, "no matching*.txt files in this folder")
    out: dict[tuple[int, int], PairMatches] = {}
    for f in files:
        out.update(read_matching_txt(f, image_sizes=image_sizes))
    return out

