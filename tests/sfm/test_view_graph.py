"""View-graph filtering (raybundle.sfm.view_graph) on a synthetic ring of cameras with known poses: pairs whose
geometry is that of a symmetric twin (turned 180°) are dropped, the true ones kept."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.features.verify import VerifiedPair
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.geometry.two_view import TwoViewConfiguration
from raybundle.sfm.view_graph import ViewGraphOptions, filter_view_graph, rotation_fit_ratio
from raybundle.synthetic.two_view import look_at

CAMERA = Camera("SIMPLE_PINHOLE", [600.0, 320.0, 240.0], 640, 480)
NUM_CAMERAS = 12


def _ring(seed: int = 0):
    """Cameras on a ring of radius 6 around points near the origin: poses (cam_from_world), keypoints per image
    (every point projected: keypoint k is point k) and the points."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1.0, 1.0, (400, 3))
    poses, keypoints = [], []
    for k in range(NUM_CAMERAS):
        a = 2 * np.pi * k / NUM_CAMERAS
        centre = np.array([6 * np.cos(a), -1.0, 6 * np.sin(a)])
        R = look_at(centre, np.zeros(3))
        pose = Rigid3(R, -R @ centre)
        cam = points @ R.T + pose.translation
        keypoints.append(cam[:, :2] / cam[:, 2:] * 600.0 + [320.0, 240.0] + rng.normal(0, 0.3, (len(points), 2)))
        poses.append(pose)
    return poses, keypoints, points


def _pair(i, j, poses, n, config=TwoViewConfiguration.CALIBRATED, rotation=None, rng=None):
    """A verified pair of n true matches; ``rotation`` replaces the relative rotation (a wrong twin)."""
    rel = poses[j] @ poses[i].inverse()
    R = rel.rotation if rotation is None else rotation
    t = rel.translation / np.linalg.norm(rel.translation)
    keys = np.sort(rng.choice(400, n, replace=False))
    pose = Rigid3(R, t) if config is TwoViewConfiguration.CALIBRATED else None
    return VerifiedPair(i, j, np.column_stack([keys, keys]), config, n, pose, None)


def test_twin_pairs_are_dropped_and_true_ones_kept():
    poses, keypoints, _ = _ring()
    rng = np.random.default_rng(1)
    pairs = {}
    for i in range(NUM_CAMERAS):
        for d in (1, 2):
            j = (i + d) % NUM_CAMERAS
            a, b = min(i, j), max(i, j)
            pairs[(a, b)] = _pair(a, b, poses, 300 if d == 1 else 150, rng=rng)
    # Two weak pairs across the ring with a symmetric twin's geometry: the relative rotation of neighbours.
    flip = rotvec_to_matrix([0.0, np.pi / 6, 0.0])
    pairs[(0, 6)] = _pair(0, 6, poses, 40, rotation=flip, rng=rng)
    pairs[(3, 9)] = _pair(3, 9, poses, 40, rotation=flip.T, rng=rng)
    # An uncalibrated pair of true matches is kept; one whose matches are another pair's (wrong) is dropped.
    pairs[(1, 4)] = _pair(1, 4, poses, 60, TwoViewConfiguration.UNCALIBRATED, rng=rng)
    wrong = _pair(2, 8, poses, 60, TwoViewConfiguration.UNCALIBRATED, rng=rng)
    wrong.matches[:, 1] = rng.permutation(wrong.matches[:, 1])
    pairs[(2, 8)] = wrong
    summary = filter_view_graph(pairs, keypoints, [CAMERA] * NUM_CAMERAS)
    assert set(summary.dropped) == {(0, 6), (3, 9), (2, 8)}, summary.dropped
    assert summary.num_calibrated_dropped == 2 and summary.num_other_dropped == 1
    assert summary.num_averaged_images == NUM_CAMERAS and len(summary.kept) == len(pairs) - 3
    assert "off the averaged rotations" in summary.dropped[(0, 6)]
    assert "fit the averaged rotation" in summary.dropped[(2, 8)]
    assert summary.to_dict()["num_dropped"] == 3 and "3 of" in summary.brief_report()


def test_disabled_or_too_few_images_keeps_every_pair():
    poses, keypoints, _ = _ring()
    rng = np.random.default_rng(2)
    pairs = {(0, 6): _pair(0, 6, poses, 40, rotation=np.eye(3), rng=rng), (0, 1): _pair(0, 1, poses, 300, rng=rng)}
    off = filter_view_graph(pairs, keypoints, [CAMERA] * NUM_CAMERAS, ViewGraphOptions(enabled=False))
    assert off.kept == sorted(pairs) and not off.dropped
    few = filter_view_graph({(0, 1): pairs[(0, 1)]}, keypoints, [CAMERA] * NUM_CAMERAS)
    assert few.kept == [(0, 1)] and few.num_averaged_images == 2  # below min_images = 3: nothing judged


def test_rotation_fit_ratio_tells_the_true_rotation_from_a_wrong_one():
    poses, keypoints, _ = _ring()
    i, j = 0, 3
    rel = poses[j] @ poses[i].inverse()
    x1, x2 = keypoints[i], keypoints[j]
    assert rotation_fit_ratio(x1, x2, CAMERA, CAMERA, rel.rotation, 4.0) > 0.95
    # A symmetric twin's rotation (turned 180° about the vertical) and a roll of 17° about the optical axis fit
    # with no translation. (A turn about the vertical of 17° would: over the shallow depth range of these points
    # a translation mimics it, so the test cannot catch small rotation errors, only gross ones.)
    for rotvec in ([0.0, np.pi, 0.0], [0.0, 0.0, 0.3]):
        turned = rotvec_to_matrix(rotvec) @ rel.rotation
        assert rotation_fit_ratio(x1, x2, CAMERA, CAMERA, turned, 4.0) < 0.3
    assert rotation_fit_ratio(x1[:1], x2[:1], CAMERA, CAMERA, rel.rotation, 4.0) == 0.0


@pytest.mark.parametrize("field, value", [("max_rotation_error_deg", 0.0), ("max_error_px", float("nan")),
                                          ("min_fit_ratio", 1.5), ("min_images", 1), ("enabled", "yes")])
def test_options_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        ViewGraphOptions(**{field: value}).check()


def test_a_dropped_pair_that_alone_joins_two_parts_is_given_back():
    # The averaging puts a cycle's disagreement on its weakest pair, so a drop rarely cuts the graph; the helper
    # that guarantees it never does is checked on its own: two halves (0-2, 3-5) whose only links were dropped.
    from raybundle.sfm.view_graph import ViewGraphSummary, _keep_bridges

    def vp(n):
        return VerifiedPair(0, 0, np.zeros((n, 2), np.int64), TwoViewConfiguration.CALIBRATED, n, None, None)

    pairs = {(0, 1): vp(300), (1, 2): vp(300), (3, 4): vp(300), (4, 5): vp(300), (2, 3): vp(40), (0, 5): vp(60),
             (1, 4): vp(20), (0, 2): vp(30)}
    summary = ViewGraphSummary(kept=[(0, 1), (1, 2), (3, 4), (4, 5)],
                               dropped={(2, 3): "a", (0, 5): "b", (1, 4): "c", (0, 2): "d"})
    _keep_bridges(summary, pairs, 6)
    # The strongest link between the halves comes back; the others (and the pair inside a half) stay dropped.
    assert (0, 5) in summary.kept and set(summary.dropped) == {(2, 3), (1, 4), (0, 2)}
    assert summary.kept == sorted(summary.kept)
