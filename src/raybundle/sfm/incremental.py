"""Incremental structure from motion (Snavely, Seitz & Szeliski, "Photo Tourism", 2006; Schönberger & Frahm,
"Structure-from-Motion Revisited", CVPR 2016).

Start from the best initial pair, then repeatedly register the next best image by PnP, triangulate the tracks it
completes, adjust it with its neighbours (local BA) and filter; after every growth of the model by
``global_ba_ratio`` adjust everything (global BA), filter and extend the tracks. When no image can be registered
the model has stalled: as COLMAP's mapper (its ``reg_next_success`` / ``prev_reg_next_success`` loop) it refines
the whole model and retriangulates, then tries the images left over again, and before giving up tries them once
more with relaxed PnP thresholds. With ``multiple_models`` the images left over then seed the next model, which may
register images of earlier models too; a new model that shares enough points with an earlier one is merged into
it (``raybundle.sfm.merge``) and the merged model grows on, so that one connected match graph gives one model.
Every image left out gets a reason (``MappingSummary.unregistered_reasons``).
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaincinv

from raybundle._threads import thread_limits
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.two_view import TwoViewConfiguration
from raybundle.optim.summary import BundleSummary
from raybundle.scene.reconstruction import Reconstruction
from raybundle.scene.tracks import Tracks
from raybundle.sfm._union_find import UnionFind
from raybundle.sfm.adjust import adjust, neighbours
from raybundle.sfm.filter import filter_points
from raybundle.sfm.initialize import rank_initial_pairs
from raybundle.sfm.merge import align_models, merge_models
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.register import Registration, next_images, register_image
from raybundle.sfm.state import MapperImage, MapperState
from raybundle.sfm.tracks import build_tracks
from raybundle.sfm.triangulate import complete_tracks, merge_coincident_points, triangulate_tracks

log = logging.getLogger(__name__)


@dataclass
class MappingSummary:
    """What ``incremental_mapping`` did: the models (largest first), the tracks, per-model registration order,
    images that could not be registered with the reason for each (input index -> reason in words), seconds
    per step, and each model's global bundle adjustments (``BundleSummary`` list per model, in the order they
    ran)."""

    models: list[Reconstruction]
    tracks: Tracks
    registration_order: list[list[int]]
    unregistered: list[int]
    seconds: dict[str, float] = field(default_factory=dict)
    unregistered_reasons: dict[int, str] = field(default_factory=dict)
    global_adjustments: list[list[BundleSummary]] = field(default_factory=list)

    @property
    def best(self) -> Reconstruction | None:
        return self.models[0] if self.models else None


class _Clock:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, name: str, start: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start


@dataclass
class _Run:
    """What every step of one mapping run shares."""

    options: MapperOptions
    fixed_intrinsics: bool
    clock: _Clock
    say: Callable[[str], None]
    # The most informative failed registration of each image so far (most 2D–3D correspondences).
    attempts: dict[int, Registration] = field(default_factory=dict)

    def failed(self, image: int, attempt: Registration) -> None:
        old = self.attempts.get(image)
        if old is None or (attempt.num_correspondences, attempt.num_inliers) >= (old.num_correspondences,
                                                                                old.num_inliers):
            self.attempts[image] = attempt


@dataclass
class _Model:
    state: MapperState
    order: list[int]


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
    run = _Run(options, fixed_intrinsics, _Clock(), progress or log.info)
    start = time.perf_counter()
    tracks = build_tracks([len(im.keypoints) for im in images], matches)
    run.clock.add("tracks", start)
    run.say(f"{tracks.num_tracks} tracks over {len(images)} images ({tracks.num_conflicts} conflicting keypoints "
            "dropped)")
    models: list[_Model] = []
    excluded: set[int] = set()  # images registered in a model, or seeds that gave none
    too_small: dict[int, str] = {}
    component = _components(len(images), matches)
    pair_cache: dict = {}
    while True:
        start = time.perf_counter()
        pairs = rank_initial_pairs(cameras, images, matches, configurations, excluded, options, known_poses,
                                   count=options.init_num_trials, cache=pair_cache)
        run.clock.add("initial pair", start)
        if not pairs:
            break
        # The images a model from these seeds could reach: the seeds' connected component, less earlier models'.
        reachable = int(np.count_nonzero((component == component[pairs[0].image1])
                                         & ~np.isin(np.arange(len(images)), list(excluded))))
        pair, state, order = _grow_best(pairs, reachable, cameras, images, tracks, run)
        if len(order) < options.min_model_size or state.rec.num_points == 0:
            # A model whose points were all filtered away holds poses that nothing supports: not a result.
            excluded.update((pair.image1, pair.image2))
            why = (f"its model had only {len(order)} images (min_model_size = {options.min_model_size})"
                   if len(order) < options.min_model_size else f"its model of {len(order)} images kept no points")
            for i in order:
                too_small[i] = why
        else:
            model = _merge_into_earlier(_Model(state, order), models, run)
            models.append(model)
            excluded.update(model.order)
            run.say(f"model {len(models)}: {len(model.order)} images, {model.state.rec.num_points} points")
        if not options.multiple_models or len(images) - len(excluded) < 2:
            break
    for model in models:
        _refine_principal_points(model.state, run)
        model.state.rec.update_point_errors()
    models.sort(key=lambda m: -m.state.rec.num_registered_images)
    registered = {i for m in models for i in m.order}
    unregistered = [i for i in range(len(images)) if i not in registered]
    reasons = _reasons(unregistered, len(images), matches, registered, run.attempts, too_small)
    return MappingSummary([m.state.rec for m in models], tracks, [m.order for m in models], unregistered,
                          run.clock.seconds, reasons, [m.state.global_adjustments for m in models])


def _grow_best(pairs, reachable: int, cameras, images, tracks, run: _Run):
    """Grow a model from the best-ranked initial pair; while it reaches fewer than ``init_accept_fraction`` of
    the ``reachable`` images, and the time allows, try the next pairs too (COLMAP tries initial pairs until one
    gives a model), and keep the model that registered most images. Returns (pair, state, order)."""
    options = run.options
    best = None
    spent, first = 0.0, None
    for k, pair in enumerate(pairs):
        if best is not None:
            if len(best[2]) >= options.init_accept_fraction * reachable:
                break
            if spent - first >= options.init_trial_time_factor * first:
                break  # the trials beyond the first have had their time
            if best[1].is_registered(pair.image1) and best[1].is_registered(pair.image2):
                continue  # a start inside the model at hand would grow the same model
            run.say(f"initial pair {k + 1}: the model reached only {len(best[2])} of {reachable} images")
        start = time.perf_counter()
        state = MapperState(cameras, images, tracks)
        order = _initialize(state, pair, run)
        order += _extend(state, run)
        spent += time.perf_counter() - start
        first = spent if first is None else first
        if best is None or (len(order), state.rec.num_points) > (len(best[2]), best[1].rec.num_points):
            best = (pair, state, order)
    return best


def _components(num_images: int, matches) -> np.ndarray:
    """(I,) the connected component of each image in the graph of pairs with matches."""
    sets = UnionFind(num_images)
    for (i, j), m in matches.items():
        if len(m):
            sets.union(i, j)
    return np.array([sets.find(i) for i in range(num_images)], dtype=np.int64)


def _merge_into_earlier(model: _Model, models: list[_Model], run: _Run) -> _Model:
    """Merge ``model`` with every earlier model it aligns with (the larger one is the target; the merged model
    grows on); the merged-away models leave ``models``. Returns the model that holds the result."""
    merged = True
    while merged:
        merged = False
        for other in sorted(models, key=lambda m: -len(m.order)):
            start = time.perf_counter()
            target, source = (other, model) if len(other.order) >= len(model.order) else (model, other)
            alignment = align_models(target.state, source.state, run.options)
            if alignment is None:
                run.clock.add("merging", start)
                continue
            added = merge_models(target.state, source.state, alignment.target_from_source)
            target.order.extend(added)
            run.clock.add("merging", start)
            run.say(f"merged a model of {len(source.order)} images into one of {len(target.order) - len(added)}: "
                    f"{alignment.num_inliers} of {alignment.num_common_points} common points agree, "
                    f"{alignment.num_common_images} common images, {len(added)} images added")
            models.remove(other)
            _global(target.state, run, refine=True)
            target.order.extend(_extend(target.state, run))
            model, merged = target, True
            break
    return model


def _reasons(unregistered: list[int], num_images: int, matches, registered: set[int],
             attempts: dict[int, Registration], too_small: dict[int, str]) -> dict[int, str]:
    """Why each unregistered image is not in a model, in words."""
    component = _components(num_images, matches)
    paired = {i for pair, m in matches.items() if len(m) for i in pair}
    with_model = {int(component[i]) for i in registered}
    reasons = {}
    for i in unregistered:
        if i not in paired:
            reasons[i] = "not connected in the match graph: no verified pair"
        elif registered and int(component[i]) not in with_model:
            reasons[i] = "not connected in the match graph to any model's images"
        elif i in attempts:
            reasons[i] = attempts[i].reason
        elif i in too_small:
            reasons[i] = too_small[i]
        elif not registered:
            reasons[i] = "no initial pair qualified"
        else:
            reasons[i] = "too few 2D–3D correspondences: none of its tracks has a 3D point in a model"
    return reasons


def _initialize(state: MapperState, pair, run: _Run) -> list[int]:
    """Start a model from ``pair``; returns its two images."""
    rec = state.rec
    i, j = pair.image1, pair.image2
    rec.images[i + 1].cam_from_world = Rigid3.identity()
    rec.images[j + 1].cam_from_world = pair.cam2_from_cam1
    start = time.perf_counter()
    shared = np.intersect1d(state.tracks.of_image(i), state.tracks.of_image(j))
    triangulate_tracks(state, shared[shared >= 0], run.options)
    run.clock.add("triangulation", start)
    run.say(f"initial pair {state.images[i].name} + {state.images[j].name}: {pair.num_inliers} inliers, median "
            f"triangulation angle {pair.median_angle_deg:.1f}°, {rec.num_points} points")
    _global(state, run, refine=False)
    return [i, j]


def _extend(state: MapperState, run: _Run) -> list[int]:
    """Register images into the model until it stalls for good; returns their input indices in order.

    On a stall after registrations since the last global refinement, refine and retry everything (COLMAP's retry
    after ``IterativeGlobalRefinement``); on a stall right after one, retry with the relaxed thresholds; a stall
    in relaxed mode ends the model. A relaxed registration returns the mapper to the strict thresholds.
    """
    options, clock, rec = run.options, run.clock, state.rec
    order: list[int] = []
    last_global = (len(state.registered()), max(rec.num_points, 1))
    failed: set[int] = set()
    # changed: registrations since the last global adjustment; refined: the iterative refinement ran since the
    # last registration.
    relaxed, changed, refined = False, False, False
    while True:
        candidates = [k for k in range(len(state.images)) if not state.is_registered(k) and k not in failed]
        start = time.perf_counter()
        ranked = next_images(state, candidates)[:options.max_reg_trials]
        new = None
        for k in ranked:
            attempt = register_image(state, k, options, relaxed=relaxed)
            if attempt.success:
                new = k
                break
            failed.add(k)  # retried after the next registration changes the model
            run.failed(k, attempt)
        clock.add("registration", start)
        if new is None:
            if changed or not refined:
                state.implausible_at.clear()  # the final refinement tries every camera's intrinsics again
                _global(state, run, refine=len(state.registered()) >= 3, rounds=options.final_refinements)
                last_global = (len(state.registered()), max(rec.num_points, 1))
                changed, refined = False, True
            elif not relaxed:
                relaxed = True
            else:
                break
            failed.clear()
            continue
        run.attempts.pop(new, None)
        mode = " (relaxed)" if relaxed else ""
        failed.clear()
        relaxed, changed, refined = False, True, False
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
        n_img, n_pts = len(state.registered()), rec.num_points
        run.say(f"registered {state.images[new].name}{mode} ({n_img} images): {created} new points, {n_pts} in all")
        if n_img >= options.global_ba_ratio * last_global[0] or n_pts >= options.global_ba_ratio * last_global[1]:
            _global(state, run, refine=n_img >= 3)
            last_global = (n_img, max(rec.num_points, 1))
            changed = False
    return order


def _global(state: MapperState, run: _Run, refine: bool, rounds: int = 1):
    """Global BA, filtering, track completion and triangulation of new tracks (with ``retriangulate`` also of the
    tracks that failed before), then a second adjustment if they changed much. Up to ``rounds`` times while the
    observations change by more than ``refinement_change`` (COLMAP's IterativeGlobalRefinement)."""
    retriangulate = run.options.retriangulate
    options, clock = run.options, run.clock
    refine = refine and not run.fixed_intrinsics
    for _ in range(rounds):
        before = state.rec.num_observations
        _adjust_all_and_filter(state, options, refine, clock)
        start = time.perf_counter()
        pending = np.flatnonzero(state.track_point < 0)
        created = triangulate_tracks(state, pending, options, retry=retriangulate)
        added = complete_tracks(state, options)
        if options.merge_points:
            added += merge_coincident_points(state, options)
        clock.add("triangulation", start)
        if created + added > 0.05 * max(state.rec.num_observations, 1):
            _adjust_all_and_filter(state, options, refine, clock)
        if abs(state.rec.num_observations - before) + created + added <= options.refinement_change * before:
            break


def _refine_principal_points(state: MapperState, run: _Run) -> None:
    """A last global adjustment that also refines the principal point of the cameras whose images can determine
    it, kept only where the result is plausible.

    A principal point held at the image centre while the true one lies off it (by 0.5 % of the width in the
    Strecha photographs) tilts every camera of the model by the same small rotation, which no adjustment of the
    poses removes. It can be told from a rotation only by perspective, whose effect grows with the field of view,
    so cameras with a field of view below ``principal_point_min_fov_deg`` or fewer than
    ``principal_point_min_images`` registered images keep theirs. A camera whose principal point moves by more
    than ``principal_point_max_shift`` of its long side has traded it against the other parameters (seen on a
    narrow ring): the adjustment is undone and, if other cameras qualified, run again without that camera. A
    refinement that lowers the squared reprojection error by less than chance would (the
    ``principal_point_confidence`` quantile of χ² with two degrees of freedom per camera, in units of the residual
    variance) is undone as well: there the data do not say that the principal point lies off the centre, and a
    camera ring's common tilt would move it by noise alone.
    """
    options, rec = run.options, state.rec
    if run.fixed_intrinsics or options.refine_principal_point or not options.final_principal_point:
        return
    counts = Counter(rec.images[i].camera_id for i in rec.registered_image_ids())
    cameras = set()
    for cid, count in counts.items():
        cam = rec.cameras[cid]
        spec = get_camera_model(cam.model)
        if "cx" not in spec.param_names or not spec.focal_indices() or count < options.principal_point_min_images:
            continue
        focal = float(np.mean(cam.params[spec.focal_indices()]))
        fov = 2.0 * math.degrees(math.atan(0.5 * max(cam.width, cam.height) / focal)) if focal > 0 else 0.0
        if fov >= options.principal_point_min_fov_deg:
            cameras.add(cid)
    while cameras:
        start = time.perf_counter()
        saved = _Snapshot(rec)
        sse_held = float(np.sum(rec.reprojection_errors() ** 2))
        summary = adjust(state, options, None, refine_intrinsics=True,
                         max_iterations=options.global_ba_max_iterations, principal_point_cameras=frozenset(cameras))
        if summary is not None:
            state.global_adjustments.append(summary)
        run.clock.add("global BA", start)
        moved = {}
        for cid in cameras:
            spec = get_camera_model(rec.cameras[cid].model)
            at = [spec.param_names.index("cx"), spec.param_names.index("cy")]
            cam = rec.cameras[cid]
            moved[cid] = float(np.linalg.norm(cam.params[at] - saved.cameras[cid][at])) / max(cam.width, cam.height, 1)
        implausible = {cid for cid, share in moved.items() if share > options.principal_point_max_shift}
        if implausible:
            saved.restore(rec)
            for cid in implausible:
                run.say(f"camera {cid}: principal point kept; refined, it moved by {moved[cid]:.1%} of the long "
                        "side")
            cameras -= implausible
            continue
        # The likelihood-ratio test of "the principal points lie where they were": the fall of the squared error
        # against χ² with two degrees of freedom per camera, in units of the residual variance.
        err = rec.reprojection_errors()
        sse = float(np.sum(err**2))
        dof = max(2 * err.size - 6 * len(counts) - 3 * rec.num_points, 1)
        ratio = (sse_held - sse) / max(sse / dof, 1e-300)
        # The χ² quantile with k degrees of freedom is 2·P⁻¹(k/2, p); scipy.special gives it without the second
        # that importing scipy.stats costs every run at start-up.
        if ratio < 2.0 * gammaincinv(len(cameras), options.principal_point_confidence):
            saved.restore(rec)
            run.say(f"principal points kept: refining them lowers the squared error by only {ratio:.1f} σ²")
            return
        for cid, share in moved.items():
            run.say(f"camera {cid}: principal point refined, moved by {share:.2%} of the long side (squared error "
                    f"down by {ratio:.0f} σ²)")
        start = time.perf_counter()
        filter_points(state, options)
        run.clock.add("filtering", start)
        return


class _Snapshot:
    """The cameras, poses and point positions of a model, to undo an adjustment (which changes nothing else)."""

    def __init__(self, rec: Reconstruction) -> None:
        self.cameras = {c: cam.params.copy() for c, cam in rec.cameras.items()}
        self.poses = {i: rec.images[i].cam_from_world for i in rec.registered_image_ids()}
        self.points = {p: pt.xyz.copy() for p, pt in rec.points.items()}

    def restore(self, rec: Reconstruction) -> None:
        for c, params in self.cameras.items():
            cam = rec.cameras[c]
            rec.cameras[c] = Camera(cam.model, params, cam.width, cam.height)
        for i, pose in self.poses.items():
            rec.images[i].cam_from_world = pose
        for p, xyz in self.points.items():
            rec.points[p].xyz = xyz


def _adjust_all_and_filter(state: MapperState, options: MapperOptions, refine_intrinsics: bool, clock: _Clock):
    start = time.perf_counter()
    summary = adjust(state, options, None, refine_intrinsics=refine_intrinsics,
                     max_iterations=options.global_ba_max_iterations)
    if summary is not None:
        state.global_adjustments.append(summary)
    clock.add("global BA", start)
    start = time.perf_counter()
    filter_points(state, options)
    clock.add("filtering", start)
