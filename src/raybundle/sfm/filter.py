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
    X = rec.point_positions(pids)
    depth = np.empty(len(obs))
    for iid in np.unique(obs.image_ids).tolist():
        rows = np.flatnonzero(obs.image_ids == iid)
        depth[rows] = rec.images[iid].cam_from_world.apply(X[where[rows]])[:, 2]
    bad = (err > options.max_reproj_error_px) | (depth <= 0.0) | ~np.isfinite(err)
    for iid, k in zip(obs.image_ids[bad].tolist(), obs.keypoint_indices[bad].tolist(), strict=True):
        if rec.images[iid].point3d_ids[k] >= 0:  # the point may be gone already
            rec.delete_observation(iid, k)
    # The angle test on the points still there, from the rows kept: deleting an observation keeps the order of the
    # others, and a point that lost its track is gone with all its rows.
    alive = np.fromiter((p in rec.points for p in pids), dtype=bool, count=len(pids))
    kept = ~bad & alive[where]
    angle = largest_ray_angles(_centers(rec, obs.image_ids[kept]), X, where[kept])
    for c in np.flatnonzero(alive & (angle < math.radians(options.tri_min_angle_deg))).tolist():
        rec.delete_point(pids[c])
    state.forget_deleted_points()
    return before - _num_observations(rec, [p for p in pids if p in rec.points])


def _num_observations(rec, pids: list[int]) -> int:
    points = rec.points
    return sum(len(points[p].track_image_ids) for p in pids)


def _centers(rec, image_ids: np.ndarray) -> np.ndarray:
    """The camera centre (M, 3) of each image of image_ids (M,)."""
    views = np.unique(image_ids)
    centers = np.stack([rec.images[i].cam_from_world.inverse().translation for i in views.tolist()]) if len(views) \
        else np.zeros((0, 3))
    return centers[np.searchsorted(views, image_ids)]
