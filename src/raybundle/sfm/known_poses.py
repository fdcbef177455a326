"""Points for a model whose cameras are known and fixed (a calibrated rig, ground truth, another tool's poses), as
COLMAP's ``point_triangulator`` does.

Every pair of images whose viewing directions are within ``max_pair_angle_deg`` is matched (SIFT, ratio test,
mutual), and a match is kept when its Sampson distance to the epipolar geometry of the known poses is within
``max_epipolar_error`` px; no RANSAC is needed since the geometry is given. The kept matches are chained into tracks
(``raybundle.sfm.tracks.build_tracks``), each track is triangulated over all its views
(``raybundle.geometry.triangulation.triangulate_points``), and a point is kept when it lies in front of its views,
its RMS reprojection error is within ``max_reproj_error`` px and its triangulation angle is at least
``min_triangulation_angle_deg``. The poses and intrinsics are not changed.
"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from raybundle.camera.projection import unproject
from raybundle.features.extract import FeatureSet
from raybundle.features.match import match_descriptors
from raybundle.geometry.triangulation import triangulate_points
from raybundle.scene.reconstruction import Reconstruction
from raybundle.sfm.tracks import build_tracks

__all__ = ["KnownPosesOptions", "KnownPosesSummary", "triangulate_known_poses"]

log = logging.getLogger(__name__)


@dataclass
class KnownPosesOptions:
    """max_pair_angle_deg: images whose optical axes differ more are not matched; max_epipolar_error (px);
    max_reproj_error (px, RMS per point); min_triangulation_angle_deg; min_track_length."""

    max_pair_angle_deg: float = 60.0
    max_epipolar_error: float = 2.0
    max_reproj_error: float = 2.0
    min_triangulation_angle_deg: float = 1.5
    min_track_length: int = 2

    def check(self) -> None:
        if not (0 < self.max_pair_angle_deg <= 180 and self.max_epipolar_error > 0 and self.max_reproj_error > 0):
            raise ValueError("max_pair_angle_deg in (0, 180], max_epipolar_error and max_reproj_error positive")
        if self.min_triangulation_angle_deg < 0 or self.min_track_length < 2:
            raise ValueError("min_triangulation_angle_deg >= 0, min_track_length >= 2")


@dataclass
class KnownPosesSummary:
    """reconstruction: the input model with keypoints and points; pairs_matched; matches_kept; tracks;
    points."""

    reconstruction: Reconstruction
    pairs_matched: int
    matches_kept: int
    tracks: int
    points: int


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])


def triangulate_known_poses(rec: Reconstruction, features: FeatureSet, image_ids: list[int],
                            options: KnownPosesOptions | None = None,
                            progress: Callable[[int, int], None] | None = None) -> KnownPosesSummary:
    """Add keypoints and triangulated points to a copy of ``rec``: features[k] are the features of image
    ``image_ids[k]`` (a registered image of ``rec``). progress(done, total) after each matched pair."""
    options = options or KnownPosesOptions()
    options.check()
    rec = copy.deepcopy(rec)
    for pid in list(rec.points):
        rec.delete_point(pid)
    n = len(image_ids)
    imgs = [rec.images[i] for i in image_ids]
    cams = [rec.cameras[im.camera_id] for im in imgs]
    for im, f in zip(imgs, features.images, strict=True):
        im.keypoints = f.keypoints.xy.copy()
        im.point3d_ids = np.full(len(im.keypoints), -1, dtype=np.int64)
    # Normalised (undistorted) coordinates of every keypoint, and a pixel scale for the epipolar threshold.
    norm = [unproject(c, im.keypoints) if len(im.keypoints) else np.zeros((0, 2)) for c, im in zip(cams, imgs,
                                                                                                    strict=True)]
    focal = [float(np.mean(c.params[:2])) if c.model != "SIMPLE_PINHOLE" else float(c.params[0]) for c in cams]
    axes = [im.cam_from_world.rotation[2] for im in imgs]
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)
             if math.degrees(math.acos(np.clip(axes[i] @ axes[j], -1, 1))) <= options.max_pair_angle_deg]
    matches: dict[tuple[int, int], np.ndarray] = {}
    kept = 0
    for k, (i, j) in enumerate(pairs):
        m = match_descriptors(features.images[i].keypoints.descriptors, features.images[j].keypoints.descriptors)
        if len(m):
            # E of the known poses: x_j ~ R x_i + t with (R, t) = cam_j ∘ cam_i⁻¹.
            rel = imgs[j].cam_from_world @ imgs[i].cam_from_world.inverse()
            E = _skew(rel.translation) @ rel.rotation
            a = np.column_stack([norm[i][m[:, 0]], np.ones(len(m))])
            b = np.column_stack([norm[j][m[:, 1]], np.ones(len(m))])
            Ea, Etb = a @ E.T, b @ E
            num = np.sum(b * Ea, axis=1) ** 2
            den = Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2
            sampson_px = np.sqrt(num / np.maximum(den, 1e-300)) * 0.5 * (focal[i] + focal[j])
            m = m[sampson_px <= options.max_epipolar_error]
            if len(m):
                matches[(i, j)] = m
                kept += len(m)
        if progress is not None:
            progress(k + 1, len(pairs))
    tracks = build_tracks([len(im.keypoints) for im in imgs], matches)
    lengths = tracks.lengths
    use = np.flatnonzero(lengths >= options.min_track_length)
    points = 0
    if use.size:
        uv = np.full((n, use.size, 2), np.nan)
        member_kp = np.full((n, use.size), -1, dtype=np.int64)
        for col, t in enumerate(use.tolist()):
            a, b = tracks.starts[t], tracks.starts[t + 1]
            views, kps = tracks.images[a:b], tracks.keypoints[a:b]
            uv[views, col] = np.stack([imgs[v].keypoints[kp] for v, kp in zip(views.tolist(), kps.tolist(),
                                                                               strict=True)])
            member_kp[views, col] = kps
        result = triangulate_points([im.cam_from_world for im in imgs], cams, uv)
        ok = (np.all(np.isfinite(result.points), axis=1)
              & (result.reprojection_error <= options.max_reproj_error)
              & (np.degrees(result.triangulation_angle) >= options.min_triangulation_angle_deg)
              & np.all(result.in_front | ~result.observed, axis=0))
        for col in np.flatnonzero(ok).tolist():
            views = np.flatnonzero(member_kp[:, col] >= 0)
            rec.add_point(result.points[col], [(image_ids[v], int(member_kp[v, col])) for v in views.tolist()],
                          error=float(result.reprojection_error[col]))
            points += 1
    log.info("known poses: %d pairs, %d epipolar-consistent matches, %d tracks, %d points", len(pairs), kept,
             int(use.size), points)
    return KnownPosesSummary(rec, len(pairs), kept, int(use.size), points)
