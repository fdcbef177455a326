"""The initial image pair of a model: many inliers, a wide baseline, not a plane or a rotation (Schönberger &
Frahm 2016, §4.2; Snavely et al. 2006, §4.2).

Each candidate pair gets an essential matrix from the cameras' current intrinsics
(``raybundle.geometry.two_view.estimate_essential``), the median triangulation angle of its inliers in front of
both cameras, and a homography fitted to those inliers. Its quality is the number of inliers that show parallax:
in front of both cameras under E's pose but not explained by the homography (a plane's or a rotation's matches
fit one, and leave E's pose ambiguous or undetermined). Pairs whose baseline points along the viewing direction
(COLMAP's ``init_max_forward_motion``) are left out: their points near the epipole triangulate poorly. The first
angle threshold of ``init_tri_angles_deg`` that some pair reaches ranks its pairs by quality; narrower thresholds
are the fallback.

Pairs are evaluated by decreasing number of verified matches, which bounds the quality of the pairs not yet
evaluated, so the evaluation stops once the best pairs found cannot be beaten (branch and bound: the ranking is
the one that evaluating every candidate would give). The number of matches bounds the quality but not the angle:
when none of the first ``init_max_pairs`` reaches the widest threshold, up to ``init_max_screen_pairs`` more are
screened for their angle on a small sample (sequences, where most matches means nearest frames).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.two_view import (
    TwoViewConfiguration,
    TwoViewOptions,
    estimate_essential,
    estimate_homography,
    recover_pose,
)
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperImage

# Pair configurations that can never seed a model: no parallax, or a plane with an ambiguous pose.
_UNUSABLE = {TwoViewConfiguration.PANORAMIC, TwoViewConfiguration.DEGENERATE, TwoViewConfiguration.PLANAR}
# Candidates are ranked on at most this many of their matches (evenly spread), the homography's share on at most
# _HOMOGRAPHY_SAMPLE of the inliers: shares and angles are all the ranking needs, and RANSAC's cost grows with the
# data. The chosen pairs are then evaluated on all their matches.
_RANK_SAMPLE = 600
# Pairs beyond ``init_max_pairs`` are screened for their angle on this many matches first.
_SCREEN_SAMPLE = 100
_HOMOGRAPHY_SAMPLE = 256


@dataclass(frozen=True, eq=False)
class InitialPair:
    """image1, image2 (input indices); cam2_from_cam1 (‖t‖ = 1); num_inliers in front; median angle (degrees);
    homography_ratio: the share of those inliers that a homography explains (0 when not measured)."""

    image1: int
    image2: int
    cam2_from_cam1: Rigid3
    num_inliers: int
    median_angle_deg: float
    homography_ratio: float = 0.0

    @property
    def num_parallax_inliers(self) -> int:
        """Inliers in front of both cameras that the homography does not explain: the pair's quality."""
        return round(self.num_inliers * (1.0 - self.homography_ratio))


def choose_initial_pair(cameras: Mapping[int, Camera], images: list[MapperImage],
                        matches: Mapping[tuple[int, int], np.ndarray],
                        configurations: Mapping[tuple[int, int], TwoViewConfiguration],
                        excluded: set[int], options: MapperOptions,
                        known_poses: Mapping[tuple[int, int], tuple[Rigid3, float]] | None = None,
                        ) -> InitialPair | None:
    """The best initial pair among images not in ``excluded``, or None when no pair qualifies (see
    ``rank_initial_pairs``)."""
    ranked = rank_initial_pairs(cameras, images, matches, configurations, excluded, options, known_poses, count=1)
    return ranked[0] if ranked else None


def rank_initial_pairs(cameras: Mapping[int, Camera], images: list[MapperImage],
                       matches: Mapping[tuple[int, int], np.ndarray],
                       configurations: Mapping[tuple[int, int], TwoViewConfiguration],
                       excluded: set[int], options: MapperOptions,
                       known_poses: Mapping[tuple[int, int], tuple[Rigid3, float]] | None = None,
                       count: int = 1, cache: dict | None = None) -> list[InitialPair]:
    """The ``count`` best initial pairs among images not in ``excluded``, best first (fewer when fewer qualify).

    known_poses: {(i, j): (cam2_from_cam1, median triangulation angle in degrees)} from the verification of
    calibrated pairs; their essential matrices are not estimated again. cache: a dict kept between the calls of
    one mapping run (same cameras and matches), so that a pair is evaluated once.
    """
    known_poses = known_poses or {}
    cache = {} if cache is None else cache
    ordered = sorted(((len(m), pair) for pair, m in matches.items()
                      if not excluded.intersection(pair) and configurations.get(pair) not in _UNUSABLE
                      and len(m) >= options.init_min_num_inliers), reverse=True)
    candidates = ordered[:options.init_max_pairs]
    wider = ordered[options.init_max_pairs:options.init_max_pairs + options.init_max_screen_pairs]
    thresholds = options.init_tri_angles_deg

    def evaluate(pair: tuple[int, int], sample: int | None) -> InitialPair | None:
        key = (pair, sample)
        if key not in cache:
            cache[key] = _evaluate_pair(cameras, images, *pair, matches[pair], options, known_poses.get(pair), sample)
        return cache[key]

    best: list[tuple[tuple, _Evaluation]] = []

    def consider(pair: tuple[int, int]) -> None:
        """Evaluate ``pair`` on _RANK_SAMPLE matches and keep it in ``best`` if it can make the count best."""
        found = evaluate(pair, _RANK_SAMPLE)
        if found is None or (tier := _tier(found.pair, thresholds)) is None:
            return
        # The homography, the costly part, only for pairs that can still make the count best.
        if len(best) >= count and best[count - 1][0] <= (tier, -found.pair.num_inliers, -found.pair.num_inliers):
            return
        ranked = found.ranked(options)
        best.append(((tier, -ranked.num_parallax_inliers, -ranked.num_inliers), found))
        best.sort(key=lambda item: item[0])

    for num_matches, pair in candidates:
        # No pair left can beat the count best ones: their quality is at most their number of matches.
        if len(best) >= count and best[count - 1][0] <= (0, -num_matches, 0):
            break
        consider(pair)
    # The pairs with most matches are, in a video or a telephoto sequence, the nearest frames, whose baselines can
    # all fall short of the widest threshold that farther pairs reach (CMU's hotel: 0.7° among the first 50,
    # 4.2° further down). So when no pair reached the widest threshold, the next pairs are screened on a small
    # sample, and those that might reach a wider threshold than the count best ones get the full evaluation.
    for _, pair in wider if not best or best[0][0][0] > 0 else ():
        if len(best) >= count and best[count - 1][0][0] == 0:
            break
        screen = evaluate(pair, _SCREEN_SAMPLE)
        if screen is None or (tier := _tier(screen.pair, thresholds)) is None:
            continue
        if len(best) < count or tier < best[count - 1][0][0]:
            consider(pair)
    chosen = []
    for _, found in best[:count]:
        pair = (found.pair.image1, found.pair.image2)
        if len(matches[pair]) > _RANK_SAMPLE and pair not in known_poses:
            full = evaluate(pair, None)
            if full is None or _tier(full.pair, thresholds) is None:
                continue  # the sample misjudged it
            found = full
        chosen.append(found.ranked(options))
    return chosen


def _tier(pair: InitialPair, thresholds) -> int | None:
    """The first angle threshold the pair reaches (None: none)."""
    return next((k for k, t in enumerate(thresholds) if pair.median_angle_deg >= t), None)


class _Evaluation:
    """A pair's essential-matrix evaluation, and its homography share once asked for."""

    def __init__(self, pair: InitialPair, x1: np.ndarray, x2: np.ndarray) -> None:
        self.pair, self.x1, self.x2 = pair, x1, x2
        self._ranked: InitialPair | None = None

    def ranked(self, options: MapperOptions) -> InitialPair:
        """The pair with its homography share: the inliers in front that a homography explains."""
        if self._ranked is None:
            rows = np.linspace(0, len(self.x1) - 1, min(len(self.x1), _HOMOGRAPHY_SAMPLE)).astype(np.int64)
            homography = estimate_homography(self.x1[rows], self.x2[rows], TwoViewOptions(
                max_homography_error_px=options.init_max_error_px, seed=options.seed))
            ratio = homography.num_inliers / rows.size if homography.success else 0.0
            p = self.pair
            self._ranked = InitialPair(p.image1, p.image2, p.cam2_from_cam1, p.num_inliers, p.median_angle_deg,
                                       float(ratio))
        return self._ranked


def _evaluate_pair(cameras, images, i: int, j: int, m: np.ndarray, options: MapperOptions,
                   known: tuple[Rigid3, float] | None, sample: int | None) -> _Evaluation | None:
    """The pair's pose, inliers in front and angle, on at most ``sample`` of its matches (None: all), counts
    scaled to all; None when it cannot seed a model."""
    cam1, cam2 = cameras[images[i].camera_id], cameras[images[j].camera_id]
    scale = 1.0
    if known is None and sample is not None and len(m) > sample:
        scale = len(m) / sample
        m = m[np.linspace(0, len(m) - 1, sample).astype(np.int64)]
    x1, x2 = images[i].keypoints[m[:, 0]], images[j].keypoints[m[:, 1]]
    if known is not None:
        pose, angle = known
        front = np.ones(len(m), dtype=bool)
    else:
        result = estimate_essential(x1, x2, cam1, cam2, TwoViewOptions(max_error_px=options.init_max_error_px,
                                                                       seed=options.seed))
        if not result.success:
            return None
        relative = recover_pose(result.E, x1, x2, cam1, cam2, inlier_mask=result.inlier_mask)
        pose, front = relative.cam2_from_cam1, relative.in_front
        angle = float(np.median(relative.triangulation_angle_deg[front])) if front.any() else math.nan
    count = round(scale * np.count_nonzero(front))
    if count < options.init_min_num_inliers or not math.isfinite(angle):
        return None
    t = pose.translation / max(float(np.linalg.norm(pose.translation)), 1e-300)
    if abs(t[2]) > options.init_max_forward_motion:
        return None
    return _Evaluation(InitialPair(i, j, pose, count, float(angle)), x1[front], x2[front])
