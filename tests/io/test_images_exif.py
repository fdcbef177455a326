"""Tests for raybundle.io.images.exif_focal_length_px on JPEGs written here with Pillow."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

from raybundle.errors import MissingInputError
from raybundle.io.images import exif_focal_length_px

EXIF_IFD = 0x8769


def _jpeg(path, tags: dict, size=(80, 60)) -> str:
    img = Image.fromarray(np.zeros((size[1], size[0], 3), np.uint8))
    exif = Image.Exif()
    exif[0x010F] = "raybundle test camera"  # Make, in the main IFD
    exif.get_ifd(EXIF_IFD).update(tags)
    img.save(path, exif=exif)
    return str(path)


def test_focal_length_35mm(tmp_path):
    path = _jpeg(tmp_path / "a.jpg", {0xA405: 28, 0x920A: IFDRational(4, 1)})
    assert exif_focal_length_px(path, 4000, 3000) == pytest.approx(28 / 36 * 4000)
    assert exif_focal_length_px(path, 3000, 4000) == pytest.approx(28 / 36 * 4000)  # the long side either way


def test_focal_length_with_focal_plane_resolution(tmp_path):
    # 4.5 mm lens, 4000 px per cm on the sensor (2.5 µm pixels): 1800 px.
    path = _jpeg(tmp_path / "b.jpg", {0x920A: IFDRational(45, 10), 0xA20E: IFDRational(4000, 1), 0xA210: 3})
    assert exif_focal_length_px(path, 80, 60) == pytest.approx(1800.0)
    # Tagged as taken at 4000 × 3000 and resized to 800 × 600 afterwards: the focal scales with the image.
    path = _jpeg(tmp_path / "c.jpg", {0x920A: IFDRational(45, 10), 0xA20E: IFDRational(4000, 1), 0xA210: 3,
                                      0xA002: 4000, 0xA003: 3000})
    assert exif_focal_length_px(path, 800, 600) == pytest.approx(1800.0 / 5)
    # Inches (unit 2, also the default when the unit tag is absent).
    path = _jpeg(tmp_path / "d.jpg", {0x920A: IFDRational(5, 1), 0xA20E: IFDRational(2540, 1)})
    assert exif_focal_length_px(path, 80, 60) == pytest.approx(500.0)


def test_absent_or_unusable_tags(tmp_path):
    plain = tmp_path / "plain.jpg"
    Image.fromarray(np.zeros((6, 8), np.uint8)).save(plain)
    assert exif_focal_length_px(plain, 8, 6) is None
    assert exif_focal_length_px(_jpeg(tmp_path / "e.jpg", {}), 80, 60) is None
    assert exif_focal_length_px(_jpeg(tmp_path / "f.jpg", {0x920A: IFDRational(5, 1)}), 80, 60) is None  # no sensor
    assert exif_focal_length_px(_jpeg(tmp_path / "g.jpg", {0xA405: 0}), 80, 60) is None  # 0 means unknown
    not_image = tmp_path / "h.jpg"
    not_image.write_bytes(b"not an image")
    assert exif_focal_length_px(not_image, 80, 60) is None


def test_bad_input(tmp_path):
    with pytest.raises(MissingInputError):
        exif_focal_length_px(tmp_path / "missing.jpg", 80, 60)
    path = _jpeg(tmp_path / "a.jpg", {0xA405: 28})
    with pytest.raises(ValueError, match="positive"):
        exif_focal_length_px(path, 0, 60)
