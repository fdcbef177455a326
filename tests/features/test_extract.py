"""Tests for raybundle.features.extract: extraction over image sets, the workspace cache, failures, workers."""

from __future__ import annotations

import logging
import os
import shutil

import cv2
import numpy as np
import pytest

from raybundle.features import extract as ex
from raybundle.features.detect import FeatureOptions, detect_features
from raybundle.features.extract import FeatureSet, ImageFeatures, extract_features
from raybundle.io.images import read_image

OPTIONS = FeatureOptions(max_num_features=1000)


@pytest.fixture
def images(repo_data, tmp_path) -> list[str]:
    """Copies of Unity Hall images 1 and 2 (the copies may be modified)."""
    out = []
    for name in ("1.png", "2.png"):
        shutil.copy(repo_data / "unityhall" / name, tmp_path / name)
        out.append(str(tmp_path / name))
    return out


@pytest.fixture
def count_detections(monkeypatch):
    calls = []
    real = ex.detect_features

    def counting(image, options):
        calls.append(image.shape)
        return real(image, options)

    monkeypatch.setattr(ex, "detect_features", counting)
    return calls


def test_extract_without_workspace(images):
    fs = extract_features(images, OPTIONS)
    assert isinstance(fs, FeatureSet) and len(fs) == 2 and fs.failed == {}
    assert fs.paths == images and fs.options is OPTIONS
    im = fs[0]
    assert isinstance(im, ImageFeatures)
    assert (im.width, im.height) == (800, 600)
    assert im.focal_length_prior_px is None  # PNG without EXIF
    assert not im.from_cache
    ref = detect_features(read_image(images[0]), OPTIONS)
    np.testing.assert_array_equal(im.keypoints.xy, ref.xy)
    np.testing.assert_array_equal(im.keypoints.descriptors, ref.descriptors)
    assert all(len(i.keypoints) <= 1000 for i in fs.images)


def test_cache_hit_then_recompute_after_change(images, tmp_path, count_detections):
    work = tmp_path / "work"
    first = extract_features(images, OPTIONS, work)
    assert len(count_detections) == 2 and first.num_from_cache == 0
    files = sorted((work / "features").glob("*.npz"))
    assert [f.name.split("-")[0] for f in files] == ["1", "2"]
    mtimes = {f: f.stat().st_mtime_ns for f in files}

    second = extract_features(images, OPTIONS, work)
    assert len(count_detections) == 2  # nothing recomputed
    assert second.num_from_cache == 2
    assert {f: f.stat().st_mtime_ns for f in files} == mtimes
    for a, b in zip(first.images, second.images, strict=True):
        np.testing.assert_array_equal(a.keypoints.descriptors, b.keypoints.descriptors)
        assert (a.width, a.height) == (b.width, b.height)

    # Change image 2's pixels: only it is recomputed, under a new name.
    pixels = cv2.imread(images[1])
    cv2.imwrite(images[1], pixels[:, ::-1])
    third = extract_features(images, OPTIONS, work)
    assert len(count_detections) == 3
    assert [i.from_cache for i in third.images] == [True, False]
    assert not np.array_equal(third[1].keypoints.xy, second[1].keypoints.xy)
    assert len(list((work / "features").glob("2-*.npz"))) == 2

    # Other options: recomputed.
    extract_features(images[:1], FeatureOptions(max_num_features=500), work)
    assert len(count_detections) == 4


def test_unchanged_images_are_not_hashed_again(images, tmp_path, monkeypatch):
    work = tmp_path / "work"
    extract_features(images, OPTIONS, work)
    from raybundle.features import cache as workspace

    monkeypatch.setattr(workspace, "file_sha1", lambda p: pytest.fail(f"{p} hashed although unchanged"))
    assert extract_features(images, OPTIONS, work).num_from_cache == 2


def test_corrupt_cache_file_is_recomputed(images, tmp_path, count_detections):
    work = tmp_path / "work"
    extract_features(images, OPTIONS, work)
    victim = next((work / "features").glob("1-*.npz"))
    victim.write_bytes(b"\x00" * 100)
    fs = extract_features(images, OPTIONS, work)
    assert [i.from_cache for i in fs.images] == [False, True]
    assert len(count_detections) == 3
    assert extract_features(images, OPTIONS, work).num_from_cache == 2  # rewritten whole


def test_corrupt_and_missing_images_are_skipped(images, tmp_path, caplog):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 this is not a jpeg")
    missing = str(tmp_path / "missing.png")
    with caplog.at_level(logging.WARNING):
        fs = extract_features([images[0], str(bad), missing, images[1]], OPTIONS, tmp_path / "work")
    assert fs.paths == images
    assert set(fs.failed) == {str(bad), missing}
    assert "decode" in fs.failed[str(bad)]
    assert "no such file" in fs.failed[missing]
    assert "broken.jpg" in caplog.text and "missing.png" in caplog.text


def test_parallel_equals_serial_and_progress(images):
    seen = []
    par = extract_features(images, OPTIONS, None, num_workers=2, progress=lambda d, t: seen.append((d, t)))
    ser = extract_features(images, OPTIONS)
    assert seen == [(1, 2), (2, 2)]
    assert par.paths == ser.paths
    for a, b in zip(par.images, ser.images, strict=True):
        np.testing.assert_array_equal(a.keypoints.xy, b.keypoints.xy)
        np.testing.assert_allclose(a.keypoints.descriptors, b.keypoints.descriptors, atol=1e-6)


def test_camera_prior(images):
    fs = extract_features(images[:1], OPTIONS)
    im = fs[0]
    assert fs.cameras() == [None]
    cam = im.camera_prior()
    assert cam.model == "SIMPLE_PINHOLE" and (cam.width, cam.height) == (800, 600)
    np.testing.assert_allclose(cam.params, [1.2 * 800, 399.5, 299.5])
    im.focal_length_prior_px = 700.0
    np.testing.assert_allclose(fs.cameras()[0].params, [700.0, 399.5, 299.5])


def test_bad_input(images):
    with pytest.raises(ValueError, match="num_workers"):
        extract_features(images, OPTIONS, num_workers=0)
    with pytest.raises(TypeError):
        extract_features(images, {"max_num_features": 5})
    with pytest.raises(ValueError, match="max_num_features"):
        extract_features(images, FeatureOptions(max_num_features=-1))
    assert len(extract_features([], OPTIONS)) == 0
    assert os.path.exists(images[0])


def test_ctrl_c_keeps_the_features_already_cached(images, tmp_path, monkeypatch):
    """Interrupted on the second image (as by Ctrl-C), the first image's features stay cached and usable."""
    work = tmp_path / "work"
    real = ex.detect_features
    calls = []

    def interrupt_second(image, options):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(image, options)

    monkeypatch.setattr(ex, "detect_features", interrupt_second)
    with pytest.raises(KeyboardInterrupt):
        extract_features(images, OPTIONS, workspace=work)
    monkeypatch.setattr(ex, "detect_features", real)
    again = extract_features(images, OPTIONS, workspace=work)
    assert [im.from_cache for im in again.images] == [True, False]
    assert not list((work / "features").glob("*.tmp")) and not list((work / "features").glob(".*.tmp"))
    np.testing.assert_array_equal(again[0].keypoints.xy, real(read_image(images[0]), OPTIONS).xy)
