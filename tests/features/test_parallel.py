"""Tests for raybundle.features._parallel: the worker processes' memory ceiling, and that an image above it is
skipped by name while the others are extracted."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from raybundle.features import extract as ex
from raybundle.features._parallel import DEFAULT_WORKER_MEMORY_MB, process_pool, worker_memory_mb
from raybundle.features.detect import FeatureOptions

resource = pytest.importorskip("resource", reason="RLIMIT_DATA is POSIX")


@pytest.mark.parametrize(("value", "expected"), [("", DEFAULT_WORKER_MEMORY_MB), ("1500", 1500), ("0", None),
                                                 ("lots", DEFAULT_WORKER_MEMORY_MB)])
def test_the_ceiling_comes_from_the_environment(monkeypatch, value, expected):
    monkeypatch.setenv("RAYBUNDLE_WORKER_MEMORY_MB", value)
    assert worker_memory_mb() == expected


def test_pool_workers_start_with_the_ceiling(monkeypatch):
    from tests.features._limits import data_limit

    monkeypatch.setenv("RAYBUNDLE_WORKER_MEMORY_MB", "1234")
    with process_pool(1) as pool:
        assert pool.submit(data_limit).result() == 1234 << 20
    assert resource.getrlimit(resource.RLIMIT_DATA)[0] != 1234 << 20  # this process is left alone


def test_an_image_above_the_ceiling_is_skipped_and_the_others_extracted(repo_data, tmp_path, monkeypatch):
    # SIFT of a 5000 x 5000 image at full size (doubled for the first octave) needs several GB; 1200 MB lets a
    # worker import its libraries (about 400 MB) and detect in the small images.
    big = tmp_path / "big.png"
    texture = (np.random.default_rng(0).random((250, 250)) * 255).astype(np.uint8)
    assert cv2.imwrite(str(big), np.tile(texture, (20, 20)))
    paths = []
    for name in ("1.png", "2.png"):
        shutil.copy(repo_data / "unityhall" / name, tmp_path / name)
        paths.append(str(tmp_path / name))
    paths.insert(1, str(big))
    monkeypatch.setenv("RAYBUNDLE_WORKER_MEMORY_MB", "1200")
    monkeypatch.setattr(ex, "_IMAGES_PER_PROCESS", 1)  # processes, not threads, for three images
    result = ex.extract_features(paths, FeatureOptions(max_num_features=500, max_image_size=None), num_workers=2)
    assert list(result.failed) == [str(big)]
    assert "ran out of memory" in result.failed[str(big)] and "1200 MB" in result.failed[str(big)]
    assert [im.path for im in result.images] == [paths[0], paths[2]]
    assert all(len(im.keypoints.xy) == 500 for im in result.images)
