"""Local and global bundle adjustment of a model under construction (COLMAP's AdjustLocalBundle /
AdjustGlobalBundle), on raybundle's own solver."""

from __future__ import annotations

from collections import Counter

import numpy as np

from raybundle._threads import caller_numba_threads
from raybundle.camera.models import get_camera_model
from raybundle.optim.bundle import bundle_adjust
from raybundle.optim.config import BundleConfig, Gauge
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import BundleSummary
from raybundle.robust.loss import Loss
from raybundle.sfm.bundle_problem import to_bundle_problem, update_from_bundle_problem
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState

# Adjustments with fewer observations run numba on one thread.
_PARALLEL_MIN_OBSERVATIONS = 50_000


def held_intrinsics(model: str, options: MapperOptions, refine: bool, principal_point: bool = False) -> list[str]:
    """Parameter names of ``model`` that stay constant: all when not ``refine``, else per the options
    (``principal_point``: refine the principal point whatever ``refine_principal_point`` says)."""
    names = list(get_camera_model(model).param_names)
    if not refine:
        return names
    held = []
    for name in names:
        is_focal = name in ("f", "fx", "fy")
        is_principal = name in ("cx", "cy")
        refine_principal = options.refine_principal_point or principal_point
        if (is_focal and not options.refine_focal_length) or (is_principal and not refine_principal) \
                or (not is_focal and not is_principal and not options.refine_extra_params):
            held.append(name)
    return held


# Implausible refinements are remembered (MapperOptions.implausible_retry_ratio) from this many registered images on.
# A small model's intrinsics swing from one adjustment to the next, and its adjustments cost little; holding them
# there froze hotel's focal length at a 4-image model's value.
_HOLD_FROM_IMAGES = 10


def adjust(state: MapperState, options: MapperOptions, variable_images: list[int] | None,
           refine_intrinsics: bool, max_iterations: int,
           principal_point_cameras: frozenset[int] = frozenset(),
           initial_trust_region_radius: float = SolverOptions.initial_trust_region_radius) -> BundleSummary | None:
    """Adjust the poses of ``variable_images`` (input indices; None: every registered image) and the points they
    see; other registered images that see those points enter with constant poses. Intrinsics are refined only
    with ``refine_intrinsics``, the principal point also of the cameras (ids) in ``principal_point_cameras``.
    initial_trust_region_radius: where the damping starts (default ``SolverOptions``'s, Ceres's 1e4).
    Returns the summary (None when there is nothing to adjust)."""
    rec = state.rec
    if variable_images is None:
        point_ids = list(rec.points)
        image_ids = rec.registered_image_ids()
    else:
        point_ids = sorted({int(p) for v in variable_images for p in rec.images[v + 1].point3d_ids if p >= 0})
        image_ids = None
    if not point_ids:
        return None
    problem, index = to_bundle_problem(rec, image_ids, point_ids)
    variable_ids = None if variable_images is None else {v + 1 for v in variable_images}
    constant = set() if variable_ids is None else {r for r, i in enumerate(index.image_ids.tolist())
                                                   if i not in variable_ids}
    intrinsics = {c: held_intrinsics(cam.model, options, refine_intrinsics, int(cid) in principal_point_cameras)
                  for c, (cam, cid) in enumerate(zip(problem.cameras, index.camera_ids.tolist(), strict=True))}
    config = BundleConfig(constant_poses=constant, constant_intrinsics=intrinsics,
                          gauge=Gauge.FIX_FIRST_POSE if not constant else Gauge.FREE)
    # numba's parallel regions cost more than they save on small problems, and far more when another process holds
    # a core (seen: 5 ms per kernel call instead of 50 µs), so small adjustments run on one thread. Large ones get
    # the threads of the mapper's caller back: the mappers run numba on one thread for their other work.
    threads = caller_numba_threads() if problem.num_observations >= _PARALLEL_MIN_OBSERVATIONS else 1
    loss = options.global_loss if variable_images is None and options.global_loss is not None else options.loss
    solver = SolverOptions(loss=Loss.parse(loss), max_num_iterations=max_iterations, num_threads=threads,
                           initial_trust_region_radius=initial_trust_region_radius)
    camera_ids = index.camera_ids.tolist()
    num_registered = len(state.registered())

    def hold_all(c: int) -> None:
        intrinsics[c] = list(get_camera_model(problem.cameras[c].model).param_names)

    if refine_intrinsics:
        # A camera whose refinement went implausible lately is held from the start: that adjustment would run to
        # its iteration cap and then be redone with it held, the same result at twice the cost or more.
        recent = [c for c, cid in enumerate(camera_ids)
                  if num_registered < options.implausible_retry_ratio * state.implausible_at.get(int(cid), 0)]
        for c in recent:
            hold_all(c)
        if recent:
            config = BundleConfig(constant_poses=constant, constant_intrinsics=intrinsics, gauge=config.gauge)
    summary = bundle_adjust(problem, config, solver)  # numba's thread count is ours again afterwards
    bogus = [c for c, cam in enumerate(problem.cameras) if len(intrinsics[c]) < len(cam.params)
             and implausible_camera(cam, options)] if refine_intrinsics else []
    if bogus:
        # Again from the model as it was (not yet updated), with those cameras' intrinsics held.
        problem, index = to_bundle_problem(rec, image_ids, point_ids)
        for c in bogus:
            hold_all(c)
            if num_registered >= _HOLD_FROM_IMAGES:
                state.implausible_at[int(camera_ids[c])] = num_registered
        config = BundleConfig(constant_poses=constant, constant_intrinsics=intrinsics, gauge=config.gauge)
        summary = bundle_adjust(problem, config, solver)
    # The points' mean reprojection errors are computed once, by the mappers on the finished model: after every
    # adjustment they took 2 of lego's 25 s of mapping, and nothing in between reads them.
    update_from_bundle_problem(rec, problem, index, update_errors=False)
    return summary


def implausible_camera(camera, options: MapperOptions) -> bool:
    """Whether ``camera``'s focal length leaves [min_focal_length_ratio, max_focal_length_ratio] × max(width,
    height) or a distortion parameter exceeds max_extra_param in magnitude (COLMAP's Camera::HasBogusParams)."""
    spec = get_camera_model(camera.model)
    size = max(camera.width, camera.height)
    focal = camera.params[spec.focal_indices()]
    if size > 0 and (np.any(focal < options.min_focal_length_ratio * size)
                     or np.any(focal > options.max_focal_length_ratio * size)):
        return True
    extra = [i for i, n in enumerate(spec.param_names) if n not in ("f", "fx", "fy", "cx", "cy")]
    return bool(np.any(np.abs(camera.params[extra]) > options.max_extra_param))


def neighbours(state: MapperState, image: int, count: int) -> list[int]:
    """The ``count`` registered images sharing the most points with ``image`` (input indices)."""
    rec = state.rec
    shared: Counter = Counter()
    for p in rec.images[image + 1].point3d_ids[rec.images[image + 1].point3d_ids >= 0].tolist():
        for i in np.unique(rec.points[p].track_image_ids).tolist():
            if i != image + 1:
                shared[i - 1] += 1
    return [i for i, _ in shared.most_common(count)]
