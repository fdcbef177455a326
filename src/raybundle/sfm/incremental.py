"""Incremental structure from motion (Snavely, Seitz & Szeliski, "Photo Tourism", 2006; Schönberger & Frahm,
"Structure-from-Motion Revisited", CVPR 2016).

Start from the best initial pair, then repeatedly register the next best image by PnP, triangulate the tracks it
completes, adjust it with its neighbours (local BA) and filter; after every growth of the model by
``global_ba_ratio`` adjust everything (global BA), filter and extend the tracks. When no image can be registered
the model is finished; with ``multiple_models`` the images left over seed the next one.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from raybundle._threads import thread_limits
from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.two_view import TwoViewConfiguration
from raybundle.scene.reconstruction import Reconstruction
from raybundle.scene.tracks import Tracks
from raybundle.sfm.adjust import adjust, neighbours
from raybundle.sfm.filter import filter_points
from raybundle.sfm.initialize import choose_initial_pair
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.register import next_images, register_image
from raybundle.sfm.state import MapperImage, MapperState
from raybundle.sfm.tracks import build_tracks
from raybundle.sfm.triangulate import complete_tracks, triangulate_tracks

log = logging.getLogger(__name__)


@dataclass
class MappingSummary:
    """What ``incremental_mapping`` did: the models (largest first), the tracks, per-model registration order,
    images that could not be registered, and seconds per step."""

    models: list[Reconstruction]
    tracks: Tracks
    registration_order: list[list[int]]
    unregistered: list[int]
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def best(self) -> Reconstruction | None:
        return self.models[0] if self.models else None


class _Clock:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, name: str, start: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start


def incremental_mapping(cameras: Mapping[int, Camera], images: list[MapperImage],
                        matches: Mapping[tuple[int, int], np.ndarray],
                        configurations: Mapping[tuple[int, int], TwoViewConfiguration] | None = None,
                        options: MapperOptions | None = None, fixed_intrinsics: bool = False,
                        progress: Callable[[str], None] | None = None,
                        known_poses: Mapping[tuple[int, int], tuple[Rigid3, float]] | None = None,
                        ) -> MappingSummary:
    """Reconstruct cameras and points from verified matches.

    cameras: camera id -> ``Camera`` (the intrinsics' starting values); images: the photographs, each naming its
    camera; matches: {(i, j): (K, 2) int} verified inlier keypoint pairs between images i < j (input indices);
    configurations: the two-view label of each pair (pairs labelled planar, panoramic or degenerate never seed a
    model); fixed_intrinsics: hold every camera's intrinsics (a known calibration). progress receives one line per
    event. Returns a ``MappingSummary``; it has no model when no initial pair qualifies.
    """
    options = options or MapperOptions()
    options.check()
    # The per-image work (triangulation, unprojection, small adjustments) runs kernels on a few thousand points,
    # where numba's parallel start-up dominates; ``adjust`` raises the thread count for large adjustments.
    with thread_limits(numba_threads=1):
        return _mapping(cameras, images, matches, configurations or {}, options, fixed_intrinsics, progress,
                        known_poses or {})


def _mapping(cameras, images, matches, configurations, options: MapperOptions, fixed_intrinsics: bool,
             progress, known_poses) -> MappingSummary:
    say = progress or (lambda line: None)
    clock = _Clock()
    start = time.perf_counter()
    tracks = build_tracks([len(im.keypoints) for im in images], matches)
    clock.add("tracks", start)
    say(f"{tracks.num_tracks} tracks over {len(images)} images ({tracks.num_conflicts} conflicting keypoints "
        "dropped)")
    models, orders, excluded = [], [], set()
    while True:
        start = time.perf_counter()
        pair = choose_initial_pair(cameras, images, matches, configurations, excluded, options, known_poses)
        clock.add("initial pair", start)
        if pair is None:
            break
        state = MapperState(cameras, images, tracks)
        order = _grow(state, pair, options, fixed_intrinsics, clock, say)
        if len(order) >= options.min_model_size:
            models.append(state.rec)
            orders.append(order)
            excluded.update(order)
            say(f"model {len(models)}: {len(order)} images, {state.rec.num_points} points")
        else:
            excluded.update((pair.image1, pair.image2))
        if not options.multiple_models or len(images) - len(excluded) < 2:
            break
    ranked = sorted(range(len(models)), key=lambda k: -models[k].num_registered_images)
    registered = {i for o in orders for i in o}
    return MappingSummary([models[k] for k in ranked], tracks, [orders[k] for k in ranked],
                          [i for i in range(len(images)) if i not in registered], clock.seconds)


def _grow(state: MapperState, pair, options: MapperOptions, fixed_intrinsics: bool, clock: _Clock,
          say: Callable[[str], None]) -> list[int]:
    """Grow one model from ``pair``; returns the input indices of its images in registration order."""
    rec = state.rec
    i, j = pair.image1, pair.image2
    rec.images[i + 1].cam_from_world = Rigid3.identity()
    rec.images[j + 1].cam_from_world = pair.cam2_from_cam1
    start = time.perf_counter()
    shared = np.intersect1d(state.tracks.of_image(i), state.tracks.of_image(j))
    triangulate_tracks(state, shared[shared >= 0], options)
    clock.add("triangulation", start)
    say(f"initial pair {state.images[i].name} + {state.images[j].name}: {pair.num_inliers} inliers, median "
        f"triangulation angle {pair.median_angle_deg:.1f}°, {rec.num_points} points")
    _global(state, options, fixed_intrinsics, clock, refine=False)
    order = [i, j]
    last_global = (2, max(rec.num_points, 1))
    failed: set[int] = set()
    while True:
        candidates = [k for k in range(len(state.images)) if not state.is_registered(k) and k not in failed]
        start = time.perf_counter()
        ranked = next_images(state, candidates)[:options.max_reg_trials]
        new = None
        for k in ranked:
            if register_image(state, k, options):
                new = k
                break
            failed.add(k)  # retried after the next registration changes the model
        clock.add("registration", start)
        if new is None:
            break
        failed.clear()
        order.append(new)
        start = time.perf_counter()
        created = triangulate_tracks(state, np.unique(state.tracks.of_image(new)[state.tracks.of_image(new) >= 0]),
                                     options)
        clock.add("triangulation", start)
        start = time.perf_counter()
        local = [new, *neighbours(state, new, options.local_ba_num_images - 1)]
        adjust(state, options, local, refine_intrinsics=False, max_iterations=options.local_ba_max_iterations)
        clock.add("local BA", start)
        start = time.perf_counter()
        filter_points(state, options, {int(p) for v in local for p in rec.images[v + 1].point3d_ids if p >= 0})
        clock.add("filtering", start)
        say(f"registered {state.images[new].name} ({len(order)} images): {created} new points, "
            f"{rec.num_points} in all")
        n_img, n_pts = len(order), rec.num_points
        if n_img >= options.global_ba_ratio * last_global[0] or n_pts >= options.global_ba_ratio * last_global[1]:
            _global(state, options, fixed_intrinsics, clock, refine=len(order) >= 3)
            last_global = (len(order), max(rec.num_points, 1))
    _global(state, options, fixed_intrinsics, clock, refine=len(order) >= 3)
    return order


def _global(state: MapperState, options: MapperOptions, fixed_intrinsics: bool, clock: _Clock, refine: bool):
    """Global BA, filtering, track completion and retriangulation, then a second adjustment if they changed much."""
    _adjust_all_and_filter(state, options, refine and not fixed_intrinsics, clock)
    start = time.perf_counter()
    pending = np.flatnonzero(state.track_point < 0)
    created = triangulate_tracks(state, pending, options)
    added = complete_tracks(state, options)
    clock.add("triangulation", start)
    if created + added > 0.05 * max(state.rec.num_observations, 1):
        _adjust_all_and_filter(state, options, refine and not fixed_intrinsics, clock)


def _adjust_all_and_filter(state: MapperState, options: MapperOptions, refine_intrinsics: bool, clock: _Clock):
    start = time.perf_counter()
    adjust(state, options, None, refine_intrinsics=refine_intrinsics, max_iterations=options.global_ba_max_iterations)
    clock.add("global BA", start)
    start = time.perf_counter()
    filter_points(state, options)
    clock.add("filtering", start)
