"""Evaluation of estimated camera poses against a reference: Sim(3) alignment, per-image errors, AUC.

``align_and_compare_poses`` matches images by name, aligns the model's camera centres to the reference's by a
robust similarity (Umeyama + LO-RANSAC, ``raybundle.registration.umeyama``), and measures each image's rotation
error (the angle of R_ref · (R_model · R_alignᵀ)ᵀ) and camera-centre error in reference units, as in the standard
SfM evaluations (e.g. Schönberger & Frahm, CVPR 2016, §6; the ETH3D and Tanks-and-Temples protocols).
``pose_auc`` is the area under the recall-vs-error curve up to each threshold, normalised to [0, 1], as in
SuperGlue's ``pose_auc`` (Sarlin et al., CVPR 2020; also LoFTR and LightGlue).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import angle_between
from raybundle.registration.umeyama import SimilarityOptions, SimilarityResult, estimate_similarity, umeyama

__all__ = ["PoseAlignmentOptions", "PoseComparison", "align_and_compare_poses", "pose_auc"]

DEFAULT_AUC_THRESHOLDS = (5.0, 10.0, 20.0)


def pose_auc(errors, thresholds: Sequence[float] = DEFAULT_AUC_THRESHOLDS) -> dict[str, float | None]:
    """Area under the recall-vs-error curve from 0 to each threshold, divided by it (SuperGlue's ``pose_auc``).

    As there, the recall is linear between consecutive sorted errors and flat from the last error below the
    threshold up to it.

    errors (N,): e.g. pose errors in degrees; failures count as inf (or NaN): they are in the recall's
    denominator but never recalled. Returns {f"{t:g}": AUC in [0, 1]}, with None for every threshold when N = 0.
    Raises ValueError for errors that are not 1-D, negative errors or non-positive thresholds.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 1:
        raise ValueError(f"errors must have shape (N,), got {e.shape}")
    if np.any(e < 0):
        raise ValueError("errors must be non-negative")
    ts = [float(t) for t in thresholds]
    if not all(t > 0 and math.isfinite(t) for t in ts):
        raise ValueError(f"thresholds must be positive and finite, got {list(thresholds)}")
    if e.size == 0:
        return {f"{t:g}": None for t in ts}
    e = np.sort(np.where(np.isnan(e), np.inf, e))
    recall = np.concatenate([[0.0], (np.arange(e.size) + 1) / e.size])
    e = np.concatenate([[0.0], e])
    out = {}
    for t in ts:
        last = int(np.searchsorted(e, t))
        r = np.concatenate([recall[:last], [recall[last - 1]]])
        x = np.concatenate([e[:last], [t]])
        out[f"{t:g}"] = float(np.trapezoid(r, x=x) / t)
    return out


@dataclass(frozen=True)
class PoseAlignmentOptions:
    """How ``align_and_compare_poses`` aligns the model to the reference.

    robust: fit the alignment by RANSAC (else Umeyama on every matched image). Default True.
    max_error: RANSAC inlier threshold on the aligned camera-centre distance, in reference units; None takes
        ``relative_max_error`` times the RMS distance of the matched reference centres from their centroid.
        Default None.
    relative_max_error: see max_error. Default 0.05.
    with_scale: estimate the scale (Sim(3)); False for a model in metric units (SE(3)). Default True.
    seed: RANSAC's seed (int, None or numpy Generator). Default 0.
    """

    robust: bool = True
    max_error: float | None = None
    relative_max_error: float = 0.05
    with_scale: bool = True
    seed: int | np.random.Generator | None = 0

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for name in ("robust", "with_scale"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        for name in ("max_error", "relative_max_error"):
            v = getattr(self, name)
            if v is None and name == "max_error":
                continue
            if not (isinstance(v, int | float | np.number) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        SimilarityOptions(max_error=1.0, seed=self.seed).check()


@dataclass(frozen=True, eq=False)
class PoseComparison:
    """The model's poses measured against the reference's, per reference image (sorted by name).

    names (K,): the reference's images; registered (K,) bool: also in the model; reference_from_model: the
    ``Sim3`` alignment (x_ref = s·R·x_model + t); inlier_mask (K,) bool: images whose aligned centre lies within
    the RANSAC threshold (all registered ones without ``robust``); rotation_errors_deg (K,) and center_errors (K,)
    (reference units): inf for images not in the model; median_rotation_error_deg, median_center_error,
    rms_center_error: over the registered images; alignment_rmse: RMS centre error of the inliers;
    unmatched_model_names: model images not in the reference; message: a summary in words.
    """

    names: tuple[str, ...]
    registered: np.ndarray
    reference_from_model: Sim3
    inlier_mask: np.ndarray
    rotation_errors_deg: np.ndarray
    center_errors: np.ndarray
    median_rotation_error_deg: float
    median_center_error: float
    rms_center_error: float
    alignment_rmse: float
    unmatched_model_names: tuple[str, ...]
    message: str

    @property
    def num_registered(self) -> int:
        return int(np.count_nonzero(self.registered))

    def rotation_auc(self, thresholds: Sequence[float] = DEFAULT_AUC_THRESHOLDS) -> dict[str, float | None]:
        """``pose_auc`` of the rotation errors (degrees), images missing from the model counting as failures."""
        return pose_auc(self.rotation_errors_deg, thresholds)


def _checked_poses(name: str, poses) -> dict[str, Rigid3]:
    if not isinstance(poses, Mapping):
        raise TypeError(f"{name} must be a mapping of image name to Rigid3, got {type(poses).__name__}")
    for key, pose in poses.items():
        if not isinstance(pose, Rigid3):
            raise TypeError(f"{name}[{key!r}] must be a Rigid3 (cam_from_world), got {type(pose).__name__}")
    return dict(poses)


def _align(src: np.ndarray, dst: np.ndarray, opts: PoseAlignmentOptions) -> SimilarityResult | Sim3:
    if not opts.robust:
        return umeyama(src, dst, opts.with_scale)
    radius = float(np.sqrt(np.mean(np.sum((dst - dst.mean(axis=0)) ** 2, axis=1))))
    threshold = opts.max_error if opts.max_error is not None else opts.relative_max_error * radius
    if not threshold > 0:
        raise DegenerateConfigurationError("the matched reference camera centres coincide")
    res = estimate_similarity(src, dst, SimilarityOptions(max_error=threshold, with_scale=opts.with_scale,
                                                          seed=opts.seed))
    if not res.success:
        raise DegenerateConfigurationError(f"no alignment of the camera centres: {res.message}")
    return res


def align_and_compare_poses(
    model: Mapping[str, Rigid3], reference: Mapping[str, Rigid3], options: PoseAlignmentOptions | None = None
) -> PoseComparison:
    """Align the model's camera centres to the reference's and measure every reference image's pose error.

    model, reference: image name -> cam_from_world ``Rigid3``. options: ``PoseAlignmentOptions`` (defaults when
    None). Returns a ``PoseComparison``. Raises DegenerateConfigurationError when fewer than 3 images are shared,
    their centres are collinear or coincident, or RANSAC finds no alignment; TypeError for poses that are not
    ``Rigid3``; ValueError for bad options.
    """
    opts = PoseAlignmentOptions() if options is None else options
    if not isinstance(opts, PoseAlignmentOptions):
        raise TypeError(f"options must be a PoseAlignmentOptions, got {type(opts).__name__}")
    opts.check()
    model, reference = _checked_poses("model", model), _checked_poses("reference", reference)
    names = tuple(sorted(reference))
    registered = np.array([n in model for n in names], dtype=bool)
    common = [n for n in names if n in model]
    if len(common) < 3:
        raise DegenerateConfigurationError(f"the model and the reference share {len(common)} images, need 3")
    c_model = np.array([model[n].inverse().translation for n in common])
    c_ref = np.array([reference[n].inverse().translation for n in common])
    fit = _align(c_model, c_ref, opts)
    T = fit if isinstance(fit, Sim3) else fit.transform
    rot = np.full(len(names), np.inf)
    cen = np.full(len(names), np.inf)
    # cam_from_ref = cam_from_model ∘ model_from_ref: its rotation is R_model · R_alignᵀ.
    R_aligned = np.array([model[n].rotation @ T.rotation.T for n in common])
    R_ref = np.array([reference[n].rotation for n in common])
    rot[registered] = np.degrees(np.atleast_1d(angle_between(R_ref, R_aligned)))
    cen[registered] = np.linalg.norm(T.apply(c_model) - c_ref, axis=1)
    inliers = np.zeros(len(names), dtype=bool)
    inliers[registered] = True if isinstance(fit, Sim3) else fit.inlier_mask
    k = int(np.count_nonzero(inliers))
    align_rmse = float(np.sqrt(np.mean(cen[inliers] ** 2)))
    med_rot, med_cen = float(np.median(rot[registered])), float(np.median(cen[registered]))
    return PoseComparison(
        names=names,
        registered=registered,
        reference_from_model=T,
        inlier_mask=inliers,
        rotation_errors_deg=rot,
        center_errors=cen,
        median_rotation_error_deg=med_rot,
        median_center_error=med_cen,
        rms_center_error=float(np.sqrt(np.mean(cen[registered] ** 2))),
        alignment_rmse=align_rmse,
        unmatched_model_names=tuple(sorted(set(model) - set(reference))),
        message=f"{len(common)} of {len(names)} reference images in the model, {k} alignment inliers; median "
        f"rotation error {med_rot:.3g}°, median centre error {med_cen:.3g}",
    )
