"""Remove unreliable structure after bundle adjustment: observations that reproject badly or lie behind their
camera, and points whose rays meet at too small an angle (COLMAP's FilterPoints3D and
FilterObservationsWithNegativeDepth)."""

from __future__ import annotations

import math

import numpy as np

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
    obs = rec.observations(pids)
    col = {p: c for c, p in enumerate(pids)}
    cols = np.fromiter((col[p] for p in obs.point_ids.tolist()), dtype=np.int64, count=len(obs))
    views = np.unique(obs.image_ids)
    centers = np.stack([rec.images[i].cam_from_world.inverse().translation for i in views.tolist()])
    X = np.stack([rec.points[p].xyz for p in pids])
    angle = largest_ray_angles(centers[np.searchsorted(views, obs.image_ids)], X, cols)
    for c in np.flatnonzero(angle < math.radians(options.tri_min_angle_deg)).tolist():
        rec.delete_point(pids[c])


def largest_ray_angles(centers: np.ndarray, X: np.ndarray, point_index: np.ndarray) -> np.ndarray:
    """Largest angle in radians between two viewing rays of each point, from its observations only.

    centers (M, 3): the camera centre of each observation; X (N, 3): the points; point_index (M,): the point of
    each observation. Returns (N,), 0 for points seen fewer than twice. The same angle as
    ``geometry.triangulation.triangulation_angle`` (2·atan2(‖a − b‖, ‖a + b‖) of the pair with the smallest
    cosine), but over each point's own pairs of observations: Σ L(L − 1)/2 pairs instead of V²·N (all views ×
    all points), which no longer grows with the size of the model.
    """
    n = X.shape[0]
    order = np.argsort(point_index, kind="stable")
    cols = point_index[order]
    rays = X[cols] - centers[order]
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-300)
    ptr = np.searchsorted(cols, np.arange(n + 1))
    lengths = np.diff(ptr)
    first, second = [], []
    for k in range(1, int(lengths.max(initial=1))):
        pts = np.flatnonzero(lengths > k)
        counts = lengths[pts] - k
        lo = np.repeat(ptr[pts], counts) + np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        first.append(lo)
        second.append(lo + k)
    angle = np.zeros(n)
    if not first:
        return angle
    a, b = np.concatenate(first), np.concatenate(second)
    cos = np.einsum("mk,mk->m", rays[a], rays[b])
    best = np.lexsort((cos, cols[a]))  # by point, then by cosine: each point's first is its widest pair
    head = best[np.r_[True, cols[a][best][1:] != cols[a][best][:-1]]]
    ra, rb = rays[a[head]], rays[b[head]]
    angle[cols[a[head]]] = 2.0 * np.arctan2(np.linalg.norm(ra - rb, axis=1), np.linalg.norm(ra + rb, axis=1))
    return angle
