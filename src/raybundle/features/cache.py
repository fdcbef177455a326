"""The feature cache: a workspace folder of per-image feature files, reused while the image and the detector options
stay the same.

Layout: ``<workspace>/features/<stem>-<key>.npz``, one file per image, where ``key`` digests the SHA-1 of the image
file's bytes and ``FeatureOptions.cache_key()``, so that a changed image or changed options name a different file
(stale files are left alone, not read). ``<workspace>/features/index.json`` remembers each image's (size, mtime,
SHA-1), so that an unchanged image is not read again to hash it (the fast check, as make and rsync do); a changed
size or mtime triggers the hash. Files are written with ``atomic_write``, so an interrupted run leaves only complete
feature files, and a feature file that cannot be read or does not match its key is ignored and recomputed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from dataclasses import dataclass

import numpy as np

from raybundle.io.atomic import atomic_write
from raybundle.scene.keypoints import Keypoints

__all__ = ["CachedFeatures", "FeatureCache", "Fingerprint", "file_sha1"]

log = logging.getLogger(__name__)

# Bump when the layout of the .npz files changes, so that old files are not read as new ones.
CACHE_FORMAT = 1
_HASH_CHUNK = 1 << 20


@dataclass(frozen=True)
class Fingerprint:
    """What identifies an image file's content: its size (bytes), mtime (ns) and the SHA-1 of its bytes (hex)."""

    size: int
    mtime_ns: int
    sha1: str


@dataclass(eq=False)
class CachedFeatures:
    """The stored result of one image: its keypoints, size (pixels) and EXIF focal-length prior (pixels or None)."""

    keypoints: Keypoints
    width: int
    height: int
    focal_length_prior_px: float | None


def file_sha1(path: str | os.PathLike) -> str:
    """The SHA-1 of a file's bytes, hex. Raises OSError when it cannot be read."""
    h = hashlib.sha1()
    with open(path, "rb") as f:
        while chunk := f.read(_HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


class FeatureCache:
    """The feature files of one workspace (see the module docstring). Safe to use from several processes for
    different images; only one process should call ``save_index``."""

    def __init__(self, workspace: str | os.PathLike) -> None:
        self.workspace = os.fspath(workspace)
        self.folder = os.path.join(self.workspace, "features")
        os.makedirs(self.folder, exist_ok=True)
        self.index_path = os.path.join(self.folder, "index.json")

    # -- fingerprints ------------------------------------------------------------------------------------------

    def load_index(self) -> dict[str, Fingerprint]:
        """The remembered fingerprints by absolute image path; empty when the index is missing or unreadable."""
        try:
            with open(self.index_path, encoding="utf-8") as f:
                raw = json.load(f)
            return {path: Fingerprint(int(v[0]), int(v[1]), str(v[2])) for path, v in raw["images"].items()}
        except FileNotFoundError:
            return {}
        except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
            log.warning("%s: ignoring an unreadable feature index (%s)", self.index_path, exc)
            return {}

    def save_index(self, fingerprints: dict[str, Fingerprint]) -> None:
        """Write the fingerprints (merged into those already stored) atomically."""
        merged = {**self.load_index(), **fingerprints}
        data = {"format": CACHE_FORMAT,
                "images": {p: [fp.size, fp.mtime_ns, fp.sha1] for p, fp in sorted(merged.items())}}
        with atomic_write(self.index_path, "w") as f:
            json.dump(data, f, indent=0)

    @staticmethod
    def fingerprint(path: str | os.PathLike, known: Fingerprint | None = None) -> Fingerprint:
        """The file's fingerprint; the SHA-1 is taken from ``known`` when its size and mtime still match.

        Raises OSError when the file cannot be read.
        """
        st = os.stat(path)
        if known is not None and known.size == st.st_size and known.mtime_ns == st.st_mtime_ns:
            return known
        return Fingerprint(int(st.st_size), int(st.st_mtime_ns), file_sha1(path))

    # -- feature files -----------------------------------------------------------------------------------------

    def path_for(self, image_path: str | os.PathLike, image_sha1: str, options_key: str) -> str:
        """The feature file of an image with content ``image_sha1`` under options ``options_key``."""
        stem = os.path.splitext(os.path.basename(os.fspath(image_path)))[0]
        key = hashlib.sha1(f"{CACHE_FORMAT}:{image_sha1}:{options_key}".encode()).hexdigest()[:16]
        return os.path.join(self.folder, f"{stem}-{key}.npz")

    def load(self, cache_path: str, image_sha1: str, options_key: str) -> CachedFeatures | None:
        """The features stored at ``cache_path`` if it exists, reads back whole and matches both keys; else None."""
        if not os.path.isfile(cache_path):
            return None
        try:
            with np.load(cache_path, allow_pickle=False) as data:
                if (int(data["format"]) != CACHE_FORMAT or str(data["image_sha1"]) != image_sha1
                        or str(data["options_key"]) != options_key):
                    log.warning("%s: feature file does not match its image or options; recomputing", cache_path)
                    return None
                keypoints = Keypoints(data["xy"], data["scale"], data["orientation"], data["descriptors"])
                focal = float(data["focal_length_prior_px"])
                return CachedFeatures(keypoints, int(data["width"]), int(data["height"]),
                                      focal if np.isfinite(focal) else None)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            log.warning("%s: ignoring a corrupt feature file (%s); recomputing", cache_path, exc)
            return None

    def store(self, cache_path: str, image_sha1: str, options_key: str, features: CachedFeatures) -> None:
        """Write one image's features atomically to ``cache_path``."""
        kp = features.keypoints
        focal = np.nan if features.focal_length_prior_px is None else features.focal_length_prior_px
        with atomic_write(cache_path, "wb") as f:
            np.savez(f, format=CACHE_FORMAT, image_sha1=image_sha1, options_key=options_key,
                     xy=kp.xy, scale=kp.scale, orientation=kp.orientation, descriptors=kp.descriptors,
                     width=features.width, height=features.height, focal_length_prior_px=focal)
