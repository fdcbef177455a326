"""Global structure from motion (GLOMAP: Pan, Baráth, Pollefeys & Schönberger, "Global Structure-from-Motion
Revisited", ECCV 2024): all cameras at once instead of one after another.

1. Rotation averaging over the verified pairs' relative rotations (``sfm.rotation_averaging``: a maximum
   spanning tree by inlier count, then robust IRLS); pairs that disagree with the result are dropped.
2. Tracks from the remaining pairs' matches; global positioning of the cameras and of the points of a subset of
   tracks (the longest ones of each image) from their rays (``sfm.global_positioning``, on raybundle's LM).
3. Track filtering: observations whose ray misses its point by more than ``max_ray_error_deg`` are dropped.
4. Global bundle adjustment with the incremental mapper's adjuster (``sfm.adjust``) and filter
   (``sfm.filter``), then the other tracks triangulated with the adjusted poses, and further rounds of
   adjustment and filtering.

The result is a ``GlobalMappingSummary``, a ``MappingSummary`` (one model) with the steps' own summaries.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from raybundle._threads import thread_limits
from raybundle._validation import is_real
from raybundle.camera.camera import Camera
from raybundle.camera.projection import unproject
from raybundle.geometry.rigid import Rigid3
from raybundle.scene.reconstruction import UNKNOWN_ERROR, Point3D
from raybundle.scene.tracks import Tracks
from raybundle.sfm.adjust import adjust
from raybundle.sfm.filter import filter_points
from raybundle.sfm.global_positioning import PositioningOptions, PositioningResult, global_positioning
from raybundle.sfm.incremental import MappingSummary
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.rotation_averaging import (
    RotationAveragingOptions,
    RotationAveragingResult,
    average_rotations,
)
from raybundle.sfm.state import MapperImage, MapperState
from raybundle.sfm.tracks import build_tracks
from raybundle.sfm.triangulate import triangulate_tracks

__all__ = ["GlobalMapperOptions", "GlobalMappingSummary", "global_mapping"]

log = logging.getLogger(__name__)

# The incremental triangulator lays out (registered views × tracks) arrays; it runs on chunks of tracks that keep
# those arrays near this many cells, so memory does not grow with the model.
_DENSE_CELLS = 4_000_000


@dataclass(frozen=True)
class GlobalMapperOptions:
    """How ``global_mapping`` runs.

    min_num_inliers: pairs with fewer verified matches take no part (30, GLOMAP's).
    rotation_averaging: ``RotationAveragingOptions``; positioning: ``PositioningOptions``.
    min_track_length: fewest images of a track used in positioning (3, GLOMAP's).
    max_tracks_per_image: positioning uses the tracks that are among the longest this many of some image
        (500); the rest are triangulated after the first adjustment.
    max_ray_error_deg: after positioning, observations whose ray misses its point by more than this are dropped
        (2.0).
    ba_rounds: rounds of global adjustment and filtering after the other tracks are triangulated (2).
    min_num_observations: images left with fewer point observations after filtering are dropped (10).
    initial_positions: where positioning starts: "tree" (default), the centres chained along the spanning tree
        of the pairs with the most matches, one unit along each pair's baseline direction; or "random", as GLOMAP
        starts, which a long chain of images does not unfold from within the iterations.
    mapper: ``MapperOptions`` of the adjustments, filtering and triangulation (loss, ``global_ba_max_iterations``,
        ``max_reproj_error_px``, ``tri_min_angle_deg``, which intrinsics are refined).
    ba_initial_trust_region_radius: where the Levenberg–Marquardt damping of the global adjustments starts (1e8;
        Ceres's 1e4 is the incremental mapper's). The first adjustment starts from positioned cameras whose
        errors are long, smooth bends along the chain of images, which the data constrain weakly: damped from
        1e4 they unfold over many iterations. On synthetic paths: 150 images 17 → 7 iterations, 500 images
        43 → 11, 1,000 images the 50-iteration cap with a median rotation error of 1.40° → 0.37°.
    """

    min_num_inliers: int = 30
    rotation_averaging: RotationAveragingOptions = field(default_factory=RotationAveragingOptions)
    positioning: PositioningOptions = field(default_factory=PositioningOptions)
    min_track_length: int = 3
    max_tracks_per_image: int = 500
    max_ray_error_deg: float = 2.0
    ba_rounds: int = 2
    min_num_observations: int = 10
    initial_positions: str = "tree"
    mapper: MapperOptions = field(default_factory=MapperOptions)
    ba_initial_trust_region_radius: float = 1e8

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for name in ("min_num_inliers", "min_track_length", "max_tracks_per_image", "ba_rounds",
                     "min_num_observations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        if self.min_track_length < 2:
            raise ValueError(f"min_track_length must be at least 2, got {self.min_track_length}")
        if not (isinstance(self.max_ray_error_deg, int | float) and 0 < self.max_ray_error_deg < 180):
            raise ValueError(f"max_ray_error_deg must lie in (0, 180), got {self.max_ray_error_deg!r}")
        r = self.ba_initial_trust_region_radius
        if not (is_real(r) and math.isfinite(r) and r > 0):
            raise ValueError(f"ba_initial_trust_region_radius must be a finite number > 0, got {r!r}")
        if self.initial_positions not in ("tree", "random"):
            raise ValueError(f"initial_positions must be 'tree' or 'random', got {self.initial_positions!r}")
        self.rotation_averaging.check()
        self.positioning.check()
        self.mapper.check()


@dataclass
class GlobalMappingSummary(MappingSummary):
    """A ``MappingSummary`` (one model, ``registration_order`` in image order) with the global steps' results."""

    rotation_averaging: RotationAveragingResult | None = None
    positioning: PositioningResult | None = None


def global_mapping(cameras: Mapping[int, Camera], images: list[MapperImage],
                   matches: Mapping[tuple[int, int], np.ndarray],
                   relative_poses: Mapping[tuple[int, int], tuple[Rigid3, float]],
                   options: GlobalMapperOptions | None = None, fixed_intrinsics: bool = False,
                   progress: Callable[[str], None] | None = None) -> GlobalMappingSummary:
    """Reconstruct cameras and points from verified matches, globally.

    cameras: camera id -> ``Camera`` (starting intrinsics); images: the photographs, each naming its camera;
    matches: {(i, j): (K, 2) int} verified inlier keypoint pairs between images i < j; relative_poses:
    {(i, j): (cam_j_from_cam_i, median triangulation angle in degrees)} of the pairs with a calibrated two-view
    geometry (only the rotation is used); fixed_intrinsics: hold every camera's intrinsics. progress receives one
    line per step. Returns a ``GlobalMappingSummary``; it has no model when no pair qualifies.
    """
    options = options or GlobalMapperOptions()
    options.check()
    say = progress or log.info
    # The per-image work runs kernels on small arrays; ``adjust`` raises the thread count for large adjustments.
    with thread_limits(numba_threads=1):
        return _global_mapping(cameras, images, matches, relative_poses, options, fixed_intrinsics, say)


def _global_mapping(cameras, images, matches, relative_poses, options: GlobalMapperOptions, fixed_intrinsics: bool,
                    say) -> GlobalMappingSummary:
    seconds: dict[str, float] = {}
    n = len(images)
    start = time.perf_counter()
    pairs = sorted(p for p in relative_poses if p in matches and len(matches[p]) >= options.min_num_inliers)
    empty = Tracks(np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64),
                   np.zeros(0, np.int64), 0)
    if not pairs:
        reasons = {i: "no verified pair with a relative pose" for i in range(n)}
        return GlobalMappingSummary([], empty, [], list(range(n)), seconds, reasons)
    edges = np.array(pairs, dtype=np.int64)
    rel = np.stack([relative_poses[p][0].rotation for p in pairs])
    weights = np.array([len(matches[p]) for p in pairs], dtype=np.float64)
    rotation = average_rotations(n, edges, rel, weights, options.rotation_averaging)
    seconds["rotation averaging"] = time.perf_counter() - start
    say(rotation.brief_report())

    start = time.perf_counter()
    kept = {p: matches[p] for p, ok in zip(pairs, rotation.inliers.tolist(), strict=True) if ok}
    tracks = build_tracks([len(im.keypoints) for im in images], kept)
    seconds["tracks"] = time.perf_counter() - start
    say(f"{tracks.num_tracks} tracks from {len(kept)} pairs ({tracks.num_conflicts} conflicting keypoints dropped)")

    start = time.perf_counter()
    selection = _positioning_tracks(tracks, rotation.estimated, options)
    obs_track, obs_image, obs_keypoint = selection
    positioned_images = np.unique(obs_image)
    if positioned_images.size < 2:
        reasons = {i: "no tracks to position it" for i in range(n)}
        return GlobalMappingSummary([], tracks, [], list(range(n)), seconds, reasons, rotation_averaging=rotation)
    image_col = np.full(n, -1, dtype=np.int64)
    image_col[positioned_images] = np.arange(positioned_images.size)
    point_tracks, obs_point = np.unique(obs_track, return_inverse=True)
    directions = _world_rays(cameras, images, rotation.rotations, obs_image, obs_keypoint)
    held = int(image_col[rotation.root]) if image_col[rotation.root] >= 0 else 0
    start_centers = None
    if options.initial_positions == "tree":
        start_centers = _tree_centers(n, list(kept), relative_poses, matches, rotation.rotations,
                                      rotation.root)[positioned_images]
    positioning = global_positioning(positioned_images.size, image_col[obs_image], obs_point, directions,
                                     options.positioning, held_image=held, initial_centers=start_centers)
    seconds["global positioning"] = time.perf_counter() - start
    say(positioning.brief_report())

    start = time.perf_counter()
    state = MapperState(dict(cameras), images, tracks)
    rec = state.rec
    for col, i in enumerate(positioned_images.tolist()):
        R = rotation.rotations[i]
        rec.images[i + 1].cam_from_world = Rigid3(R, -R @ positioning.centers[col])
    good = positioning.errors_deg <= options.max_ray_error_deg
    _add_points(state, point_tracks, obs_point, obs_image, obs_keypoint, positioning.points, good)
    seconds["track filtering"] = time.perf_counter() - start
    say(f"{rec.num_points} points with {rec.num_observations} observations after dropping "
        f"{int(np.count_nonzero(~good))} rays off by more than {options.max_ray_error_deg}°")

    mapper = options.mapper
    _adjust_and_filter(state, mapper, fixed_intrinsics, options, seconds, say)
    start = time.perf_counter()
    created = _triangulate_chunked(state, mapper)
    seconds["triangulation"] = time.perf_counter() - start
    say(f"triangulated {created} more tracks")
    for _ in range(options.ba_rounds):
        _adjust_and_filter(state, mapper, fixed_intrinsics, options, seconds, say)
    rec.update_point_errors()  # (the adjustments leave them to the finished model)
    say(f"model: {rec.num_registered_images} images, {rec.num_points} points, mean reprojection error "
        f"{rec.mean_reprojection_error:.3f} px")
    registered = [i - 1 for i in rec.registered_image_ids()]
    unregistered = [i for i in range(n) if not rec.images[i + 1].registered]
    reasons = _reasons(unregistered, rotation, positioned_images, n)
    return GlobalMappingSummary([rec], tracks, [registered], unregistered, seconds, reasons,
                                rotation_averaging=rotation, positioning=positioning)


def _tree_centers(n: int, pairs: list[tuple[int, int]], relative_poses, matches, rotations: np.ndarray,
                  root: int) -> np.ndarray:
    """Camera centres (n, 3) chained from ``root`` along the spanning tree of the pairs with the most matches,
    each step one unit along the pair's two-view baseline direction (its length is unknown); images the tree does
    not reach stay at the origin. A start for positioning: from random positions, its Levenberg–Marquardt needs
    more iterations the longer the chain of images (a 500-image path had not unfolded after 200)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    centers = np.zeros((n, 3))
    if not pairs:
        return centers
    ij = np.array(pairs, dtype=np.int64)
    # The tree of the most matches: the minimum spanning tree of 1 / matches.
    weight = 1.0 / np.array([len(matches[p]) for p in pairs], dtype=np.float64)
    tree = minimum_spanning_tree(coo_matrix((weight, (ij[:, 0], ij[:, 1])), shape=(n, n)).tocsr())
    tree = tree + tree.T
    order, parent = breadth_first_order(tree, root, directed=False, return_predecessors=True)
    for child in order[1:].tolist():
        up = int(parent[child])
        a, b = (up, child) if up < child else (child, up)
        rel = relative_poses[(a, b)][0]  # cam_b_from_cam_a
        # b's centre in a's frame is −Rᵀ·t; a's centre in b's frame is t.
        if up == a:
            offset = rotations[a].T @ (-rel.rotation.T @ rel.translation)
        else:
            offset = rotations[b].T @ rel.translation
        length = np.linalg.norm(offset)
        centers[child] = centers[up] + (offset / length if length > 0 else offset)
    return centers


def _positioning_tracks(tracks: Tracks, estimated: np.ndarray, options: GlobalMapperOptions):
    """The members (track, image, keypoint) of the tracks that positioning uses: at least ``min_track_length``
    images with a rotation, and among the ``max_tracks_per_image`` longest tracks of one of their images."""
    lengths = tracks.lengths
    member_track = np.repeat(np.arange(tracks.num_tracks), lengths)
    member_image, member_kp = tracks.images, tracks.keypoints
    inside = estimated[member_image]
    usable = np.bincount(member_track[inside], minlength=tracks.num_tracks)
    eligible = usable >= options.min_track_length
    sel = inside & eligible[member_track]
    t, im, kp = member_track[sel], member_image[sel], member_kp[sel]
    # Rank every track within each of its images by length (longest first, then by id), vectorised.
    order = np.lexsort((t, -usable[t], im))
    im_sorted = im[order]
    first = np.searchsorted(im_sorted, im_sorted, side="left")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size) - first
    best = np.full(tracks.num_tracks, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(best, t, rank)
    keep = best[t] < options.max_tracks_per_image
    return t[keep], im[keep], kp[keep]


def _world_rays(cameras, images: list[MapperImage], rotations: np.ndarray, obs_image: np.ndarray,
                obs_keypoint: np.ndarray) -> np.ndarray:
    """(M, 3) unit rays R_iᵀ·(x, y, 1) of the observations' keypoints in world coordinates."""
    rays = np.empty((obs_image.size, 3))
    order = np.argsort(obs_image, kind="stable")
    bounds = np.flatnonzero(np.diff(obs_image[order])) + 1
    for rows in np.split(order, bounds):
        if rows.size == 0:
            continue
        i = int(obs_image[rows[0]])
        im = images[i]
        xy = unproject(cameras[im.camera_id], im.keypoints[obs_keypoint[rows]])
        rays[rows] = np.column_stack([xy, np.ones(rows.size)]) @ rotations[i]  # rows of (R_iᵀ·x)ᵀ = xᵀ·R_i
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _add_points(state: MapperState, point_tracks, obs_point, obs_image, obs_keypoint, xyz, good) -> None:
    """Add each positioned track's point with its good observations (two at least). In bulk, as
    ``sfm.bundle_problem`` does (``Point3D._trusted``, point3d_ids set per image): the keypoints are fresh, and
    ``Reconstruction.add_point`` checks each one again at ~0.1 ms a point."""
    rec = state.rec
    order = np.argsort(obs_point[good], kind="stable")
    p, im, kp = obs_point[good][order], obs_image[good][order], obs_keypoint[good][order]
    bounds = np.r_[0, np.flatnonzero(np.diff(p)) + 1, p.size]
    pid_of = np.full(point_tracks.size, -1, dtype=np.int64)
    for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        if hi - lo < 2:
            continue
        q = int(p[lo])
        pid = rec._next_point_id
        rec.points[pid] = Point3D._trusted(xyz[q].copy(), state.color(int(im[lo]), int(kp[lo])).copy(),
                                           UNKNOWN_ERROR, im[lo:hi] + 1, kp[lo:hi].copy())
        rec._next_point_id = pid + 1
        track = int(point_tracks[q])
        state.track_point[track] = pid
        state.point_tracks[pid] = [track]
        pid_of[q] = pid
    kept = np.flatnonzero(pid_of[p] >= 0)
    kept = kept[np.argsort(im[kept], kind="stable")]
    for rows in np.split(kept, np.flatnonzero(np.diff(im[kept])) + 1):
        if rows.size:
            rec.images[int(im[rows[0]]) + 1].point3d_ids[kp[rows]] = pid_of[p[rows]]


def _chunks(items: np.ndarray, num_views: int) -> list[np.ndarray]:
    size = max(1, _DENSE_CELLS // max(num_views, 1))
    return [items[k:k + size] for k in range(0, len(items), size)]


def _triangulate_chunked(state: MapperState, options: MapperOptions) -> int:
    """Triangulate every track without a point, in batches of tracks ordered by their first image: a batch is then
    seen by the views near one part of the model, and ``triangulate_tracks`` spans only those, so the cost grows
    with the tracks, not with tracks × images. The batch size bounds the dense arrays even when a batch is seen by
    every view."""
    pending = np.flatnonzero(state.track_point < 0)
    pending = pending[np.argsort(state.tracks.images[state.tracks.starts[pending]], kind="stable")]
    views = len(state.registered())
    return sum(triangulate_tracks(state, chunk, options, retry=True) for chunk in _chunks(pending, views))


def _adjust_and_filter(state: MapperState, mapper: MapperOptions, fixed_intrinsics: bool,
                       options: GlobalMapperOptions, seconds: dict, say: Callable[[str], None]) -> None:
    start = time.perf_counter()
    summary = adjust(state, mapper, None, refine_intrinsics=not fixed_intrinsics,
                     max_iterations=mapper.global_ba_max_iterations,
                     initial_trust_region_radius=options.ba_initial_trust_region_radius)
    seconds["global BA"] = seconds.get("global BA", 0.0) + time.perf_counter() - start
    if summary is not None:
        say(f"global adjustment: {summary.num_iterations} iterations, cost {summary.initial_cost:.6g} -> "
            f"{summary.final_cost:.6g} ({summary.termination.value}) in {time.perf_counter() - start:.1f} s")
    start = time.perf_counter()
    filter_points(state, mapper)
    rec = state.rec
    for iid in rec.registered_image_ids():
        if rec.images[iid].num_points3d < options.min_num_observations:
            rec.deregister_image(iid)
    state.forget_deleted_points()
    seconds["filtering"] = seconds.get("filtering", 0.0) + time.perf_counter() - start


def _reasons(unregistered: list[int], rotation: RotationAveragingResult, positioned: np.ndarray,
             n: int) -> dict[int, str]:
    positioned_set = set(positioned.tolist())
    reasons = {}
    for i in unregistered:
        if not rotation.estimated[i]:
            reasons[i] = "not in the largest connected component of the view graph (pairs with a relative pose)"
        elif i not in positioned_set:
            reasons[i] = "no track long enough to position it"
        else:
            reasons[i] = "too few point observations left after filtering"
    return reasons

