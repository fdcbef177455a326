"""View-graph filtering: drop the verified pairs whose geometry disagrees with the rotations of all the others.

A pair verified on repeated or symmetric structure (the two sides of an object that look alike, a row of equal
windows) has a consistent two-view geometry of its own, 15 to 50 inliers of it, and the wrong relative pose; its
matches join the tracks of different 3-D points, and an image registered through them lands turned by up to
180°. Each such pair is weak, and it disagrees with the strong pairs around it. So the relative rotations of the
CALIBRATED pairs are averaged first (``rotation_averaging.average_rotations``, weighted by inliers: the strong
pairs decide), and:
- a CALIBRATED pair whose rotation disagrees with the averaged ones by more than ``max_rotation_error_deg`` is
  dropped (the averaging's own outlier test);
- an UNCALIBRATED, PLANAR or PANORAMIC pair (no trusted rotation of its own) is dropped when, with the averaged
  relative rotation R held fixed, no translation explains ``min_fit_ratio`` of its inliers within
  ``max_error_px``: the epipolar constraint y2ᵀ·[t]×·R·y1 = 0 is linear in t, and a 2-point RANSAC over t (t ⊥
  (R·y1) × y2 for both points) finds the best. Over a shallow depth range a translation mimics a small turn
  about the vertical, so this catches gross errors (a twin turned 180°, a roll), not a few degrees.
Pairs with an image outside the averaged component are kept as they are, and so is a dropped pair that alone
would join two parts of the graph of kept pairs (the strongest such first): the filter never splits a connected
match graph, which would split the model. This is the relative-rotation filter of
global SfM (e.g. GLOMAP, Pan et al. 2024) applied before incremental mapping as well.

On the 80 lego renders (an object with a near-symmetric base), 91 of the 508 CALIBRATED pairs have a relative
rotation more than 30° from the truth and 294 of the 417 UNCALIBRATED ones consist mostly of wrong matches; the
averaging keeps none of the 91, and before this filter the incremental mapper put 6 to 22 of the 80 cameras 180°
off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.projection import unproject
from raybundle.geometry.two_view import TwoViewConfiguration, _mean_focal
from raybundle.sfm._union_find import UnionFind
from raybundle.sfm.rotation_averaging import RotationAveragingOptions, average_rotations

__all__ = ["ViewGraphOptions", "ViewGraphSummary", "filter_view_graph"]

# 2-point samples of the translation per pair: at a 50 % inlier ratio, 1 − (1 − 0.25)^64 leaves no real chance of
# missing an all-inlier sample.
_TRANSLATION_SAMPLES = 64


@dataclass(frozen=True)
class ViewGraphOptions:
    """How ``filter_view_graph`` judges pairs.

    enabled: filter at all (True). max_rotation_error_deg: a CALIBRATED pair disagreeing with the averaged
    rotations by more than this is dropped (20°: the pairs' rotations rest on focal-length priors, and a prior off
    by 2× (templeSparseRing, 768 px for 1520) biases them by 10-25°; the twins to catch are 25-180° off, and on
    the lego renders 20° keeps none of them while dropping 5 of 417 good pairs). max_error_px: the Sampson
    distance, in pixels, within which a match fits the averaged rotation and the best translation (4 px: looser
    than verification's 1 px, since the focal lengths are only priors here). min_fit_ratio: share of a pair's
    inliers that must fit (0.5). min_images: fewest images with averaged rotations for the filter to run (3).
    """

    enabled: bool = True
    max_rotation_error_deg: float = 20.0
    max_error_px: float = 4.0
    min_fit_ratio: float = 0.5
    min_images: int = 3

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled must be a bool, got {self.enabled!r}")
        for name in ("max_rotation_error_deg", "max_error_px"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
                    and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if not (isinstance(self.min_fit_ratio, int | float) and 0.0 <= self.min_fit_ratio <= 1.0):
            raise ValueError(f"min_fit_ratio must lie in [0, 1], got {self.min_fit_ratio!r}")
        if not (isinstance(self.min_images, int) and not isinstance(self.min_images, bool) and self.min_images >= 2):
            raise ValueError(f"min_images must be an integer >= 2, got {self.min_images!r}")


@dataclass
class ViewGraphSummary:
    """What ``filter_view_graph`` did: the pairs kept and dropped (with why, per pair), and counts."""

    kept: list[tuple[int, int]] = field(default_factory=list)
    dropped: dict[tuple[int, int], str] = field(default_factory=dict)
    num_averaged_images: int = 0
    num_calibrated_dropped: int = 0
    num_other_dropped: int = 0

    def brief_report(self) -> str:
        return (f"view graph: {len(self.dropped)} of {len(self.kept) + len(self.dropped)} verified pairs dropped "
                f"({self.num_calibrated_dropped} calibrated pairs off the averaged rotations of "
                f"{self.num_averaged_images} images, {self.num_other_dropped} other pairs that do not fit them)")

    def to_dict(self) -> dict:
        return {"num_pairs": len(self.kept) + len(self.dropped), "num_dropped": len(self.dropped),
                "num_calibrated_dropped": self.num_calibrated_dropped, "num_other_dropped": self.num_other_dropped,
                "num_averaged_images": self.num_averaged_images}


def filter_view_graph(pairs: dict, keypoints: list[np.ndarray], cameras: list[Camera],
                      options: ViewGraphOptions | None = None) -> ViewGraphSummary:
    """Judge every verified pair against the averaged rotations of the CALIBRATED ones.

    pairs: {(i, j): ``VerifiedPair``} (``MatchGraph.pairs``); keypoints: per image its positions (K_i, 2) px;
    cameras: per image its ``Camera`` (focal priors are enough). Returns a ``ViewGraphSummary``; with fewer than
    ``min_images`` averaged images, or ``enabled`` False, every pair is kept.
    """
    options = options or ViewGraphOptions()
    options.check()
    summary = ViewGraphSummary()
    ordered = sorted(pairs)
    calibrated = [p for p in ordered if pairs[p].configuration is TwoViewConfiguration.CALIBRATED
                  and pairs[p].cam2_from_cam1 is not None]
    if not options.enabled or not calibrated:
        summary.kept = ordered
        return summary
    n = len(keypoints)
    edges = np.array(calibrated, dtype=np.int64)
    rel = np.stack([pairs[p].cam2_from_cam1.rotation for p in calibrated])
    weights = np.array([max(pairs[p].num_inliers, 1) for p in calibrated], dtype=np.float64)
    result = average_rotations(n, edges, rel, weights,
                               RotationAveragingOptions(max_edge_error_deg=options.max_rotation_error_deg))
    summary.num_averaged_images = int(result.estimated.sum())
    if summary.num_averaged_images < options.min_images:
        summary.kept = ordered
        return summary
    edge_error = dict(zip(calibrated, result.edge_errors_deg.tolist(), strict=True))
    rot = result.rotations
    kind: dict[tuple[int, int], str] = {}  # what each dropped pair is: "calibrated" or "other"
    for p in ordered:
        i, j = p
        if not (result.estimated[i] and result.estimated[j]):
            summary.kept.append(p)
            continue
        if p in edge_error:
            err = edge_error[p]
            if err > options.max_rotation_error_deg:
                summary.dropped[p] = f"its rotation is {err:.1f}° off the averaged rotations"
                kind[p] = "calibrated"
            else:
                summary.kept.append(p)
            continue
        m = pairs[p].matches
        fit = rotation_fit_ratio(keypoints[i][m[:, 0]], keypoints[j][m[:, 1]], cameras[i], cameras[j],
                                 rot[j] @ rot[i].T, options.max_error_px)
        if fit < options.min_fit_ratio:
            summary.dropped[p] = (f"{fit:.0%} of its inliers fit the averaged rotation (needs "
                                  f"{options.min_fit_ratio:.0%})")
            kind[p] = "other"
        else:
            summary.kept.append(p)
    _keep_bridges(summary, pairs, n)
    summary.num_calibrated_dropped = sum(kind[p] == "calibrated" for p in summary.dropped)
    summary.num_other_dropped = len(summary.dropped) - summary.num_calibrated_dropped
    return summary


def _keep_bridges(summary: ViewGraphSummary, pairs: dict, n: int) -> None:
    """Give back the dropped pairs that join parts of the kept graph, strongest first (union–find)."""
    sets = UnionFind(n)
    for i, j in summary.kept:
        sets.union(i, j)
    for p in sorted(summary.dropped, key=lambda q: -pairs[q].num_inliers):
        if not sets.union(p[0], p[1]):
            continue
        del summary.dropped[p]
        summary.kept.append(p)
    summary.kept.sort()


def rotation_fit_ratio(x1: np.ndarray, x2: np.ndarray, camera1: Camera, camera2: Camera, R: np.ndarray,
                       max_error_px: float, seed: int = 0) -> float:
    """Share of the matches x1, x2 (K, 2) px that some translation t explains with the rotation R (3, 3)
    (cam2_from_cam1), within max_error_px of Sampson distance (normalised coordinates times the mean focal
    length); 2-point RANSAC over t. 0 for fewer than 2 matches."""
    with np.errstate(all="ignore"):
        y1, y2 = unproject(camera1, x1), unproject(camera2, x2)
    ok = np.isfinite(y1).all(axis=1) & np.isfinite(y2).all(axis=1)
    if np.count_nonzero(ok) < 2:
        return 0.0
    h1 = np.column_stack([y1[ok], np.ones(np.count_nonzero(ok))])
    h2 = np.column_stack([y2[ok], np.ones(np.count_nonzero(ok))])
    r1 = h1 @ R.T
    rows = np.cross(r1, h2)  # y2ᵀ·[t]×·R·y1 = t · ((R·y1) × y2)
    k = len(rows)
    rng = np.random.default_rng(seed)
    a = rng.integers(0, k, _TRANSLATION_SAMPLES)
    b = (a + rng.integers(1, k, _TRANSLATION_SAMPLES)) % k  # a second, different point
    t = np.cross(rows[a], rows[b])  # (S, 3), each ⊥ both rows
    norm = np.linalg.norm(t, axis=1)
    t = t[norm > 1e-12] / norm[norm > 1e-12, None]
    if not len(t):  # every sample degenerate: a pure rotation, which R explains with t = 0
        return float(np.mean(np.linalg.norm(rows, axis=1) < 1e-9)) if k else 0.0
    focal = _mean_focal(camera1, camera2)
    # Sampson distance of E = [t]×R: (y2ᵀEy1)² / (|(E y1)_xy|² + |(Eᵀ y2)_xy|²), for every t at once.
    Ey1 = np.cross(t[:, None, :], r1[None, :, :])  # (S, K, 3) = [t]× R y1
    num = np.einsum("skc,kc->sk", Ey1, h2)
    Ety2 = np.einsum("kc,cd->kd", np.cross(h2, t[:, None, :]).reshape(-1, 3), R).reshape(len(t), k, 3)
    den = Ey1[..., 0] ** 2 + Ey1[..., 1] ** 2 + Ety2[..., 0] ** 2 + Ety2[..., 1] ** 2
    with np.errstate(all="ignore"):
        dist = focal * np.abs(num) / np.sqrt(den)
    inliers = np.count_nonzero(dist <= max_error_px, axis=1)
    return float(inliers.max() / len(x1))

