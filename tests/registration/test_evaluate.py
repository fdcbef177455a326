"""Tests for raybundle.registration.evaluate: pose AUC by hand, pose comparison on synthetic and Middlebury rigs.

The comparison tests build a model from a reference by a known Sim(3) change of world frame, so that every
error the function reports has a known value: zero for the untouched images, the injected perturbation for the
others.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.registration.evaluate import PoseAlignmentOptions, PoseComparison, align_and_compare_poses, pose_auc

TEMPLE = "middlebury_templeSparseRing/templeSR_par.txt"


def test_pose_auc_by_hand():
    # recall rises linearly between the sorted errors: (0, 0), (1, ½), (3, 1), then flat to 5: area 3.75.
    assert pose_auc([3.0, 1.0], (5,)) == {"5": pytest.approx(0.75)}
    # up to 2: (0, 0), (1, ½), (2, ½): area ¼ + ½
    assert pose_auc([3.0, 1.0], (2.0,))["2"] == pytest.approx(0.375)
    assert pose_auc(np.zeros(4)) == {"5": 1.0, "10": 1.0, "20": 1.0}
    assert pose_auc([np.inf, np.nan]) == {"5": 0.0, "10": 0.0, "20": 0.0}
    # a failure halves the recall everywhere
    assert pose_auc([1.0, np.inf], (5,))["5"] == pytest.approx(0.5 * pose_auc([1.0], (5,))["5"])
    assert pose_auc([], (5, 10)) == {"5": None, "10": None}


def test_pose_auc_matches_the_integral_of_the_recall_curve():
    """Independent check: integrate SuperGlue's recall curve on a fine grid with np.interp: linear between the
    sorted errors below the threshold, flat from the last of them to the threshold."""
    errors = np.random.default_rng(0).exponential(4.0, 30)
    xs = np.concatenate([[0.0], np.sort(errors)])
    ys = np.arange(31) / 30
    below = xs < 10
    grid = np.linspace(0, 10, 200001)
    expected = np.trapezoid(np.interp(grid, xs[below], ys[below]), grid) / 10
    assert np.count_nonzero(~below) > 3  # the flat end matters here
    assert pose_auc(errors, (10,))["10"] == pytest.approx(expected, abs=1e-8)


def test_pose_auc_bad_input():
    with pytest.raises(ValueError, match="shape"):
        pose_auc(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="non-negative"):
        pose_auc([-1.0])
    with pytest.raises(ValueError, match="thresholds"):
        pose_auc([1.0], (0,))


def _ring(n: int = 12) -> dict[str, Rigid3]:
    """Cameras on a circle of radius 4 at height 1, looking at the origin."""
    poses = {}
    for i in range(n):
        a = 2 * math.pi * i / n
        c = np.array([4 * math.cos(a), 4 * math.sin(a), 1.0 + 0.3 * math.sin(3 * a)])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])  # rows: camera axes in the world
        poses[f"img{i:03d}"] = Rigid3(R, -R @ c)
    return poses


def _in_model_frame(poses: dict[str, Rigid3], model_from_ref: Sim3) -> dict[str, Rigid3]:
    out = {}
    for name, p in poses.items():
        R = p.rotation @ model_from_ref.rotation.T
        out[name] = Rigid3(R, -R @ model_from_ref.apply(p.inverse().translation))
    return out


MODEL_FROM_REF = Sim3(2.5, Rotation.from_rotvec([0.3, -1.0, 0.5]).as_matrix(), [10.0, -3.0, 7.0])


def test_exact_model_has_zero_errors():
    ref = _ring()
    res = align_and_compare_poses(_in_model_frame(ref, MODEL_FROM_REF), ref)
    assert isinstance(res, PoseComparison)
    assert res.names == tuple(sorted(ref)) and res.registered.all() and res.inlier_mask.all()
    assert res.rotation_errors_deg.shape == res.center_errors.shape == (12,)
    assert np.max(res.rotation_errors_deg) < 1e-6 and np.max(res.center_errors) < 1e-9
    assert np.allclose(res.reference_from_model.matrix(), MODEL_FROM_REF.inverse().matrix(), atol=1e-9)
    assert res.rotation_auc() == {"5": pytest.approx(1.0), "10": pytest.approx(1.0), "20": pytest.approx(1.0)}


def test_perturbed_images_outliers_and_missing_images():
    ref = _ring(16)
    model = _in_model_frame(ref, MODEL_FROM_REF)
    # img001: rotated by 2° about its own axis (centre kept); img002: centre moved by 0.4 reference units
    # (1.0 model units), far outside the threshold 0.05·4.0; img003 missing; one extra model image.
    p = model["img001"]
    R = rotvec_to_matrix([0.0, math.radians(2.0), 0.0]) @ p.rotation
    model["img001"] = Rigid3(R, -R @ p.inverse().translation)
    p = model["img002"]
    shifted = p.inverse().translation + MODEL_FROM_REF.scale * np.array([0.0, 0.0, 0.4])
    model["img002"] = Rigid3(p.rotation, -p.rotation @ shifted)
    del model["img003"]
    model["extra"] = Rigid3.identity()
    res = align_and_compare_poses(model, ref)
    i = {n: k for k, n in enumerate(res.names)}
    assert res.num_registered == 15 and not res.registered[i["img003"]] and res.unmatched_model_names == ("extra",)
    assert math.isinf(res.rotation_errors_deg[i["img003"]]) and math.isinf(res.center_errors[i["img003"]])
    assert res.rotation_errors_deg[i["img001"]] == pytest.approx(2.0, abs=1e-6)
    assert res.center_errors[i["img002"]] == pytest.approx(0.4, abs=1e-6)
    assert not res.inlier_mask[i["img002"]] and res.inlier_mask.sum() == 14
    others = [i[n] for n in res.names if n not in ("img001", "img002", "img003")]
    assert np.max(res.center_errors[others]) < 1e-9 and np.max(res.rotation_errors_deg[others]) < 1e-6
    assert res.median_center_error < 1e-9 and res.rms_center_error == pytest.approx(0.4 / math.sqrt(15), rel=1e-6)
    # 14 errors ≈ 0 (img002 kept its rotation), one of 2°, one failure: recall 14/16 at 0 rising to 15/16 at 2°
    assert res.rotation_auc((5,))["5"] == pytest.approx((2 * 14.5 / 16 + 3 * 15 / 16) / 5, abs=1e-6)
    # Without RANSAC the moved centre pulls the fit: every image's centre error grows.
    plain = align_and_compare_poses(model, ref, PoseAlignmentOptions(robust=False))
    assert plain.inlier_mask.sum() == 15 and np.median(plain.center_errors[others]) > 1e-3


def test_middlebury_temple_ring(test_data):
    """The calibrated Middlebury temple ring as the reference: a known Sim(3) plus 0.1° / 1 mm noise."""
    path = test_data / TEMPLE
    ref = {}
    for line in path.read_text().splitlines()[1:]:
        w = line.split()
        R = np.array(w[10:19], dtype=float).reshape(3, 3)
        U, _, Vt = np.linalg.svd(R)  # the file's R is orthonormal to ~1e-9; snap it
        ref[w[0]] = Rigid3(U @ Vt, np.array(w[19:22], dtype=float))
    assert len(ref) == 16
    rng = np.random.default_rng(0)
    model = {}
    for name, p in _in_model_frame(ref, MODEL_FROM_REF).items():
        R = rotvec_to_matrix(rng.normal(scale=math.radians(0.1), size=3)) @ p.rotation
        c = p.inverse().translation + MODEL_FROM_REF.scale * rng.normal(scale=1e-3, size=3)
        model[name] = Rigid3(R, -R @ c)
    res = align_and_compare_poses(model, ref)
    assert res.inlier_mask.all()
    # ring radius ≈ 0.6 m: errors of the noise's size, alignment close to the truth
    assert 0.03 < res.median_rotation_error_deg < 0.3 and 5e-4 < res.median_center_error < 3e-3
    assert abs(res.reference_from_model.scale * MODEL_FROM_REF.scale - 1) < 5e-3


def test_bad_input():
    ref = _ring()
    few = {k: ref[k] for k in list(ref)[:2]}
    with pytest.raises(DegenerateConfigurationError, match="share 2"):
        align_and_compare_poses(few, ref)
    line = {f"c{i}": Rigid3(np.eye(3), [-float(i), 0.0, 0.0]) for i in range(5)}
    with pytest.raises(DegenerateConfigurationError):
        align_and_compare_poses(line, line)
    with pytest.raises(TypeError, match="Rigid3"):
        align_and_compare_poses({k: np.eye(4) for k in ref}, ref)
    with pytest.raises(ValueError, match="relative_max_error"):
        align_and_compare_poses(ref, ref, PoseAlignmentOptions(relative_max_error=0.0))
