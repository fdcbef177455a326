"""Feature extraction over an image set: SIFT per image in a process pool, with a per-image cache in a workspace.

Each image is decoded by ``raybundle.io.images.read_image``, described by ``detect_features`` and stored by
``raybundle.features.cache.FeatureCache``; its size and EXIF focal-length prior (``exif_focal_length_px``) are kept
beside the keypoints. An image that cannot be read is reported by name and skipped; the others go on.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field

import cv2

from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.features._parallel import check_num_workers, process_pool, worker_memory_mb
from raybundle.features.cache import CachedFeatures, FeatureCache, Fingerprint
from raybundle.features.detect import FeatureOptions, detect_features
from raybundle.io.images import exif_focal_length_px, read_image
from raybundle.scene.keypoints import Keypoints

__all__ = ["FeatureSet", "ImageFeatures", "extract_features"]

log = logging.getLogger(__name__)

# With at least this many images per worker, extraction runs in worker processes instead of threads.
_IMAGES_PER_PROCESS = 25

# Errors that mean "this image cannot be used", as opposed to a bug: the file is missing, unreadable or not an
# image, or OpenCV rejects its pixels.
_IMAGE_ERRORS = (InputError, OSError, cv2.error)
# COLMAP's guess when an image has no focal-length prior: 1.2 × the long side (a ~53° horizontal field of view).
DEFAULT_FOCAL_FACTOR = 1.2

ProgressCallback = Callable[[int, int], None]


@dataclass(eq=False)
class ImageFeatures:
    """One image's features: path as given; width, height in pixels; focal_length_prior_px from EXIF or None;
    keypoints; from_cache: True when read from the workspace instead of computed."""

    path: str
    width: int
    height: int
    focal_length_prior_px: float | None
    keypoints: Keypoints
    from_cache: bool = False

    def camera_prior(self, default_focal_factor: float | None = DEFAULT_FOCAL_FACTOR) -> Camera | None:
        """A SIMPLE_PINHOLE camera: the EXIF focal length, or ``default_focal_factor`` × the long side when there is
        none (None: return None instead), with the principal point at the image centre ((w − 1)/2, (h − 1)/2)."""
        f = self.focal_length_prior_px
        if f is None:
            if default_focal_factor is None:
                return None
            f = float(default_focal_factor) * max(self.width, self.height)
        return Camera("SIMPLE_PINHOLE", [f, (self.width - 1) / 2.0, (self.height - 1) / 2.0], self.width, self.height)


@dataclass(eq=False)
class FeatureSet:
    """The features of an image set.

    images: the images that were read, in the order given (failed ones left out), so image index i of the later
    stages is ``images[i]``. failed: path -> message for the images that could not be read. options: the
    ``FeatureOptions`` used.
    """

    images: list[ImageFeatures]
    failed: dict[str, str] = field(default_factory=dict)
    options: FeatureOptions = field(default_factory=FeatureOptions)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> ImageFeatures:
        return self.images[i]

    @property
    def paths(self) -> list[str]:
        return [im.path for im in self.images]

    @property
    def num_keypoints(self) -> list[int]:
        """Keypoints per image (I,)."""
        return [len(im.keypoints) for im in self.images]

    @property
    def num_from_cache(self) -> int:
        return sum(im.from_cache for im in self.images)

    def cameras(self, default_focal_factor: float | None = None) -> list[Camera | None]:
        """Per image ``ImageFeatures.camera_prior``: by default a camera only where EXIF gives a focal length."""
        return [im.camera_prior(default_focal_factor) for im in self.images]


def extract_features(
    image_paths: Sequence[str | os.PathLike],
    options: FeatureOptions | None = None,
    workspace: str | os.PathLike | None = None,
    num_workers: int = 1,
    progress: ProgressCallback | None = None,
    engine=None,
) -> FeatureSet:
    """SIFT features of every image: image_paths (I,) -> ``FeatureSet``.

    options: ``FeatureOptions`` (default: the defaults). workspace: a folder whose ``features/`` subfolder caches
    each image's features (see ``raybundle.features.cache``); None computes everything and stores nothing.
    num_workers: processes (1: in this process; the pool uses the "spawn" start method, since OpenCV's thread pool
    does not survive a fork). progress: called as ``progress(done, total)`` after each image. engine: a
    ``raybundle.cluster.DaskEngine`` to run the images on instead (num_workers is then unused): the cache is read
    and written here, and the images move to the workers as bytes unless ``engine.shared_workspace``.
    An image that is missing or cannot be decoded is logged, recorded in ``failed`` with its message and skipped.
    Raises ValueError for bad options or num_workers, TypeError for options of the wrong type.
    """
    opts = FeatureOptions() if options is None else options
    if not isinstance(opts, FeatureOptions):
        raise TypeError(f"options must be a FeatureOptions, got {type(opts).__name__}")
    opts.check()
    num_workers = check_num_workers(num_workers)
    paths = [os.fspath(p) for p in image_paths]
    cache = FeatureCache(workspace) if workspace is not None else None
    index = cache.load_index() if cache is not None else {}
    keys = [os.path.abspath(p) for p in paths]
    jobs = [(p, opts, cache.workspace if cache else None, index.get(k)) for p, k in zip(paths, keys, strict=True)]
    outcomes: list[_Outcome | None] = [None] * len(paths)
    fingerprints: dict[str, Fingerprint] = {}

    def collect(i: int, outcome: _Outcome) -> None:
        outcomes[i] = outcome
        if outcome.fingerprint is not None:
            fingerprints[keys[i]] = outcome.fingerprint
        if outcome.error is not None:
            log.warning("skipping %s: %s", paths[i], outcome.error)

    done = 0
    opencv_threads = cv2.getNumThreads()
    try:
        if engine is not None:
            for i, outcome in _extract_on_engine(engine, jobs):
                collect(i, outcome)
                done += 1
                if progress is not None:
                    progress(done, len(paths))
        elif num_workers == 1 or len(paths) <= 1:
            for i, job in enumerate(jobs):
                collect(i, _extract_one(*job))
                done += 1
                if progress is not None:
                    progress(done, len(paths))
        else:
            pool = _pool(min(num_workers, len(paths)), len(paths))
            try:
                futures = {pool.submit(_extract_one, *job): i for i, job in enumerate(jobs)}
                for fut in as_completed(futures):
                    collect(futures[fut], fut.result())
                    done += 1
                    if progress is not None:
                        progress(done, len(paths))
            finally:
                # Queued images are cancelled, so that Ctrl-C does not wait for all of them.
                pool.shutdown(wait=True, cancel_futures=True)
                cv2.setNumThreads(opencv_threads)
    finally:
        # Even after Ctrl-C: the fingerprints gathered so far spare the next run from hashing those images again.
        if cache is not None and fingerprints:
            try:
                cache.save_index(fingerprints)
            except OSError as exc:
                log.warning("%s: cannot write the feature index (%s)", cache.index_path, exc)
    images, failed = [], {}
    for path, outcome in zip(paths, outcomes, strict=True):
        if outcome.error is not None:
            failed[path] = outcome.error
        else:
            images.append(outcome.features)
    return FeatureSet(images, failed, opts)


def _pool(num_workers: int, num_images: int):
    """Processes for long runs; threads for short ones, where a spawned worker's 2–3 s of start-up (importing
    numpy, OpenCV and numba) would cost more than it saves. OpenCV releases the GIL while it decodes and runs SIFT:
    on 16 images of 640 × 480, two threads took 1.0 s against 2.1 s in one."""
    if num_images >= _IMAGES_PER_PROCESS * num_workers:
        return process_pool(num_workers)
    cv2.setNumThreads(1)  # one OpenCV thread per image thread; restored by the caller
    return ThreadPoolExecutor(max_workers=num_workers)


def _extract_on_engine(engine, jobs: list[tuple]):
    """(index, outcome) of each job as it finishes on a Dask engine. Cache hits are read here; the others run as
    ``_extract_one`` on the workers (shared workspace) or as ``_extract_bytes`` on the image's bytes, and their
    features are stored in the cache here."""
    from concurrent.futures import as_completed

    from raybundle.features._parallel import init_worker

    engine.run_on_workers(init_worker)
    futures = {}
    pending = {}  # index -> (cache, cache path, fingerprint, key) of the images whose features are stored here
    for i, (path, options, workspace, known) in enumerate(jobs):
        if engine.shared_workspace:
            futures[engine.submit(_extract_one, path, options, workspace, known)] = i
            continue
        cache = FeatureCache(workspace) if workspace is not None else None
        key = options.cache_key()
        try:
            if not os.path.isfile(path):
                raise MissingInputError(path)
            fingerprint = cache.fingerprint(path, known) if cache is not None else None
            if cache is not None:
                cache_path = cache.path_for(path, fingerprint.sha1, key)
                hit = cache.load(cache_path, fingerprint.sha1, key)
                if hit is not None:
                    yield i, _Outcome(ImageFeatures(path, hit.width, hit.height, hit.focal_length_prior_px,
                                                    hit.keypoints, from_cache=True), fingerprint, None)
                    continue
                pending[i] = (cache, cache_path, fingerprint, key)
            with open(path, "rb") as f:
                data = f.read()
        except (InputError, OSError) as exc:
            yield i, _Outcome(None, None, exc.what if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}")
            continue
        futures[engine.submit(_extract_bytes, os.path.basename(path), data, options)] = i
    try:
        for fut in as_completed(futures):
            i = futures[fut]
            outcome = fut.result()
            if outcome.features is not None:
                outcome.features.path = jobs[i][0]
            if i in pending:
                cache, cache_path, fingerprint, key = pending[i]
                outcome.fingerprint = fingerprint
                if outcome.features is not None:
                    f = outcome.features
                    try:
                        cache.store(cache_path, fingerprint.sha1, key,
                                    CachedFeatures(f.keypoints, f.width, f.height, f.focal_length_prior_px))
                    except OSError as exc:
                        log.warning("%s: cannot write the feature file (%s)", cache_path, exc)
            yield i, outcome
    finally:
        for fut in futures:
            fut.cancel()


def _extract_bytes(name: str, data: bytes, options: FeatureOptions) -> _Outcome:
    """``_extract_one`` on an image given as its file's bytes (on a worker that does not see the client's files):
    written to a temporary file of the same name, so that the decoder and the EXIF reader see the same file."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="raybundle-") as tmp:
        path = os.path.join(tmp, name)
        with open(path, "wb") as f:
            f.write(data)
        return _extract_one(path, options, None, None)


@dataclass
class _Outcome:
    features: ImageFeatures | None
    fingerprint: Fingerprint | None
    error: str | None


# SIFT's first octave needs a few dozen pixels; smaller images (thumbnails, 1 × 1 placeholders) give no features.
MIN_IMAGE_SIDE = 16


def _out_of_memory() -> str:
    limit = worker_memory_mb()
    return ("ran out of memory" + (f" (a worker may use {limit} MB; RAYBUNDLE_WORKER_MEMORY_MB or "
                                   "--max-worker-memory raises it, --max-image-size lowers the need)" if limit else "")
            + "; skipped")


def _extract_one(path: str, options: FeatureOptions, workspace: str | None, known: Fingerprint | None) -> _Outcome:
    """One image: from the cache when its fingerprint and the options match, else decoded, detected and stored."""
    cache = FeatureCache(workspace) if workspace is not None else None
    fingerprint, cache_path = None, None
    key = options.cache_key()
    try:
        if not os.path.isfile(path):
            raise MissingInputError(path)
        if cache is not None:
            fingerprint = cache.fingerprint(path, known)
            cache_path = cache.path_for(path, fingerprint.sha1, key)
            hit = cache.load(cache_path, fingerprint.sha1, key)
            if hit is not None:
                return _Outcome(ImageFeatures(path, hit.width, hit.height, hit.focal_length_prior_px, hit.keypoints,
                                              from_cache=True), fingerprint, None)
        image = read_image(path)
        height, width = image.shape
        if min(height, width) < MIN_IMAGE_SIDE:
            raise InputError(path, f"is {width} × {height} px, below the minimum of {MIN_IMAGE_SIDE} px on a side; "
                                   "skipped")
        keypoints = detect_features(image, options)
        focal = exif_focal_length_px(path, width, height)
    except MemoryError:
        return _Outcome(None, None, _out_of_memory())
    except _IMAGE_ERRORS as exc:
        if isinstance(exc, cv2.error) and "Insufficient memory" in str(exc):
            return _Outcome(None, None, _out_of_memory())
        message = exc.what if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
        return _Outcome(None, None, message)
    if cache is not None:
        try:
            cache.store(cache_path, fingerprint.sha1, key, CachedFeatures(keypoints, width, height, focal))
        except OSError as exc:
            log.warning("%s: cannot write the feature file (%s)", cache_path, exc)
    return _Outcome(ImageFeatures(path, width, height, focal, keypoints), fingerprint, None)
