"""Merge two models of one scene: the similarity between them from the tracks both triangulated, then one model.

Every model of a run is built over the same tracks, so a track with a 3D point in both models is a 3D–3D
correspondence, and an image registered in both brings its points along. ``align_models`` estimates
target_from_source by RANSAC over those correspondences: Umeyama on minimal samples of three (Umeyama, TPAMI
1991), and each correspondence judged by reprojection, as COLMAP judges the alignment of two reconstructions
(``ComputeAlignmentBetweenReconstructions``): the source point, mapped into the target, must reproject within
``merge_max_reproj_error_px`` in every target image that observes it, and the target point, mapped back, in every
source image. Reprojection makes one threshold fit near and far points alike, which a distance in 3D cannot.
``merge_models`` then moves the source's images and points into the target; the caller adjusts the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import project_general
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.registration.umeyama import umeyama
from raybundle.robust.ransac import RansacOptions, ransac
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState


@dataclass(frozen=True, eq=False)
class ModelAlignment:
    """target_from_source (x_target = s·R·x_source + t); the common points (tracks with a point in both), the
    RANSAC inliers among them, and the images registered in both."""

    target_from_source: Sim3
    num_common_points: int
    num_inliers: int
    num_common_images: int


class _Views:
    """The observations of some points in one model, flattened: for each, the correspondence it belongs to, its
    image's pose and camera and the keypoint's pixel; sorted by correspondence so that per-correspondence maxima
    are one ``reduceat``."""

    def __init__(self, state: MapperState, point_ids: np.ndarray) -> None:
        rec = state.rec
        obs = rec.observations(point_ids.tolist())
        index = {int(p): c for c, p in enumerate(point_ids.tolist())}
        corr = np.fromiter((index[p] for p in obs.point_ids.tolist()), dtype=np.int64, count=len(obs))
        order = np.argsort(corr, kind="stable")
        self.corr = corr[order]
        images = [rec.images[i] for i in obs.image_ids[order].tolist()]
        self.R = np.stack([im.cam_from_world.rotation for im in images])
        self.t = np.stack([im.cam_from_world.translation for im in images])
        general = {c: get_camera_model(cam.model).expand @ cam.params for c, cam in rec.cameras.items()}
        self.general = np.stack([general[im.camera_id] for im in images])
        self.uv = obs.xy[order]
        self.starts = np.flatnonzero(np.concatenate([[True], self.corr[1:] != self.corr[:-1]]))

    def max_squared_errors(self, X: np.ndarray) -> np.ndarray:
        """(N,) the largest squared reprojection error of each correspondence's point X (N, 3); inf behind."""
        pc = np.einsum("mij,mj->mi", self.R, X[self.corr]) + self.t
        err = np.sum((project_general(self.general, pc) - self.uv) ** 2, axis=1)
        err = np.where((pc[:, 2] > 0) & np.isfinite(err), err, np.inf)
        out = np.full(X.shape[0], np.inf)
        out[self.corr[self.starts]] = np.maximum.reduceat(err, self.starts)
        return out


class _SimilarityByReprojection:
    """RANSAC estimator of target_from_source from 3D–3D correspondences, scored by reprojection in both models."""

    min_sample_size = 3

    def __init__(self, source_xyz: np.ndarray, target_xyz: np.ndarray, in_target: _Views, in_source: _Views):
        self.src, self.dst = source_xyz, target_xyz
        self.in_target, self.in_source = in_target, in_source

    def estimate(self, data_indices: np.ndarray) -> list[Sim3]:
        idx = np.asarray(data_indices, dtype=np.intp)
        try:
            return [umeyama(self.src[idx], self.dst[idx])]
        except (DegenerateConfigurationError, ValueError):
            return []

    def residuals(self, model: Sim3) -> np.ndarray:
        forward = self.in_target.max_squared_errors(model.apply(self.src))
        backward = self.in_source.max_squared_errors(model.inverse().apply(self.dst))
        return np.maximum(forward, backward)


def common_points(target: MapperState, source: MapperState) -> tuple[np.ndarray, np.ndarray]:
    """Point ids (K,) in the target and (K,) in the source of the tracks with a point in both models."""
    both = np.flatnonzero((target.track_point >= 0) & (source.track_point >= 0))
    return target.track_point[both], source.track_point[both]


def align_models(target: MapperState, source: MapperState, options: MapperOptions) -> ModelAlignment | None:
    """The similarity that maps ``source`` onto ``target`` (see the module docstring), or None when they share
    too few points or too few of those agree (``merge_min_num_inliers``, or ``merge_min_num_inliers_shared_image``
    when they have a registered image in common; ``merge_min_inlier_ratio``)."""
    pa, pb = common_points(target, source)
    shared = set(target.registered()) & set(source.registered())
    fewest = options.merge_min_num_inliers_shared_image if shared else options.merge_min_num_inliers
    if pa.size < max(fewest, 3):
        return None
    dst = target.rec.point_positions(pa)
    src = source.rec.point_positions(pb)
    estimator = _SimilarityByReprojection(src, dst, _Views(target, pa), _Views(source, pb))
    # Most common points agree when the models are right, so RANSAC stops after few samples; the cap bounds the
    # cost of two models that do not fit together.
    result = ransac(estimator, pa.size, RansacOptions(max_error=options.merge_max_reproj_error_px,
                                                      max_iterations=2000, seed=options.seed))
    if result.model is None or not result.success:
        return None
    inliers = result.num_inliers
    if inliers < fewest or inliers < options.merge_min_inlier_ratio * pa.size:
        return None
    return ModelAlignment(result.model, int(pa.size), int(inliers), len(shared))


def merge_models(target: MapperState, source: MapperState, target_from_source: Sim3) -> list[int]:
    """Move the source's images and points into the target, mapped by ``target_from_source``.

    Images registered only in the source take its (mapped) pose; images in both keep the target's. A track with a
    point in the target gains the source's observations in images of the target where its keypoint is free; a
    track with a point only in the source becomes a target point. The source is left transformed. Returns the
    input indices of the images that the target gained, in the source's order.
    """
    source.rec.transform(target_from_source)
    trec, srec = target.rec, source.rec
    added = [i for i in source.registered() if not target.is_registered(i)]
    for i in added:
        pose = srec.images[i + 1].cam_from_world
        trec.images[i + 1].cam_from_world = Rigid3(pose.rotation, pose.translation)
    for spid, tracks in source.point_tracks.items():
        point = srec.points[spid]
        members = [(i - 1, k) for i, k in point.track()
                   if trec.images[i].registered and trec.images[i].point3d_ids[k] < 0]
        own = [int(target.track_point[t]) for t in tracks if target.track_point[t] >= 0]
        if not own:
            if len(members) >= 2:
                pid = target.add_point(tracks[0], point.xyz, members)
                for t in tracks[1:]:
                    target.link(t, pid)
            continue
        pid = own[0]
        for t in tracks:  # tracks the source merged and the target has no point for join this one
            if target.track_point[t] < 0:
                target.link(t, pid)
        seen = set(trec.points[pid].track_image_ids.tolist())
        for i, k in members:
            # A keypoint observes only the point of its own track (a track the target has another point for
            # keeps its keypoints for that one).
            if i + 1 not in seen and target.track_point[target.tracks.of_image(i)[k]] == pid:
                trec.add_observation(pid, i + 1, k)
                seen.add(i + 1)
    return added
