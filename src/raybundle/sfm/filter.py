"""Remove unreliable structure after bundle adjustment: observations that reproject badly or lie behind their
camera, and points whose rays meet at too small an angle (COLMAP's FilterPoints3D and
FilterObservationsWithNegativeDepth)."""

from __future__ import annotations

import math

import numpy as np

from raybundle.geometry.triangulation import largest_ray_angles
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState


def filter_points(state: MapperState, options: MapperOptions, point_ids=None) -> int:
    """Filter the given points (default: all); returns the number of observations removed (deleted points count
    with all their observations)."""
    rec = state.rec
    pids = list(rec.points) if point_ids is None else [p for p in point_ids if p in rec.points]
    if not pids:
        return 0
    # Filtering changes only these points: counting their observations, not the model's, keeps a local filter
    # local (the mapper filters after every registration).
    before = _num_observations(rec, pids)
    obs = rec.observations(pids)
    err = rec.reprojection_errors(observations=obs)
    pid_arr = np.asarray(pids, dtype=np.int64)
    order = np.argsort(pid_arr, kind="stable")
    where = order[np.searchsorted(pid_arr[order], obs.point_ids)]
    X = np.stack([rec.points[p].xyz for p in pids])
    depth = np.empty(len(obs))
    for iid in np.unique(obs.image_ids).tolist():
        rows = np.flatnonzero(obs.image_ids == iid)
        depth[rows] = rec.images[iid].cam_from_world.apply(X[where[rows]])[:, 2]
    bad = (err > options.max_reproj_error_px) | (depth <= 0.0) | ~np.isfinite(err)
    for iid, k in zip(obs.image_ids[bad].tolist(), obs.keypoint_indices[bad].tolist(), strict=True):
        if rec.images[iid].point3d_ids[k] >= 0:  # the point may be gone already
            rec.delete_observation(iid, k)
    survivors = [p for p in pids if p in rec.points]
    # The survivors' observations are the rows kept: deleting an observation keeps the order of the others, and a
    # point that lost its track is gone with all its rows.
    kept = ~bad & np.isin(obs.point_ids, np.asarray(survivors, dtype=np.int64))
    _delete_small_angle_points(state, survivors, options, obs.point_ids[kept], obs.image_ids[kept])
    state.forget_deleted_points()
    return before - _num_observations(rec, [p for p in survivors if p in rec.points])


def _num_observations(rec, pids: list[int]) -> int:
    points = rec.points
    return sum(points[p].track_image_ids.shape[0] for p in pids)


def _delete_small_angle_points(state: MapperState, pids: list[int], options: MapperOptions, obs_points: np.ndarray,
                               obs_images: np.ndarray) -> None:
    """Delete the points of ``pids`` whose rays meet at less than ``tri_min_angle_deg``; obs_points, obs_images
    (M,): their observations in registered images."""
    rec = state.rec
    if not pids:
        return
    pid_arr = np.asarray(pids, dtype=np.int64)
    order = np.argsort(pid_arr, kind="stable")
    cols = order[np.searchsorted(pid_arr[order], obs_points)]
    views = np.unique(obs_images)
    centers = np.stack([rec.images[i].cam_from_world.inverse().translation for i in views.tolist()])
    X = np.stack([rec.points[p].xyz for p in pids])
    angle = largest_ray_angles(centers[np.searchsorted(views, obs_images)], X, cols)
    for c in np.flatnonzero(angle < math.radians(options.tri_min_angle_deg)).tolist():
        rec.delete_point(pids[c])
