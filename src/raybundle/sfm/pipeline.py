"""The whole sparse pipeline: photographs (or precomputed matches) in, models out.

Stages: SIFT features (cached in a workspace), pair selection, matching and geometric verification, tracks, and
the incremental mapper. Each stage is timed, and a failure in one image only removes that image.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from raybundle._resources import peak_rss_mb
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.errors import InputError
from raybundle.features.detect import FeatureOptions
from raybundle.sfm.global_mapper import GlobalMapperOptions, global_mapping
from raybundle.sfm.incremental import MappingSummary, incremental_mapping
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperImage
from raybundle.sfm.view_graph import ViewGraphOptions, filter_view_graph

log = logging.getLogger(__name__)

# A worker process costs 2–3 s to start here (it imports numpy, OpenCV and numba afresh): about 100 pair
# verifications (~20 ms each). Verification therefore runs in-process below this many pairs per worker. (Feature
# extraction chooses threads or processes itself.)
_PAIRS_PER_WORKER = 200
# Fewest pairwise focal-length estimates whose median replaces the default prior.
_MIN_FOCAL_ESTIMATES = 3
# A focal-length prior of this many times the long side when EXIF has none (COLMAP's default_focal_length_factor).
DEFAULT_FOCAL_FACTOR = 1.2


def _workers(requested: int, items: int, per_worker: int) -> int:
    return max(1, min(requested, items // per_worker))


def _exhaustive(n: int, overlap: int) -> np.ndarray:
    from raybundle.features.pairs import exhaustive_pairs

    return exhaustive_pairs(n)


def _sequential(n: int, overlap: int) -> np.ndarray:
    from raybundle.features.pairs import sequential_pairs

    return sequential_pairs(n, overlap)


PAIR_SELECTORS: dict[str, Callable[[int, int], np.ndarray]] = {"exhaustive": _exhaustive, "sequential": _sequential}
# Matchers that choose pairs by image similarity (``raybundle.features.retrieval``), from the descriptors.
RETRIEVAL_MATCHERS = ("retrieval", "retrieval+sequential")
MATCHERS = (*PAIR_SELECTORS, *RETRIEVAL_MATCHERS)


def select_pairs(features, options: SfmOptions) -> np.ndarray:
    """The image pairs ``options.matcher`` chooses among the images of a ``FeatureSet``: (P, 2) int64, i < j."""
    if options.matcher not in RETRIEVAL_MATCHERS:
        return PAIR_SELECTORS[options.matcher](len(features), options.sequential_overlap)
    from raybundle.features.retrieval import RetrievalOptions, retrieval_pairs, retrieval_sequential_pairs

    descriptors = [im.keypoints.descriptors for im in features.images]
    ropts = RetrievalOptions(num_neighbors=options.num_neighbors)
    if options.matcher == "retrieval":
        return retrieval_pairs(descriptors, ropts)
    return retrieval_sequential_pairs(descriptors, options.sequential_overlap, ropts)


@dataclass(frozen=True)
class SfmOptions:
    """How ``reconstruct_images`` runs.

    camera_model: model of the cameras to refine (default SIMPLE_RADIAL; a calibration gives PINHOLE unless set).
    matcher: pair selection, one of ``MATCHERS``: "exhaustive" (default), "sequential" (video), "retrieval" (each
        image with its ``num_neighbors`` most similar, by VLAD; ``raybundle.features.retrieval``) or
        "retrieval+sequential" (both: video with loop closures).
    sequential_overlap: for "sequential", each image is matched with its next this many (10).
    num_neighbors: for the retrieval matchers, K (20).
    features: ``FeatureOptions`` of the SIFT extraction (its defaults: 8192 keypoints, COLMAP's thresholds,
        detection at most 3200 px wide).
    max_num_features: when set, replaces ``features.max_num_features`` (None: keep it).
    shared_camera: one camera for all images (True; they must have one size), one per image (False), or None
        (default): shared when all images have the same size and the same EXIF focal length.
    refine_calibration: with a known calibration, refine it in bundle adjustment instead of holding it (False).
    focal_from_pairs: for cameras without an EXIF focal length, start from the median of the focal lengths that
        Sturm's method finds in the verified pairs' fundamental matrices instead of 1.2 × max(w, h) (False: ring
        and turntable sequences are near-critical for it; on templeSparseRing it gives ~160 px for 1520).
    num_workers: processes for feature extraction and verification, threads for matching (1).
    mapper: ``MapperOptions``.
    mapping: the mapper, a key of ``MAPPERS``: "incremental" (default) or "global" (``sfm.global_mapper``,
        which takes the calibrated pairs' relative rotations: none with ``focal_from_pairs``).
    global_mapper: ``GlobalMapperOptions`` of the global mapper.
    view_graph: ``ViewGraphOptions``: which verified pairs the mappers get (``raybundle.sfm.view_graph``: pairs
        whose geometry disagrees with the averaged rotations of the calibrated pairs are dropped).
    """

    camera_model: str | None = None
    matcher: str = "exhaustive"
    sequential_overlap: int = 10
    num_neighbors: int = 20
    features: FeatureOptions = field(default_factory=FeatureOptions)
    max_num_features: int | None = None
    shared_camera: bool | None = None
    refine_calibration: bool = False
    focal_from_pairs: bool = False
    num_workers: int = 1
    mapper: MapperOptions = field(default_factory=MapperOptions)
    mapping: str = "incremental"
    global_mapper: GlobalMapperOptions = field(default_factory=GlobalMapperOptions)
    view_graph: ViewGraphOptions = field(default_factory=ViewGraphOptions)

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        if not isinstance(self.view_graph, ViewGraphOptions):
            raise ValueError(f"view_graph must be a ViewGraphOptions, got {type(self.view_graph).__name__}")
        self.view_graph.check()
        if self.mapping not in MAPPERS:
            raise ValueError(f"mapping must be one of {', '.join(MAPPERS)}, got {self.mapping!r}")
        self.global_mapper.check()
        if self.camera_model is not None:
            get_camera_model(self.camera_model)
        if self.matcher not in MATCHERS:
            raise ValueError(f"matcher must be one of {', '.join(MATCHERS)}, got {self.matcher!r}")
        for name in ("sequential_overlap", "num_neighbors", "max_num_features", "num_workers"):
            value = getattr(self, name)
            if name == "max_num_features" and value is None:
                continue
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.features, FeatureOptions):
            raise ValueError(f"features must be a FeatureOptions, got {type(self.features).__name__}")
        self.feature_options().check()
        self.mapper.check()

    def feature_options(self) -> FeatureOptions:
        """``features`` with ``max_num_features`` applied."""
        if self.max_num_features is None:
            return self.features
        return dataclasses.replace(self.features, max_num_features=self.max_num_features)


# What ``raybundle sfm --preset`` starts from; explicit options override it. fast: half the keypoints, detection at
# most 1600 px wide, shorter adjustments; accurate: twice the keypoints at half the peak threshold, longer
# adjustments. The mapper fields are MapperOptions' iteration caps.
PRESETS: dict[str, dict] = {
    "fast": {"features": {"max_num_features": 4096, "max_image_size": 1600},
             "mapper": {"local_ba_max_iterations": 10, "global_ba_max_iterations": 25}},
    "default": {"features": {}, "mapper": {}},
    "accurate": {"features": {"max_num_features": 16384, "peak_threshold": 0.01},
                 "mapper": {"local_ba_max_iterations": 50, "global_ba_max_iterations": 100}},
}


def preset_options(name: str, **overrides) -> SfmOptions:
    """SfmOptions of a ``PRESETS`` entry, then ``overrides`` (SfmOptions fields). Raises ValueError for an unknown
    preset."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {name!r}")
    preset = PRESETS[name]
    base = SfmOptions()
    options = dataclasses.replace(base, features=dataclasses.replace(base.features, **preset["features"]),
                                  mapper=dataclasses.replace(base.mapper, **preset["mapper"]))
    return dataclasses.replace(options, **overrides)


@dataclass
class SfmResult:
    """What the pipeline produced: the mapping summary (models, best first), the image paths in input order (index
    i is image id i + 1 of every model), images that could not be read, match-graph statistics (with "pairs":
    [i, j, verified inliers] per verified pair, input indices), seconds per stage, the peak resident memory per
    stage (``raybundle._resources.StagePeak.as_dict``), the keypoints of each image (input order) and what pair
    selection did (matcher, pairs selected, pairs read back from the database, the database's path)."""

    mapping: MappingSummary
    image_paths: list[str]
    failed_images: dict[str, str]
    match_statistics: dict
    seconds: dict[str, float]
    peak_rss_mb: dict[str, dict] = field(default_factory=dict)
    num_keypoints: list[int] = field(default_factory=list)
    pairs: dict = field(default_factory=dict)


def _pair_inliers(pairs) -> list[list[int]]:
    """[i, j, inliers] of each verified pair: the report's match-graph heat map."""
    return [[int(i), int(j), int(vp.num_inliers)] for (i, j), vp in pairs.items()]


def camera_from_prior(model: str, focal: float, width: int, height: int) -> Camera:
    """A camera of ``model`` with focal length ``focal``, the principal point at the image centre and no
    distortion."""
    spec = get_camera_model(model)
    values = {"f": focal, "fx": focal, "fy": focal, "cx": (width - 1) / 2.0, "cy": (height - 1) / 2.0}
    return Camera(model, np.array([values.get(n, 0.0) for n in spec.param_names]), width, height)


def camera_from_calibration(K: np.ndarray, model: str, width: int, height: int) -> Camera:
    """A camera of ``model`` from a 3 × 3 K (fx, fy, cx, cy; single-focal models take the mean focal)."""
    spec = get_camera_model(model)
    fx, fy = float(K[0, 0]), float(K[1, 1])
    values = {"f": 0.5 * (fx + fy), "fx": fx, "fy": fy, "cx": float(K[0, 2]), "cy": float(K[1, 2])}
    return Camera(model, np.array([values.get(n, 0.0) for n in spec.param_names]), width, height)


def _cameras(sizes: list[tuple[int, int]], priors: list[float | None], options: SfmOptions,
             calibration: np.ndarray | None, paths: list[str] | None = None) -> tuple[dict[int, Camera], list[int]]:
    """Cameras and each image's camera id. Raises InputError (naming the image) when a shared camera is asked for
    images of different sizes."""
    model = options.camera_model or ("PINHOLE" if calibration is not None else "SIMPLE_RADIAL")
    shared = options.shared_camera
    if shared is None:
        shared = len(set(sizes)) == 1 and len(set(priors)) == 1
    elif shared and len(set(sizes)) > 1 and paths is not None:
        odd = next(k for k, size in enumerate(sizes) if size != sizes[0])
        raise InputError(paths[odd], f"is {sizes[odd][0]} × {sizes[odd][1]}, the first image "
                                     f"{sizes[0][0]} × {sizes[0][1]}: one shared camera needs one image size")
    cameras: dict[int, Camera] = {}
    ids = []
    for (w, h), f in zip(sizes, priors, strict=True):
        if shared and cameras:
            ids.append(1)
            continue
        if calibration is not None:
            cam = camera_from_calibration(calibration, model, w, h)
        else:
            cam = camera_from_prior(model, f if f is not None else DEFAULT_FOCAL_FACTOR * max(w, h), w, h)
        cid = len(cameras) + 1
        cameras[cid] = cam
        ids.append(cid)
    return cameras, ids


def _focal_priors_from_pairs(cameras: dict[int, Camera], camera_ids: list[int], priors: list[float | None],
                             graph, say: Callable[[str], None]) -> None:
    """Replace the default focal of cameras without EXIF by the median Sturm focal of their images' pairs."""
    from raybundle.geometry.autocalibration import focal_length_sturm

    estimates: dict[int, list[float]] = {}
    for (i, j), pair in graph.pairs.items():
        cid = camera_ids[i]
        if cid != camera_ids[j] or priors[i] is not None or pair.geometry is None or pair.geometry.F is None:
            continue
        cam = cameras[cid]
        centre = np.array([(cam.width - 1) / 2.0, (cam.height - 1) / 2.0])
        try:
            estimates.setdefault(cid, []).append(focal_length_sturm(pair.geometry.F, centre, centre).f1)
        except ValueError:  # a critical configuration for this pair
            continue
    for cid, values in estimates.items():
        if len(values) < _MIN_FOCAL_ESTIMATES:
            continue
        cam = cameras[cid]
        f = float(np.median(values))
        cameras[cid] = camera_from_prior(cam.model, f, cam.width, cam.height)
        say(f"camera {cid}: focal prior {f:.1f} px, the median of {len(values)} pairs' fundamental matrices")


def _sample_colors(path: str, xy: np.ndarray) -> np.ndarray | None:
    from raybundle.errors import InputError
    from raybundle.io.images import read_image

    try:
        rgb = read_image(path, grayscale=False)
    except InputError:
        return None
    h, w = rgb.shape[:2]
    ij = np.clip(np.rint(xy).astype(np.int64), 0, [w - 1, h - 1])
    return rgb[ij[:, 1], ij[:, 0]].copy()


def reconstruct_images(image_paths: list[str], options: SfmOptions | None = None, workspace: str | None = None,
                       calibration: np.ndarray | None = None,
                       say: Callable[[str], None] | None = None,
                       progress_factory: Callable[[str, int], Callable[[int, int], None]] | None = None,
                       database: str | None = None, engine=None) -> SfmResult:
    """Run features → matching → verification → incremental mapping on ``image_paths``.

    workspace: folder for the feature cache (None: no cache). calibration: a known K (3, 3) shared by all
    images. say: receives one line per event; progress_factory(label, total) returns a ``progress(done, total)``
    callback for per-image and per-pair work. database: a COLMAP ``database.db`` (created when missing; see
    ``raybundle.sfm.match_store``) that receives the keypoints and each verified pair as it is verified; the
    pairs it already holds are read back instead of matched again (None: no database). engine: a
    ``raybundle.cluster.DaskEngine`` for feature extraction and pair matching (None: the in-process pool; the
    results are the same). Raises ValueError when
    fewer than two images can be read.
    """
    from raybundle._resources import stage_peak
    from raybundle._warmup import load_in_background, set_kernels
    from raybundle.features.extract import extract_features
    from raybundle.features.verify import MatchGraph, MatchImagesOptions, match_images

    options = options or SfmOptions()
    options.check()
    say = say or log.info  # messages go to logging unless the caller takes them
    seconds: dict[str, float] = {}
    peaks: dict[str, dict] = {}
    start = time.perf_counter()
    progress = progress_factory("features", len(image_paths)) if progress_factory else None
    # numba's first cache load (~0.2 s) and the later stages' kernels (~10 ms each) load while SIFT runs, which
    # leaves the interpreter lock free; on 5 images that hides ~0.2 s of a 3 s run. Uncached kernels are left to
    # compile on first use.
    loading = load_in_background(set_kernels("sfm"))
    with stage_peak() as peak:
        features = extract_features(image_paths, options.feature_options(), workspace=workspace,
                                    num_workers=options.num_workers, progress=progress, engine=engine)
    loading.join()
    peaks["features"] = peak.as_dict()
    seconds["features"] = time.perf_counter() - start
    for path, message in features.failed.items():
        log.warning("skipped %s: %s", path, message)
    say(f"features: {len(features)} images, {sum(len(im.keypoints.xy) for im in features.images)} keypoints "
        f"({features.num_from_cache} from the cache) in {seconds['features']:.1f} s")
    if len(features) < 2:
        folder = os.path.dirname(os.fspath(image_paths[0])) if image_paths else "."
        raise InputError(folder, f"only {len(features)} of {len(image_paths)} images are usable (each skipped one "
                                 "is named above); need at least two")
    sizes = [(im.width, im.height) for im in features.images]
    priors = [im.focal_length_prior_px for im in features.images]
    cameras, camera_ids = _cameras(sizes, priors, options, calibration, features.paths)

    start = time.perf_counter()
    with stage_peak() as peak:
        store = None
        if database is not None:
            from raybundle.sfm.match_store import MatchStore

            store = MatchStore.open(database, features, [os.path.basename(p) for p in features.paths], cameras,
                                    camera_ids)
        try:
            pairs = select_pairs(features, options)
            seconds["matching/pair selection"] = time.perf_counter() - start
            stored = store.stored_pairs(pairs) if store is not None else {}
            todo = np.array([p for p in pairs.tolist() if tuple(p) not in stored], np.int64).reshape(-1, 2)
            if stored:
                say(f"database: {len(stored)} of {len(pairs)} pairs read back from {database}")
            graph = match_images(features, todo, MatchImagesOptions(), cameras=[cameras[c] for c in camera_ids],
                                 num_workers=_workers(options.num_workers, len(todo), _PAIRS_PER_WORKER),
                                 progress=progress_factory("matching", len(todo)) if progress_factory else None,
                                 num_threads=options.num_workers, sink=store.write if store is not None else None,
                                 engine=engine)
        finally:
            if store is not None:
                store.close()
        if stored:
            verified = {**graph.pairs, **{p: vp for p, vp in stored.items() if vp.is_verified}}
            rejected = {**graph.rejected, **{p: vp.message for p, vp in stored.items() if not vp.is_verified}}
            graph = MatchGraph(graph.num_images, dict(sorted(verified.items())), dict(sorted(rejected.items())))
    peaks["matching"] = peak.as_dict()
    seconds["matching"] = time.perf_counter() - start
    stats = graph.statistics()
    say(f"matching: {stats.brief_report()} ({seconds['matching']:.1f} s)")
    pair_info = {"matcher": options.matcher, "selected": len(pairs), "from_database": len(stored),
                 "database": database}
    if options.focal_from_pairs and calibration is None:
        _focal_priors_from_pairs(cameras, camera_ids, priors, graph, say)
    images = [MapperImage(os.path.basename(im.path), cid, im.keypoints.xy, _sample_colors(im.path, im.keypoints.xy))
              for im, cid in zip(features.images, camera_ids, strict=True)]
    with stage_peak() as peak:
        result, pair_info["view_graph"] = _map_verified(graph.pairs, cameras, camera_ids, images, options,
                                                        calibration is not None, seconds, say)
    peaks["mapping"] = peak.as_dict()
    return SfmResult(result, features.paths, dict(features.failed),
                     {**stats.to_dict(), "pairs": _pair_inliers(graph.pairs)}, seconds, peak_rss_mb=peaks,
                     num_keypoints=[len(im.keypoints.xy) for im in features.images], pairs=pair_info)


def _calibrated_poses(pairs, options: SfmOptions) -> dict:
    """(pose, median triangulation angle) of the verified calibrated pairs, unless focal priors changed since."""
    if options.focal_from_pairs:
        return {}
    from raybundle.geometry.two_view import TwoViewConfiguration

    return {p: (vp.cam2_from_cam1, vp.geometry.median_triangulation_angle_deg) for p, vp in pairs.items()
            if vp.configuration is TwoViewConfiguration.CALIBRATED and vp.cam2_from_cam1 is not None
            and vp.geometry is not None and np.isfinite(vp.geometry.median_triangulation_angle_deg)}


def _incremental(cameras, images, matches, configs, options: SfmOptions, fixed: bool, say, known_poses):
    return incremental_mapping(cameras, images, matches, configs, options.mapper, fixed_intrinsics=fixed,
                               progress=say, known_poses=known_poses)


def _global(cameras, images, matches, configs, options: SfmOptions, fixed: bool, say, known_poses):
    # The global mapper's adjustments follow the incremental mapper's options (presets set their iterations).
    global_options = dataclasses.replace(options.global_mapper, mapper=options.mapper)
    return global_mapping(cameras, images, matches, known_poses or {}, global_options, fixed_intrinsics=fixed,
                          progress=say)


MAPPERS: dict[str, Callable[..., MappingSummary]] = {"incremental": _incremental, "global": _global}


def _map_verified(pairs: dict, cameras, camera_ids: list[int], images: list[MapperImage], options: SfmOptions,
                  calibrated: bool, seconds: dict, say: Callable[[str], None]) -> tuple[MappingSummary, dict]:
    """Map the verified pairs {(i, j): ``VerifiedPair``} after the view-graph filter (``sfm.view_graph``); returns
    the mapping and what the filter did (its counts, and ``used``: whether the kept model came from the filtered
    graph)."""
    from raybundle.features.verify import MatchGraph

    start = time.perf_counter()
    judged = filter_view_graph(pairs, [im.keypoints for im in images], [cameras[c] for c in camera_ids],
                               options.view_graph)
    seconds["matching/view graph"] = time.perf_counter() - start
    info = {**judged.to_dict(), "used": bool(judged.dropped)}
    if judged.dropped:
        say(judged.brief_report())

    def map_pairs(kept: dict) -> MappingSummary:
        return _map(cameras, images, {p: vp.matches for p, vp in kept.items()},
                    {p: vp.configuration for p, vp in kept.items()}, options, calibrated, seconds, say,
                    _calibrated_poses(kept, options))

    start = time.perf_counter()
    result = map_pairs({p: pairs[p] for p in judged.kept})
    if not judged.dropped:
        return result, info
    components = MatchGraph(len(images), dict(pairs)).connected_components()
    reachable = len(components[0]) if components else 0
    got = result.best.num_registered_images if result.best is not None else 0
    if got < reachable:
        # The averaged rotations rest on focal-length priors: a prior far off (a ring shot without EXIF) biases
        # every pair's rotation alike, a loop of them does not close, and the filter drops the pair that closes
        # it. When the model then falls short of the connected images, the unfiltered graph decides.
        say(f"view graph: the model reached {got} of {reachable} connected images without the dropped pairs; "
            "mapping again with every verified pair")
        first_seconds = dict(seconds)
        again = map_pairs(pairs)
        if again.best is not None and again.best.num_registered_images > got:
            result = again
            info["used"] = False
        else:
            seconds.clear()
            seconds.update(first_seconds)
        seconds["mapping"] = time.perf_counter() - start  # the user waited for both mappings
    return result, info


def _map(cameras, images, matches, configs, options: SfmOptions, calibrated: bool, seconds: dict,
         say: Callable[[str], None], known_poses: dict | None = None) -> MappingSummary:
    start = time.perf_counter()
    mapping = MAPPERS[options.mapping](cameras, images, matches, configs, options,
                                       calibrated and not options.refine_calibration, say, known_poses)
    seconds["mapping"] = time.perf_counter() - start
    for step, value in mapping.seconds.items():
        seconds[f"mapping/{step}"] = value
    return mapping


def reconstruct_from_matches(matches_dir: str, image_paths: list[str], options: SfmOptions | None = None,
                             calibration: np.ndarray | None = None,
                             say: Callable[[str], None] | None = None) -> SfmResult:
    """The pipeline on the RBE549 ``matchingI.txt`` files of ``matches_dir`` instead of extracted features.

    image_paths: the images, in id order (image I of the files is image_paths[I − 1]); their sizes set the
    cameras. Keypoints are the distinct (u, v) of each image in the files, with the files' colours. The matches
    are verified like extracted ones.
    """
    from raybundle.features.verify import verify_pairs
    from raybundle.io.images import image_size, read_image
    from raybundle.io.matching_txt import read_matching_folder

    options = options or SfmOptions()
    options.check()
    say = say or log.info  # messages go to logging unless the caller takes them
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    sizes = []
    for path in image_paths:
        size = image_size(path)  # the header; decoded only when Pillow cannot parse it
        if size is None:
            h, w = read_image(path).shape[:2]
            size = (w, h)
        sizes.append(size)
    # With the sizes known, an image id beyond them or a point outside its image is an error naming file and line.
    pair_matches = read_matching_folder(matches_dir, image_sizes=sizes)
    n = len(image_paths)
    points: list[list[np.ndarray]] = [[] for _ in range(n)]
    colors: list[list[np.ndarray]] = [[] for _ in range(n)]
    for (a, b), pm in pair_matches.items():
        if not (1 <= a <= n and 1 <= b <= n):
            raise ValueError(f"{matches_dir}: pair {(a, b)} names an image beyond the {n} given")
        points[a - 1].append(pm.xy1)
        points[b - 1].append(pm.xy2)
        colors[a - 1].append(pm.colors)
        colors[b - 1].append(pm.colors)
    keypoints, keypoint_colors, lookups = [], [], []
    for k in range(n):
        xy = np.concatenate(points[k]) if points[k] else np.zeros((0, 2))
        rgb = np.concatenate(colors[k]) if colors[k] else np.zeros((0, 3), np.uint8)
        uniq, first, inverse = np.unique(xy, axis=0, return_index=True, return_inverse=True)
        keypoints.append(uniq)
        keypoint_colors.append(rgb[first])
        lookups.append(inverse.reshape(-1))
    offsets = [0] * n
    raw: dict[tuple[int, int], np.ndarray] = {}
    for (a, b), pm in pair_matches.items():
        i, j = a - 1, b - 1
        ki = lookups[i][offsets[i]:offsets[i] + len(pm)]
        kj = lookups[j][offsets[j]:offsets[j] + len(pm)]
        offsets[i] += len(pm)
        offsets[j] += len(pm)
        pair, m = ((i, j), np.column_stack([ki, kj])) if i < j else ((j, i), np.column_stack([kj, ki]))
        raw[pair] = np.concatenate([raw[pair], m]) if pair in raw else m
    raw = {p: np.unique(m, axis=0) for p, m in raw.items()}
    cameras, camera_ids = _cameras(sizes, [None] * n, options, calibration, list(image_paths))
    seconds["features"] = time.perf_counter() - start
    memory = {"features": peak_rss_mb()}

    from raybundle.scene.keypoints import Keypoints

    start = time.perf_counter()
    # Verification needs positions only; the files carry no descriptors.
    kps = [Keypoints(xy, np.ones(len(xy)), np.zeros(len(xy)), np.zeros((len(xy), 128), np.float32))
           for xy in keypoints]
    verified = verify_pairs(kps, raw, cameras=[cameras[c] for c in camera_ids],
                            num_workers=_workers(options.num_workers, len(raw), _PAIRS_PER_WORKER))
    good = {p: vp for p, vp in verified.items() if vp.is_verified}
    seconds["matching"] = time.perf_counter() - start
    memory["matching"] = peak_rss_mb()
    say(f"matches: {len(good)} of {len(raw)} pairs verified from {matches_dir}")
    images = [MapperImage(os.path.basename(p), cid, xy, rgb)
              for p, cid, xy, rgb in zip(image_paths, camera_ids, keypoints, keypoint_colors, strict=True)]
    mapping, view_graph = _map_verified(good, cameras, camera_ids, images, options, calibration is not None,
                                        seconds, say)
    stats = {"pairs_tried": len(raw), "pairs_verified": len(good),
             "inliers_per_pair": [int(vp.num_inliers) for vp in good.values()], "pairs": _pair_inliers(good)}
    memory["mapping"] = peak_rss_mb()
    return SfmResult(mapping, list(image_paths), {}, stats, seconds, memory, [len(xy) for xy in keypoints],
                     pairs={"view_graph": view_graph})
