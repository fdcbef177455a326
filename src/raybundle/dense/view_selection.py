"""Source views and depth ranges for each reference image, from the sparse model.

Source views (after COLMAP's ``__auto__`` selection and Goesele et al., "Multi-View Stereo for Community Photo
Collections", ICCV 2007): a source scores the sparse points it shares with the reference, each weighted by its
triangulation angle, min((α / α₀)², 1) with α₀ = ``target_angle_deg`` (narrow baselines give noisy depth), and by
the ratio of the two views' footprints there, full weight between ½ and 2 and falling off outside (a source much
closer or farther samples the surface at another scale). Sources whose median angle is below
``min_triangulation_angle_deg`` are left out; the ``num_sources`` best remain.

Depth range (COLMAP's ``ComputeDepthRanges``): the 1st and 99th percentiles of the depths of the points the image
observes, widened by a quarter below and above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.scene.reconstruction import Reconstruction

__all__ = ["ViewSelectionOptions", "depth_ranges", "select_source_views"]


@dataclass
class ViewSelectionOptions:
    """num_sources: sources kept per reference; min_triangulation_angle_deg: least median angle of a source;
    target_angle_deg, max_angle_deg: a shared point has full weight between these angles; min_shared_points:
    fewer disqualify."""

    num_sources: int = 6
    min_triangulation_angle_deg: float = 1.0
    target_angle_deg: float = 5.0
    max_angle_deg: float = 25.0
    min_shared_points: int = 5

    def check(self) -> None:
        if self.num_sources < 1:
            raise ValueError(f"num_sources must be at least 1, got {self.num_sources}")
        if not (0 <= self.min_triangulation_angle_deg < 90 and 0 < self.target_angle_deg <= self.max_angle_deg):
            raise ValueError("angles: min_triangulation_angle_deg in [0, 90), 0 < target_angle_deg <= max_angle_deg")
        if self.min_shared_points < 1:
            raise ValueError(f"min_shared_points must be at least 1, got {self.min_shared_points}")


def _visibility(rec: Reconstruction) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Registered image ids, point positions (P, 3) and the (I, P) matrix of which image observes which point."""
    ids = rec.registered_image_ids()
    pids = list(rec.points)
    xyz = np.array([rec.points[p].xyz for p in pids]).reshape(-1, 3)
    row = {iid: k for k, iid in enumerate(ids)}
    col = {pid: k for k, pid in enumerate(pids)}
    vis = np.zeros((len(ids), len(pids)), dtype=bool)
    for pid, point in rec.points.items():
        for iid in point.track_image_ids.tolist():
            if iid in row:
                vis[row[iid], col[pid]] = True
    return ids, xyz, vis


def select_source_views(rec: Reconstruction, options: ViewSelectionOptions | None = None) -> dict[int, list[int]]:
    """{reference image id: source image ids, best first} for every registered image (an empty list when no
    image qualifies)."""
    options = options or ViewSelectionOptions()
    options.check()
    ids, xyz, vis = _visibility(rec)
    centres = np.array([rec.images[i].projection_center() for i in ids]).reshape(-1, 3)
    focal = np.array([float(np.mean(rec.cameras[rec.images[i].camera_id].params[:2])) for i in ids])
    min_angle = np.radians(options.min_triangulation_angle_deg)
    target = np.radians(options.target_angle_deg)
    widest = np.radians(options.max_angle_deg)
    out: dict[int, list[int]] = {}
    for r, rid in enumerate(ids):
        scores = []
        for s, sid in enumerate(ids):
            if s == r:
                continue
            shared = np.flatnonzero(vis[r] & vis[s])
            if shared.size < options.min_shared_points:
                continue
            a = xyz[shared] - centres[r]
            b = xyz[shared] - centres[s]
            da, db = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
            angle = np.arccos(np.clip(np.sum(a * b, axis=1) / np.maximum(da * db, 1e-300), -1, 1))
            if np.median(angle) < min_angle:
                continue
            w_angle = np.minimum((angle / target) ** 2, 1.0) * np.minimum((widest / np.maximum(angle, 1e-12)) ** 2, 1.0)
            ratio = (focal[s] / db) / (focal[r] / da)  # source pixels per reference pixel
            ratio = np.where(ratio < 1, 1 / ratio, ratio)
            w_scale = np.where(ratio <= 2, 1.0, (2 / ratio) ** 2)
            scores.append((float(np.sum(w_angle * w_scale)), sid))
        scores.sort(key=lambda item: (-item[0], item[1]))
        out[rid] = [sid for _, sid in scores[: options.num_sources]]
    return out


def depth_ranges(rec: Reconstruction, margin: float = 0.25) -> dict[int, tuple[float, float]]:
    """{image id: (min depth, max depth)} from the points each registered image observes (widened by ``margin``
    of the 1st and 99th percentiles); images that observe no point in front of them are left out."""
    out = {}
    for iid in rec.registered_image_ids():
        img = rec.images[iid]
        pids = img.point3d_ids[img.point3d_ids >= 0]
        if pids.size == 0:
            continue
        xyz = np.array([rec.points[int(p)].xyz for p in pids.tolist()])
        z = img.cam_from_world.apply(xyz)[:, 2]
        z = z[z > 0]
        if z.size == 0:
            continue
        lo, hi = np.percentile(z, [1, 99])
        out[iid] = (float((1 - margin) * lo), float((1 + margin) * hi))
    return out
