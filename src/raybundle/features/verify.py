"""Geometric verification of matched image pairs, and the match graph that the incremental mapper starts from.

Each pair's putative matches are fitted by ``raybundle.geometry.two_view.estimate_two_view_geometry`` (COLMAP-style
model selection among E, F and H; Schönberger & Frahm, "Structure-from-Motion Revisited", CVPR 2016, §4.1); the
inliers of the chosen model are the verified matches. ``match_images`` runs matching and verification over a list
of pairs, as COLMAP's exhaustive / sequential matchers do, and returns a ``MatchGraph``: images are nodes, pairs
with a non-degenerate configuration are edges.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from threadpoolctl import threadpool_limits

from raybundle._validation import as_array, check_indices
from raybundle.camera.camera import Camera
from raybundle.features._parallel import check_num_workers, process_pool
from raybundle.features.extract import FeatureSet
from raybundle.features.match import MatchOptions, PreparedDescriptors, descriptor_basis, match_prepared
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.two_view import (
    TwoViewConfiguration,
    TwoViewGeometry,
    TwoViewOptions,
    estimate_two_view_geometry,
)
from raybundle.scene.keypoints import Keypoints

__all__ = [
    "MatchGraph",
    "MatchGraphStatistics",
    "MatchImagesOptions",
    "VerifiedPair",
    "match_images",
    "verify_pairs",
]

log = logging.getLogger(__name__)

Pair = tuple[int, int]
ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True)
class MatchImagesOptions:
    """How ``match_images`` matches and verifies.

    match: ``MatchOptions`` for the descriptors. two_view: ``TwoViewOptions`` for the verification (its
    ``min_inliers``, default 15, is the fewest inliers of a verified pair). min_num_matches: pairs with fewer
    putative matches are not verified (DEGENERATE). Default 15 (COLMAP's ``min_num_matches``).
    """

    match: MatchOptions = field(default_factory=MatchOptions)
    two_view: TwoViewOptions = field(default_factory=TwoViewOptions)
    min_num_matches: int = 15

    def check(self) -> None:
        """Raise ValueError for a value out of range or of the wrong kind (in this or the nested options)."""
        if not isinstance(self.match, MatchOptions):
            raise ValueError(f"match must be a MatchOptions, got {type(self.match).__name__}")
        if not isinstance(self.two_view, TwoViewOptions):
            raise ValueError(f"two_view must be a TwoViewOptions, got {type(self.two_view).__name__}")
        self.match.check()
        self.two_view.check()
        m = self.min_num_matches
        if not (isinstance(m, int | np.integer) and not isinstance(m, bool) and m >= 0):
            raise ValueError(f"min_num_matches must be an integer >= 0, got {m!r}")


@dataclass(eq=False)
class VerifiedPair:
    """The verification of one image pair (image1, image2).

    matches (K, 2) int64: the inlier matches, rows (keypoint index in image1, keypoint index in image2); empty when
    DEGENERATE. configuration: the ``TwoViewConfiguration``. num_matches: the putative matches before
    verification. cam2_from_cam1: the relative pose (‖t‖ = 1) for CALIBRATED pairs (and PLANAR ones with cameras;
    a rotation with t = 0 for PANORAMIC), else None. geometry: the full ``TwoViewGeometry`` (F, E, H, message),
    or None when the pair had too few matches to try.
    """

    image1: int
    image2: int
    matches: np.ndarray
    configuration: TwoViewConfiguration
    num_matches: int
    cam2_from_cam1: Rigid3 | None
    geometry: TwoViewGeometry | None
    message: str = ""

    @property
    def num_inliers(self) -> int:
        return len(self.matches)

    @property
    def is_verified(self) -> bool:
        return self.configuration is not TwoViewConfiguration.DEGENERATE and self.num_inliers > 0


def verify_pairs(
    features: FeatureSet | Sequence[Keypoints],
    matches: Mapping[Pair, np.ndarray],
    cameras: Sequence[Camera | None] | None = None,
    options: TwoViewOptions | None = None,
    num_workers: int = 1,
    progress: ProgressCallback | None = None,
) -> dict[Pair, VerifiedPair]:
    """Fit the two-view geometry of each matched pair: matches {(i, j): (K, 2) keypoint index pairs} ->
    {(i, j): ``VerifiedPair``} for every pair given (DEGENERATE ones included).

    features: a ``FeatureSet`` or one ``Keypoints`` per image. cameras: per image a ``Camera`` or None; a pair whose
    two cameras are known is also fitted by E (and can be CALIBRATED, with a pose), else by F and H only. options:
    ``TwoViewOptions``. num_workers: processes (1: here). progress: ``progress(done, total)`` after each pair.
    Raises ValueError for out-of-range images or keypoints, a wrong number of cameras or bad options.
    """
    keypoints = _keypoints_of(features)
    opts = TwoViewOptions() if options is None else options
    if not isinstance(opts, TwoViewOptions):
        raise TypeError(f"options must be a TwoViewOptions, got {type(opts).__name__}")
    opts.check()
    cams = _cameras_of(cameras, len(keypoints))
    num_workers = check_num_workers(num_workers)
    jobs = {}
    for pair, m in matches.items():
        i, j = _check_pair(pair, len(keypoints))
        m = as_array(f"matches[{pair}]", m, (None, 2), dtype=np.int64)
        check_indices(f"matches[{pair}][:, 0]", m[:, 0], len(keypoints[i]))
        check_indices(f"matches[{pair}][:, 1]", m[:, 1], len(keypoints[j]))
        jobs[(i, j)] = (i, j, m, keypoints[i].xy[m[:, 0]], keypoints[j].xy[m[:, 1]], cams[i], cams[j], opts)
    results: dict[Pair, VerifiedPair] = {}
    with _Runner(num_workers, len(jobs), progress) as run:
        for pair, job in jobs.items():
            run.submit(pair, job)
        results.update(run.results())
    return {pair: results[pair] for pair in jobs}


def match_images(
    features: FeatureSet | Sequence[Keypoints],
    pairs,
    options: MatchImagesOptions | None = None,
    cameras: Sequence[Camera | None] | None = None,
    num_workers: int = 1,
    progress: ProgressCallback | None = None,
    num_threads: int = 1,
    sink: Callable[[VerifiedPair, np.ndarray], None] | None = None,
    engine=None,
) -> MatchGraph:
    """Match and verify every pair: pairs (P, 2) image indices -> ``MatchGraph``.

    Each pair is put in order (i < j) and matched as by ``match_descriptors`` (each image's descriptors prepared
    once, projected on one basis of the whole set): here with BLAS on every core, or with num_threads > 1 that
    many pairs at a time, each with BLAS on one thread. Pairs with at least ``options.min_num_matches`` matches are
    verified by ``estimate_two_view_geometry``, in ``num_workers`` processes while matching goes on (1: here).
    cameras: as for ``verify_pairs``; e.g. ``features.cameras()`` (EXIF priors). progress: ``progress(done,
    total)`` after each verified pair. sink: called here as ``sink(result, putative_matches)`` for every pair as
    soon as its verification is done (rejected pairs too), e.g. to store it. engine: a
    ``raybundle.cluster.DaskEngine`` that runs each pair's matching and verification as one task instead (each
    image's prepared descriptors are scattered to the cluster once; num_workers and num_threads are then unused).
    The result does not depend on num_workers, num_threads or the engine.
    Raises ValueError for bad pairs (out of range, i == j, repeated), cameras, options or num_threads.
    """
    keypoints = _keypoints_of(features)
    opts = MatchImagesOptions() if options is None else options
    if not isinstance(opts, MatchImagesOptions):
        raise TypeError(f"options must be a MatchImagesOptions, got {type(opts).__name__}")
    opts.check()
    n = len(keypoints)
    pairs = as_array("pairs", pairs, (None, 2), dtype=np.int64)
    check_indices("pairs", pairs.ravel(), n)
    if np.any(pairs[:, 0] == pairs[:, 1]):
        raise ValueError(f"pairs[{int(np.flatnonzero(pairs[:, 0] == pairs[:, 1])[0])}] pairs an image with itself")
    ordered = np.sort(pairs, axis=1)
    if len(np.unique(ordered, axis=0)) != len(ordered):
        raise ValueError("pairs holds a pair twice")
    cams = _cameras_of(cameras, n)
    num_workers = check_num_workers(num_workers)
    num_threads = check_num_workers(num_threads, "num_threads")
    used = np.unique(ordered)
    basis = descriptor_basis([keypoints[k].descriptors for k in used], opts.match) if len(ordered) else None
    prepared = {int(k): PreparedDescriptors.of(keypoints[k].descriptors, basis) for k in used}
    if engine is not None:
        return _match_on_engine(engine, keypoints, ordered.tolist(), prepared, cams, opts, progress, sink)
    with _Runner(num_workers, len(ordered), progress, sink) as run:
        for (i, j), m in _matched_pairs(ordered.tolist(), prepared, opts.match, num_threads):
            if len(m) < opts.min_num_matches:
                run.add((i, j), _degenerate(i, j, len(m), f"too few matches ({len(m)} < {opts.min_num_matches})"),
                        m)
                continue
            run.submit((i, j), (i, j, m, keypoints[i].xy[m[:, 0]], keypoints[j].xy[m[:, 1]], cams[i], cams[j],
                                opts.two_view))
        results = run.results()
    verified = {p: r for p, r in results.items() if r.is_verified}
    rejected = {p: r.message for p, r in results.items() if not r.is_verified}
    return MatchGraph(n, dict(sorted(verified.items())), dict(sorted(rejected.items())))


def _match_on_engine(engine, keypoints: list[Keypoints], pairs: list, prepared: dict, cams: list,
                     opts: MatchImagesOptions, progress: ProgressCallback | None, sink) -> MatchGraph:
    """``match_images`` with one task per pair on a Dask engine; the same results as here."""
    from raybundle.features._parallel import init_worker

    engine.run_on_workers(init_worker)
    # Each image's prepared descriptors and positions go to the cluster once; the tasks name them.
    handles = {k: engine.scatter((prep, keypoints[k].xy)) for k, prep in prepared.items()}
    run = _Runner(1, len(pairs), progress, sink, executor=engine)
    with run:
        for i, j in pairs:
            run.submit_task((i, j), _match_and_verify, (handles[i], handles[j], i, j, cams[i], cams[j], opts))
        results = run.results()
    verified = {p: r for p, r in results.items() if r.is_verified}
    rejected = {p: r.message for p, r in results.items() if not r.is_verified}
    return MatchGraph(len(keypoints), dict(sorted(verified.items())), dict(sorted(rejected.items())))


def _match_and_verify(first: tuple, second: tuple, i: int, j: int, camera1: Camera | None, camera2: Camera | None,
                      opts: MatchImagesOptions) -> tuple[VerifiedPair, np.ndarray]:
    """One pair's matching and verification, as ``match_images`` does them: (result, putative matches)."""
    (prep1, xy1), (prep2, xy2) = first, second
    m = match_prepared(prep1, prep2, opts.match)
    if len(m) < opts.min_num_matches:
        return _degenerate(i, j, len(m), f"too few matches ({len(m)} < {opts.min_num_matches})"), m
    return _verify_one(i, j, m, xy1[m[:, 0]], xy2[m[:, 1]], camera1, camera2, opts.two_view), m


def _matched_pairs(pairs: list, prepared: dict, options: MatchOptions, num_threads: int):
    """(pair, matches) in the order of ``pairs``. With several threads, pairs run concurrently with BLAS on one
    thread each: the kernels release the GIL, and whole pairs in parallel scale better than one pair's short
    products split over threads (which on 2 loaded cores took longer than one thread)."""
    if num_threads == 1 or len(pairs) < 2:
        for i, j in pairs:
            yield (i, j), match_prepared(prepared[i], prepared[j], options)
        return
    pool = ThreadPoolExecutor(max_workers=num_threads)
    try:
        with threadpool_limits(1, user_api="blas"):
            futures = [pool.submit(match_prepared, prepared[i], prepared[j], options) for i, j in pairs]
            for pair, fut in zip(pairs, futures, strict=True):
                yield tuple(pair), fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # Ctrl-C does not wait for the queued pairs


@dataclass(eq=False)
class MatchGraphStatistics:
    """Summary of a ``MatchGraph``: counts of pairs and inliers (min / median / max over verified pairs, 0 when
    none), pairs per configuration (by value, e.g. "calibrated"), connected components (sizes, largest first;
    isolated images count as components of one), degree (I,) int: verified pairs per image."""

    num_images: int
    num_pairs_tried: int
    num_pairs_verified: int
    inliers_min: int
    inliers_median: float
    inliers_max: int
    configurations: dict[str, int]
    component_sizes: list[int]
    degree: np.ndarray

    @property
    def num_components(self) -> int:
        return len(self.component_sizes)

    def to_dict(self) -> dict:
        """A JSON-ready dict of the statistics."""
        return {"num_images": self.num_images, "num_pairs_tried": self.num_pairs_tried,
                "num_pairs_verified": self.num_pairs_verified,
                "inliers": {"min": self.inliers_min, "median": self.inliers_median, "max": self.inliers_max},
                "configurations": dict(self.configurations), "num_components": self.num_components,
                "component_sizes": list(self.component_sizes), "degree": self.degree.tolist()}

    def brief_report(self) -> str:
        configs = ", ".join(f"{k} {v}" for k, v in self.configurations.items() if v)
        return (f"{self.num_pairs_verified} of {self.num_pairs_tried} pairs verified ({configs or 'none'}); inliers "
                f"per pair min {self.inliers_min} / median {self.inliers_median:g} / max {self.inliers_max}; "
                f"{self.num_components} connected component(s) of {self.num_images} images, largest "
                f"{self.component_sizes[0] if self.component_sizes else 0}")


@dataclass(eq=False)
class MatchGraph:
    """Images and their verified pairs.

    num_images: nodes 0 … I−1 (the order of the ``FeatureSet``). pairs: {(i, j): ``VerifiedPair``} with i < j, the
    verified pairs only, sorted. rejected: {(i, j): message} for pairs tried but not verified.
    """

    num_images: int
    pairs: dict[Pair, VerifiedPair]
    rejected: dict[Pair, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.pairs)

    def __contains__(self, pair) -> bool:
        i, j = pair
        return (min(i, j), max(i, j)) in self.pairs

    def matches_between(self, i: int, j: int) -> np.ndarray:
        """Inlier matches (K, 2), columns (keypoint in i, keypoint in j), in either order of i and j; (0, 2) when
        the pair is not verified."""
        if (i, j) in self.pairs:
            return self.pairs[(i, j)].matches
        if (j, i) in self.pairs:
            return self.pairs[(j, i)].matches[:, ::-1]
        return np.zeros((0, 2), dtype=np.int64)

    def inlier_matches(self) -> dict[Pair, np.ndarray]:
        """{(i, j): (K, 2) inlier matches} of the verified pairs: the input of ``raybundle.sfm.tracks.build_tracks``."""
        return {pair: p.matches for pair, p in self.pairs.items()}

    def neighbours(self, i: int) -> list[int]:
        """The images verified with image i, sorted."""
        return sorted(b if a == i else a for a, b in self.pairs if i in (a, b))

    def degree(self) -> np.ndarray:
        """Verified pairs per image (I,) int."""
        deg = np.zeros(self.num_images, dtype=np.int64)
        for i, j in self.pairs:
            deg[i] += 1
            deg[j] += 1
        return deg

    def connected_components(self) -> list[np.ndarray]:
        """The image indices of each connected component, sorted, largest component first (ties: lowest image)."""
        if self.num_images == 0:
            return []
        ij = np.array(list(self.pairs), dtype=np.int64).reshape(-1, 2)
        adj = coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(self.num_images, self.num_images))
        _, labels = connected_components(adj, directed=False)
        comps = [np.flatnonzero(labels == c) for c in np.unique(labels)]
        return sorted(comps, key=lambda c: (-len(c), int(c[0])))

    def statistics(self) -> MatchGraphStatistics:
        inliers = np.array([p.num_inliers for p in self.pairs.values()], dtype=np.int64)
        configs = {c.value: 0 for c in TwoViewConfiguration}
        for p in self.pairs.values():
            configs[p.configuration.value] += 1
        configs[TwoViewConfiguration.DEGENERATE.value] = len(self.rejected)
        return MatchGraphStatistics(
            num_images=self.num_images, num_pairs_tried=len(self.pairs) + len(self.rejected),
            num_pairs_verified=len(self.pairs),
            inliers_min=int(inliers.min()) if inliers.size else 0,
            inliers_median=float(np.median(inliers)) if inliers.size else 0.0,
            inliers_max=int(inliers.max()) if inliers.size else 0,
            configurations=configs, component_sizes=[len(c) for c in self.connected_components()],
            degree=self.degree())


# ---------------------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------------------


def _verify_one(i: int, j: int, matches: np.ndarray, x1: np.ndarray, x2: np.ndarray, camera1: Camera | None,
                camera2: Camera | None, options: TwoViewOptions) -> VerifiedPair:
    """One pair: the two-view geometry of its matched keypoint positions x1, x2 (K, 2)."""
    if camera1 is None or camera2 is None:
        camera1 = camera2 = None
    if len(matches) == 0:
        return _degenerate(i, j, 0, "no matches")
    geometry = estimate_two_view_geometry(x1, x2, camera1, camera2, options)
    inliers = matches[geometry.inlier_mask] if geometry.configuration is not TwoViewConfiguration.DEGENERATE \
        else np.zeros((0, 2), dtype=np.int64)
    return VerifiedPair(i, j, inliers, geometry.configuration, len(matches), geometry.cam2_from_cam1, geometry,
                        geometry.message)


def _degenerate(i: int, j: int, num_matches: int, message: str) -> VerifiedPair:
    return VerifiedPair(i, j, np.zeros((0, 2), dtype=np.int64), TwoViewConfiguration.DEGENERATE, num_matches, None,
                        None, message)


class _Runner:
    """Runs ``_verify_one`` jobs here or in a process pool, keeps their results by pair, reports progress."""

    def __init__(self, num_workers: int, total: int, progress: ProgressCallback | None,
                 sink: Callable[[VerifiedPair, np.ndarray], None] | None = None, executor=None) -> None:
        self.total, self.progress, self.done, self.sink = total, progress, 0, sink
        self._results: dict[Pair, VerifiedPair] = {}
        self._futures = {}
        self._finished: deque = deque()
        self._pool = None
        self._owned = executor is None  # a Dask engine given by the caller is not shut down here
        if executor is not None:
            self._pool = executor
        elif num_workers > 1 and total > 1:
            self._pool = process_pool(min(num_workers, total))

    def __enter__(self) -> _Runner:
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None and self._owned:
            self._pool.shutdown(wait=True, cancel_futures=True)
        elif self._pool is not None:
            for fut in self._futures:
                fut.cancel()

    def add(self, pair: Pair, result: VerifiedPair, putative: np.ndarray | None = None) -> None:
        self._results[pair] = result
        if self.sink is not None:
            self.sink(result, result.matches if putative is None else putative)
        self.done += 1
        if self.progress is not None:
            self.progress(self.done, self.total)

    def submit(self, pair: Pair, job: tuple) -> None:
        if self._pool is None:
            self.add(pair, _verify_one(*job), job[2])
            return
        fut = self._pool.submit(_verify_one, *job)
        self._futures[fut] = (pair, job[2])
        # The callback runs in the pool's thread; deque.append is atomic, and results are taken here.
        fut.add_done_callback(self._finished.append)
        self._drain()

    def submit_task(self, pair: Pair, fn: Callable, args: tuple) -> None:
        """Run ``fn(*args)``, which returns (result, putative matches), in the pool."""
        fut = self._pool.submit(fn, *args)
        self._futures[fut] = (pair, None)
        fut.add_done_callback(self._finished.append)
        self._drain()

    def results(self) -> dict[Pair, VerifiedPair]:
        for fut in list(self._futures):
            fut.result()  # wait; raises a worker's exception here
        self._drain()
        return self._results

    def _drain(self) -> None:
        while self._finished:
            fut = self._finished.popleft()
            pair, putative = self._futures.pop(fut)
            result = fut.result()
            if putative is None:  # a submit_task result: (result, putative matches)
                result, putative = result
            self.add(pair, result, putative)


def _keypoints_of(features) -> list[Keypoints]:
    if isinstance(features, FeatureSet):
        return [im.keypoints for im in features.images]
    kps = list(features)
    for k, kp in enumerate(kps):
        if not isinstance(kp, Keypoints):
            raise TypeError(f"features[{k}] must be Keypoints, got {type(kp).__name__}")
    return kps


def _cameras_of(cameras, n: int) -> list[Camera | None]:
    if cameras is None:
        return [None] * n
    cams = list(cameras)
    if len(cams) != n:
        raise ValueError(f"cameras must hold one entry per image ({n}), got {len(cams)}")
    for k, cam in enumerate(cams):
        if cam is not None and not isinstance(cam, Camera):
            raise TypeError(f"cameras[{k}] must be a Camera or None, got {type(cam).__name__}")
    return cams


def _check_pair(pair, n: int) -> Pair:
    try:
        i, j = (int(v) for v in pair)
    except (TypeError, ValueError):
        raise ValueError(f"a pair must be two image indices, got {pair!r}") from None
    if not (0 <= i < n and 0 <= j < n) or i == j:
        raise ValueError(f"pair {pair!r} must be two different images in [0, {n})")
    return i, j
