"""Triangulate tracks into 3D points and extend points to newly registered images (COLMAP's
IncrementalTriangulator, simplified: Schönberger & Frahm, "Structure-from-Motion Revisited", CVPR 2016, §4.5).

A track's observations in registered images are triangulated together (multi-view DLT, then Levenberg–Marquardt;
``raybundle.geometry.triangulation.triangulate_points``). Observations that reproject badly are dropped and the
point re-triangulated from the rest once, so one wrong match in a long track costs an observation, not the point.
A point is kept when it lies in front of its cameras, reprojects within ``max_reproj_error_px`` everywhere and has
a triangulation angle of at least ``tri_min_angle_deg``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import img_from_cam
from raybundle.geometry.triangulation import triangulate_points, triangulation_angle
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState


def _observation_errors(state: MapperState, views: list[int], X: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(V, N) pixel errors of points X (N, 3) against uv (V, N, 2) (NaN where unobserved; inf behind a camera)."""
    err = np.full(uv.shape[:2], np.nan)
    for row, v in enumerate(views):
        seen = np.flatnonzero(np.isfinite(uv[row, :, 0]) & np.all(np.isfinite(X), axis=1))
        if seen.size == 0:
            continue
        im = state.rec.images[v + 1]
        pc = im.cam_from_world.apply(X[seen])
        e = np.linalg.norm(img_from_cam(state.rec.cameras[im.camera_id], pc).uv - uv[row, seen], axis=1)
        err[row, seen] = np.where(pc[:, 2] > 0.0, e, np.inf)
    return err


def triangulate_tracks(state: MapperState, tracks: np.ndarray, options: MapperOptions, retry: bool = False) -> int:
    """Create points for the given tracks (K,) that have none and at least two registered members.

    A track that failed is skipped until it gains a registered member, unless ``retry`` (after a global
    adjustment has moved the poses: COLMAP's retriangulation). Returns the number of points created.
    """
    tracks = np.asarray(tracks, dtype=np.int64)
    tracks = tracks[state.track_point[tracks] < 0]
    views = state.registered()
    if tracks.size == 0 or len(views) < 2:
        return 0
    rows, cols, members = _registered_members(state, tracks, views)
    seen = np.bincount(cols, minlength=tracks.size)
    # A track that failed with the same registered members is not tried again until a new image sees it. The
    # selection comes before the dense (views × tracks) arrays, which only the tracks to try then occupy.
    enough = (seen >= 2) & ((state.tried_with[tracks] != seen) | retry)
    tracks, seen = tracks[enough], seen[enough]
    kept = enough[cols]
    rows, cols, members = rows[kept], (np.cumsum(enough) - 1)[cols[kept]], members[kept]
    if tracks.size == 0:
        return 0
    uv = np.full((len(views), tracks.size, 2), np.nan)
    uv[rows, cols] = state.keypoint_xy[members]
    poses = [state.rec.images[v + 1].cam_from_world for v in views]
    cameras = [state.rec.cameras[state.rec.images[v + 1].camera_id] for v in views]
    max_err = options.max_reproj_error_px
    X = triangulate_points(poses, cameras, uv).points
    for _ in range(2):  # drop the badly reprojecting observations, re-triangulate once from the rest
        err = _observation_errors(state, views, X, uv)
        bad = err > max_err
        redo = np.flatnonzero(np.any(bad, axis=0) & (np.count_nonzero(np.isfinite(err) & ~bad, axis=0) >= 2))
        if redo.size == 0:
            break
        sub = uv[:, redo]  # a copy (fancy indexing): edit it, then write it back
        sub[bad[:, redo]] = np.nan
        uv[:, redo] = sub
        X[redo] = triangulate_points(poses, cameras, sub).points
    err = _observation_errors(state, views, X, uv)
    observed = np.isfinite(uv[:, :, 0])
    good = np.all(~observed | (err <= max_err), axis=0) & np.all(np.isfinite(X), axis=1)
    good &= np.count_nonzero(observed, axis=0) >= 2
    centers = np.stack([state.rec.images[v + 1].cam_from_world.inverse().translation for v in views])
    angle = _max_ray_angle(centers, X, observed)
    good &= angle >= math.radians(options.tri_min_angle_deg)
    state.tried_with[tracks[~good]] = seen[~good]
    # The new points' observations: every registered member that survived the reprojection check.
    keep = good[cols] & observed[rows, cols]
    order = np.argsort(cols[keep], kind="stable")
    kept_cols = cols[keep][order]
    kept_members = members[keep][order]
    kept_images = np.searchsorted(state.tracks.offsets, kept_members, side="right") - 1
    kept_keypoints = kept_members - state.tracks.offsets[kept_images]
    bounds = np.flatnonzero(np.diff(kept_cols)) + 1
    for c, im, kp in zip(np.split(kept_cols, bounds), np.split(kept_images, bounds), np.split(kept_keypoints, bounds),
                         strict=True):
        if c.size:
            state.add_point(int(tracks[c[0]]), X[c[0]], list(zip(im.tolist(), kp.tolist(), strict=True)))
    return int(np.count_nonzero(good))


def _registered_members(state: MapperState, tracks: np.ndarray, views: list[int]):
    """For the members of ``tracks`` (K,) in registered images: their row in ``views``, their column (the track's
    position in ``tracks``) and their global keypoint index (into ``state.keypoint_xy``), vectorised over the
    tracks' compressed member lists."""
    T = state.tracks
    lengths = T.starts[tracks + 1] - T.starts[tracks]
    within = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    member = np.repeat(T.starts[tracks], lengths) + within
    cols = np.repeat(np.arange(tracks.size), lengths)
    images = T.images[member]
    row_of = np.full(len(state.images), -1, dtype=np.int64)
    row_of[views] = np.arange(len(views))
    rows = row_of[images]
    seen = rows >= 0
    return rows[seen], cols[seen], (T.offsets[images] + T.keypoints[member])[seen]


def _max_ray_angle(centers: np.ndarray, X: np.ndarray, observed: np.ndarray) -> np.ndarray:
    finite = np.all(np.isfinite(X), axis=1)
    angle = np.zeros(X.shape[0])
    if np.any(finite):
        angle[finite] = triangulation_angle(centers, X[finite], observed[:, finite])
    return angle


def complete_tracks(state: MapperState, options: MapperOptions) -> int:
    """Add to existing points their track members in registered images that reproject within the threshold.

    Returns the number of observations added.
    """
    added = 0
    for v in state.registered():
        im = state.rec.images[v + 1]
        track_of = state.tracks.of_image(v)
        free = np.flatnonzero((track_of >= 0) & (im.point3d_ids < 0))
        if free.size == 0:
            continue
        pids = state.track_point[track_of[free]]
        has = pids >= 0
        free, pids = free[has], pids[has]
        # A point may already have an observation in this image (from a conflicting keypoint): skip it.
        already = np.isin(pids, im.point3d_ids[im.point3d_ids >= 0])
        free, pids = free[~already], pids[~already]
        if free.size == 0:
            continue
        X = np.stack([state.rec.points[p].xyz for p in pids.tolist()])
        pc = im.cam_from_world.apply(X)
        uv = img_from_cam(state.rec.cameras[im.camera_id], pc).uv
        err = np.linalg.norm(uv - im.keypoints[free], axis=1)
        ok = (pc[:, 2] > 0.0) & (err <= options.max_reproj_error_px)
        taken = set()
        for k, p in zip(free[ok].tolist(), pids[ok].tolist(), strict=True):
            if p in taken:
                continue
            taken.add(p)
            state.rec.add_observation(p, v + 1, k)
            added += 1
    return added


def merge_coincident_points(state: MapperState, options: MapperOptions) -> int:
    """Merge pairs of points that are one scene point: COLMAP's ``MergeAllTracks`` for the tracks that the
    matches did not join (a point matched in images 1–3 and again in images 4–6, with no match between the two
    groups).

    Candidates lie within the distance that ``max_reproj_error_px`` spans at their depth and are seen in
    disjoint images (two points in one image are two keypoints: the orientations of one SIFT blob, or two scene
    points). Closest pairs first, the merged position (track-length weighted mean, as COLMAP's) must reproject
    within ``max_reproj_error_px`` in front of every camera of both tracks; each point merges at most once per
    call. Returns the number of merges.
    """
    rec = state.rec
    if len(rec.points) < 2:
        return 0
    pids = np.fromiter(rec.points, dtype=np.int64, count=len(rec.points))
    X = np.stack([rec.points[p].xyz for p in pids.tolist()])
    first = [rec.points[p].track_image_ids[0] for p in pids.tolist()]
    centers = {i: rec.images[i].projection_center() for i in set(first)}
    focal = {c: _focal(cam) for c, cam in rec.cameras.items()}
    C = np.stack([centers[i] for i in first])
    f = np.array([focal[rec.images[i].camera_id] for i in first])
    radius = np.linalg.norm(X - C, axis=1) * options.max_reproj_error_px / np.maximum(f, 1e-12)
    tree = cKDTree(X)
    pairs = []
    for a, near in enumerate(tree.query_ball_point(X, radius)):
        pairs.extend((a, b) for b in near if b > a)
    if not pairs:
        return 0
    pairs = np.asarray(pairs, dtype=np.int64)
    distance = np.linalg.norm(X[pairs[:, 0]] - X[pairs[:, 1]], axis=1)
    merged, done = 0, set()
    max_sq = options.max_reproj_error_px ** 2
    for a, b in pairs[np.argsort(distance, kind="stable")].tolist():
        pa, pb = int(pids[a]), int(pids[b])
        if pa in done or pb in done:
            continue
        A, B = rec.points[pa], rec.points[pb]
        if np.intersect1d(A.track_image_ids, B.track_image_ids).size:
            continue
        na, nb = A.track_length, B.track_length
        xyz = (na * A.xyz + nb * B.xyz) / (na + nb)
        if not _reprojects(rec, xyz, A, max_sq) or not _reprojects(rec, xyz, B, max_sq):
            continue
        state.merge_points(pa, pb)
        done.update((pa, pb))
        merged += 1
    return merged


def _focal(camera) -> float:
    """The mean focal length of a camera in pixels (1 for a model without one)."""
    at = get_camera_model(camera.model).focal_indices()
    return float(np.mean(camera.params[at])) if at else 1.0


def _reprojects(rec, xyz: np.ndarray, point, max_sq: float) -> bool:
    """True when ``xyz`` projects in front of, and within sqrt(max_sq) pixels in, every image observing point."""
    for i, k in zip(point.track_image_ids.tolist(), point.track_keypoints.tolist(), strict=True):
        im = rec.images[i]
        pc = im.cam_from_world.apply(xyz[None])
        if pc[0, 2] <= 0:
            return False
        uv = img_from_cam(rec.cameras[im.camera_id], pc).uv[0]
        if float(np.sum((uv - im.keypoints[k]) ** 2)) > max_sq:
            return False
    return True
