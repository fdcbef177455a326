"""Tests for raybundle.features.cache: the per-image feature cache (keys, fast check, atomic and corrupt files)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from raybundle.features import cache as ws
from raybundle.features.cache import CachedFeatures, FeatureCache, Fingerprint, file_sha1
from raybundle.features.detect import FeatureOptions
from raybundle.scene.keypoints import Keypoints


def _features(n: int = 5, seed: int = 0) -> CachedFeatures:
    rng = np.random.default_rng(seed)
    d = rng.random((n, 128)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    kp = Keypoints(rng.random((n, 2)) * 100, rng.random(n) + 1, rng.random(n), d)
    return CachedFeatures(kp, 640, 480, 512.5)


def test_store_load_round_trip(tmp_path):
    cache = FeatureCache(tmp_path / "ws")
    assert os.path.isdir(tmp_path / "ws" / "features")
    key = FeatureOptions().cache_key()
    path = cache.path_for("/some/where/img_01.jpg", "ab" * 20, key)
    assert os.path.basename(path).startswith("img_01-") and path.endswith(".npz")
    assert os.path.dirname(path) == cache.folder
    feats = _features()
    cache.store(path, "ab" * 20, key, feats)
    back = cache.load(path, "ab" * 20, key)
    assert back is not None
    for name in ("xy", "scale", "orientation", "descriptors"):
        np.testing.assert_array_equal(getattr(back.keypoints, name), getattr(feats.keypoints, name))
    assert back.keypoints.descriptors.dtype == np.float32
    assert (back.width, back.height, back.focal_length_prior_px) == (640, 480, 512.5)
    no_prior = CachedFeatures(feats.keypoints, 10, 20, None)
    cache.store(path, "ab" * 20, key, no_prior)
    assert cache.load(path, "ab" * 20, key).focal_length_prior_px is None
    assert [n for n in os.listdir(cache.folder) if n.endswith(".tmp")] == []


def test_keys_name_different_files(tmp_path):
    cache = FeatureCache(tmp_path)
    a = cache.path_for("x.png", "1" * 40, "k1")
    assert a == cache.path_for("other/x.png", "1" * 40, "k1")  # the key is the content, not the folder
    assert a != cache.path_for("x.png", "2" * 40, "k1")
    assert a != cache.path_for("x.png", "1" * 40, "k2")


def test_mismatched_or_corrupt_file_is_ignored(tmp_path, caplog):
    cache = FeatureCache(tmp_path)
    path = cache.path_for("x.png", "1" * 40, "k")
    assert cache.load(path, "1" * 40, "k") is None  # missing
    cache.store(path, "1" * 40, "k", _features())
    assert cache.load(path, "2" * 40, "k") is None  # another image's content under this name
    assert cache.load(path, "1" * 40, "other") is None
    with open(path, "r+b") as f:  # truncate: what a crash without atomic writes could leave
        f.truncate(os.path.getsize(path) // 2)
    assert cache.load(path, "1" * 40, "k") is None
    with open(path, "wb") as f:
        f.write(b"garbage")
    assert cache.load(path, "1" * 40, "k") is None
    assert "corrupt" in caplog.text


def test_interrupted_store_leaves_no_file(tmp_path, monkeypatch):
    cache = FeatureCache(tmp_path)
    path = cache.path_for("x.png", "1" * 40, "k")

    def interrupted(f, **arrays):
        f.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(ws.np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        cache.store(path, "1" * 40, "k", _features())
    assert os.listdir(cache.folder) == []


def test_fingerprint_fast_check(tmp_path, monkeypatch):
    image = tmp_path / "a.bin"
    image.write_bytes(b"hello")
    fp = FeatureCache.fingerprint(image)
    assert fp.sha1 == file_sha1(image) == "aaf4c61ddcc5e8a2dabede0f3b482cd9aea9434d"
    assert fp.size == 5
    calls = []
    monkeypatch.setattr(ws, "file_sha1", lambda p: calls.append(p) or "x" * 40)
    assert FeatureCache.fingerprint(image, fp) is fp  # size and mtime unchanged: no hashing
    assert calls == []
    image.write_bytes(b"hello!")
    assert FeatureCache.fingerprint(image, fp).sha1 == "x" * 40
    assert len(calls) == 1
    with pytest.raises(OSError):
        FeatureCache.fingerprint(tmp_path / "missing")


def test_index_round_trip_and_merge(tmp_path, caplog):
    cache = FeatureCache(tmp_path)
    assert cache.load_index() == {}
    cache.save_index({"/a.png": Fingerprint(1, 2, "s" * 40)})
    cache.save_index({"/b.png": Fingerprint(3, 4, "t" * 40)})
    assert cache.load_index() == {"/a.png": Fingerprint(1, 2, "s" * 40), "/b.png": Fingerprint(3, 4, "t" * 40)}
    with open(cache.index_path, "w") as f:
        f.write("{not json")
    assert cache.load_index() == {}
    assert "unreadable feature index" in caplog.text
