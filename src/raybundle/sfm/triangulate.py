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
from raybundle.camera.projection import img_from_cam, project_general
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
    # The dense arrays span only the views that see one of these tracks: in a model of a thousand images a batch
    # of tracks is seen by a few dozen, and the cost is their product.
    used = np.unique(rows)
    views = [views[k] for k in used.tolist()]
    rows = np.searchsorted(used, rows)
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
        X = state.rec.point_positions(pids)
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
    points). The merged position (track-length weighted mean, as COLMAP's) must reproject within
    ``max_reproj_error_px`` in front of every camera of both tracks; closest pairs first, each point merges at
    most once per call. Returns the number of merges.
    """
    rec = state.rec
    if len(rec.points) < 2:
        return 0
    pids = np.fromiter(rec.points, dtype=np.int64, count=len(rec.points))
    points = [rec.points[p] for p in pids.tolist()]
    X = rec.point_positions(pids)
    first = np.fromiter((pt.track_image_ids[0] for pt in points), dtype=np.int64, count=len(points))
    views = np.unique(first)
    row = np.searchsorted(views, first)
    centers = np.stack([rec.images[i].projection_center() for i in views.tolist()])
    focal = np.array([_focal(rec.cameras[rec.images[i].camera_id]) for i in views.tolist()])
    radius = np.linalg.norm(X - centers[row], axis=1) * options.max_reproj_error_px / np.maximum(focal[row], 1e-12)
    near = cKDTree(X).query_ball_point(X, radius, return_sorted=False)
    counts = np.fromiter((len(n) for n in near), dtype=np.int64, count=len(near))
    a = np.repeat(np.arange(len(near)), counts)
    b = np.fromiter((j for n in near for j in n), dtype=np.int64, count=int(counts.sum()))
    keep = b > a
    a, b = a[keep], b[keep]
    if a.size == 0:
        return 0
    ok = _merge_is_consistent(rec, pids, points, X, a, b, options.max_reproj_error_px ** 2)
    a, b = a[ok], b[ok]
    order = np.argsort(np.linalg.norm(X[a] - X[b], axis=1), kind="stable")
    merged, done = 0, set()
    for i, j in zip(a[order].tolist(), b[order].tolist(), strict=True):
        if i in done or j in done:
            continue
        state.merge_points(int(pids[i]), int(pids[j]))
        done.update((i, j))
        merged += 1
    return merged


def _merge_is_consistent(rec, pids: np.ndarray, points: list, X: np.ndarray, a: np.ndarray, b: np.ndarray,
                         max_sq: float) -> np.ndarray:
    """(K,) bool for candidate pairs (a, b) of point indices: seen in disjoint images, and their merged position
    in front of and within sqrt(max_sq) pixels of every observation of both."""
    used, inverse = np.unique(np.concatenate([a, b]), return_inverse=True)
    obs = rec.observations(pids[used].tolist())
    lengths = np.fromiter((points[k].track_length for k in used.tolist()), dtype=np.int64, count=used.size)
    starts = np.cumsum(lengths) - lengths
    # The observation rows of each pair, a's then b's, pair by pair.
    ua, ub = inverse[:a.size], inverse[a.size:]
    per_pair = lengths[ua] + lengths[ub]
    pair = np.repeat(np.arange(a.size), per_pair)
    within = np.arange(int(per_pair.sum())) - np.repeat(np.cumsum(per_pair) - per_pair, per_pair)
    from_a = within < lengths[ua][pair]
    rows = np.where(from_a, starts[ua][pair] + within, starts[ub][pair] + within - lengths[ua][pair])
    images = obs.image_ids[rows]
    # Disjoint images: no image twice among a pair's rows.
    key = pair * (int(images.max()) + 1) + images
    _, first_row, count = np.unique(key, return_index=True, return_counts=True)
    shared = np.zeros(a.size, dtype=bool)
    shared[pair[first_row[count > 1]]] = True
    na, nb = lengths[ua].astype(float), lengths[ub].astype(float)
    merged = (na[:, None] * X[a] + nb[:, None] * X[b]) / (na + nb)[:, None]
    image_ids, image_of_row = np.unique(images, return_inverse=True)
    ims = [rec.images[i] for i in image_ids.tolist()]
    R = np.stack([im.cam_from_world.rotation for im in ims])[image_of_row]
    t = np.stack([im.cam_from_world.translation for im in ims])[image_of_row]
    general = {c: get_camera_model(cam.model).expand @ cam.params for c, cam in rec.cameras.items()}
    G = np.stack([general[im.camera_id] for im in ims])[image_of_row]
    pc = np.einsum("mij,mj->mi", R, merged[pair]) + t
    err = np.sum((project_general(G, pc) - obs.xy[rows]) ** 2, axis=1)
    bad = ~((pc[:, 2] > 0) & (err <= max_sq))
    inconsistent = np.zeros(a.size, dtype=bool)
    inconsistent[pair[bad]] = True
    return ~shared & ~inconsistent


def _focal(camera) -> float:
    """The mean focal length of a camera in pixels (1 for a model without one)."""
    at = get_camera_model(camera.model).focal_indices()
    return float(np.mean(camera.params[at])) if at else 1.0
