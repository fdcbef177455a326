"""Remove unreliable structure after bundle adjustment: observations that reproject badly or lie behind their
camera, and points whose rays meet at too small an angle (COLMAP's FilterPoints3D and
FilterObservationsWithNegativeDepth)."""

from __future__ import annotations

import math

import numpy as np

from raybundle.geometry.triangulation import triangulation_angle
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState


def filter_points(state: MapperState, options: MapperOptions, point_ids=None) -> int:
    """Filter the given points (default: all); returns the number of observations removed (deleted points count
    with all their observations)."""
    rec = state.rec
    pids = list(rec.points) if point_ids is None else [p for p in point_ids if p in rec.points]
    if not pids:
        return 0
    before = rec.num_observations
    obs = rec.observations(pids)
    err = rec.reprojection_errors(pids)
    depth = np.empty(len(obs))
    for iid in np.unique(obs.image_ids).tolist():
        rows = np.flatnonzero(obs.image_ids == iid)
        X = np.stack([rec.points[p].xyz for p in obs.point_ids[rows].tolist()])
        depth[rows] = rec.images[iid].cam_from_world.apply(X)[:, 2]
    bad = (err > options.max_reproj_error_px) | (depth <= 0.0) | ~np.isfinite(err)
    for iid, k in zip(obs.image_ids[bad].tolist(), obs.keypoint_indices[bad].tolist(), strict=True):
        if rec.images[iid].point3d_ids[k] >= 0:  # the point may be gone already
            rec.delete_observation(iid, k)
    survivors = [p for p in pids if p in rec.points]
    _delete_small_angle_points(state, survivors, options)
    state.forget_deleted_points()
    return before - rec.num_observations


def _delete_small_angle_points(state: MapperState, pids: list[int], options: MapperOptions) -> None:
    rec = state.rec
    if not pids:
        return
    views = rec.registered_image_ids()
    row = {iid: r for r, iid in enumerate(views)}
    obs = rec.observations(pids)
    col = {p: c for c, p in enumerate(pids)}
    observed = np.zeros((len(views), len(pids)), dtype=bool)
    observed[[row[i] for i in obs.image_ids.tolist()], [col[p] for p in obs.point_ids.tolist()]] = True
    centers = np.stack([rec.images[i].cam_from_world.inverse().translation for i in views])
    X = np.stack([rec.points[p].xyz for p in pids])
    angle = triangulation_angle(centers, X, observed)
    for c in np.flatnonzero(angle < math.radians(options.tri_min_angle_deg)).tolist():
        rec.delete_point(pids[c])
