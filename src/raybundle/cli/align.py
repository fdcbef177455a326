"""``raybundle align``: align a model (points or camera poses) to a reference and report the errors."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    check_outputs,
    fail,
    positive_int,
    strict_report,
    write_json,
)


@dataclass
class AlignInput:
    """What a reader gives: points (N, 3) with colors (N, 3) uint8 or None, and/or poses name -> cam_from_world."""

    points: object = None
    colors: object = None
    poses: dict | None = None


def _read_ply(path: str) -> AlignInput:
    from raybundle.io.ply import read_ply

    cloud = read_ply(path)
    return AlignInput(points=cloud.points, colors=cloud.colors)


def _read_npy(path: str) -> AlignInput:
    from raybundle.io.xyz import read_npy_points

    return AlignInput(points=read_npy_points(path))


def _read_xyz(path: str) -> AlignInput:
    from raybundle.io.xyz import read_xyz

    return AlignInput(points=read_xyz(path))


def _read_poses(path: str) -> AlignInput:
    from raybundle.io.pose_txt import read_pose_txt

    return AlignInput(poses=read_pose_txt(path))


def _read_colmap(path: str) -> AlignInput:
    """A COLMAP sparse model folder: its registered images' poses and its points with colours."""
    import numpy as np

    from raybundle.io.colmap import read_model

    rec = read_model(path)
    poses = {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()}
    pts = list(rec.points.values())
    points = np.stack([q.xyz for q in pts]) if pts else np.zeros((0, 3))
    colors = np.stack([q.color for q in pts]) if pts else None
    return AlignInput(points=points, colors=colors, poses=poses)


def _read_middlebury(path: str) -> AlignInput:
    from raybundle.io.middlebury import read_middlebury_par

    return AlignInput(poses={name: cam.cam_from_world for name, cam in read_middlebury_par(path).items()})


# Input kinds by name: a reader (path -> AlignInput); SUFFIXES and _detect recognise them. Every other part of the
# command works on AlignInput.
INPUT_FORMATS: dict[str, Callable[[str], AlignInput]] = {
    "ply": _read_ply, "npy": _read_npy, "xyz": _read_xyz, "poses": _read_poses, "colmap": _read_colmap,
    "middlebury": _read_middlebury,
}  # fmt: skip
SUFFIXES = {".ply": "ply", ".npy": "npy", ".xyz": "xyz"}


def _detect(path: str) -> str | None:
    """The format of a path: by suffix, and for .txt by its first data line (8 fields, a name first: poses)."""
    if os.path.isdir(path):
        return "colmap"
    if path.lower().endswith("_par.txt"):
        return "middlebury"
    suffix = os.path.splitext(path)[1].lower()
    if suffix in SUFFIXES:
        return SUFFIXES[suffix]
    if suffix == ".txt" and os.path.isfile(path):
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                words = line.split("#", 1)[0].split()
                if words:
                    try:
                        float(words[0])
                    except ValueError:
                        return "poses" if len(words) == 8 else "xyz"
                    return "xyz"
        return "xyz"
    return None


def add_parser(sub) -> None:
    p = sub.add_parser("align", help="align a model (points or camera poses) to a reference",
                       description="Align MODEL to REFERENCE and report the errors. Point clouds (.ply, .npy (N, 3), "
                       ".txt/.xyz columns) are registered by ICP, or by Umeyama with --correspondences; camera-pose "
                       "files (lines 'NAME QW QX QY QZ TX TY TZ', cam_from_world as in COLMAP) by a robust Sim(3) of "
                       "the camera centres, with per-image rotation and centre errors.")
    p.add_argument("model", help="the model to move")
    p.add_argument("reference", help="the fixed reference")
    p.add_argument("--model-format", choices=sorted(INPUT_FORMATS), help="override the format found from the name")
    p.add_argument("--reference-format", choices=sorted(INPUT_FORMATS))
    p.add_argument("--icp", default="point_to_plane", choices=["point_to_plane", "point_to_point"])
    p.add_argument("--no-scale", action="store_true", help="rigid alignment (scale 1) instead of a similarity")
    p.add_argument("--correspondences", action="store_true",
                   help="points are row-aligned correspondences: fit by Umeyama instead of ICP")
    p.add_argument("--ransac-threshold", type=float, default=None,
                   help="inlier distance (reference units) for RANSAC: with --correspondences it turns RANSAC on; "
                   "for cameras it replaces the default 5%% of the reference rig's radius")
    p.add_argument("--init", default="identity", choices=["identity", "centroid"],
                   help="ICP start: identity, or centroids (and with scale the RMS radii) matched")
    p.add_argument("--trim", type=float, default=1.0, help="ICP: fraction of the closest pairs kept (overlap)")
    p.add_argument("--max-distance", type=float, default=math.inf, help="ICP: largest pair distance kept")
    p.add_argument("--max-iterations", type=positive_int, default=100, help="ICP iterations at most")
    p.add_argument("-o", "--output", help="write the aligned model points (or camera centres) here as PLY")
    p.add_argument("--report", help="write a JSON summary to this file")
    p.add_argument("--json", action="store_true", help="print the JSON summary on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_align)


def _load(flag: str, path: str, fmt: str | None) -> AlignInput:
    from raybundle.errors import InputError, MissingInputError

    if not os.path.exists(path):
        raise MissingInputError(path)
    fmt = fmt or _detect(path)
    if fmt is None:
        raise InputError(path, f"unknown {flag} format; name it with --{flag}-format ({', '.join(INPUT_FORMATS)})")
    return INPUT_FORMATS[fmt](path)


def _transform_json(T) -> dict:
    return {"scale": T.scale, "rotation": T.rotation.tolist(), "translation": T.translation.tolist(),
            "matrix": T.matrix().tolist()}


def _centroid_start(src, dst, with_scale: bool):
    """The Sim3 that matches the centroids (and with scale the RMS radii) of src (N, 3) and dst (M, 3)."""
    import numpy as np

    from raybundle.geometry.rigid import Sim3

    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    rs = float(np.sqrt(np.mean(np.sum((src - cs) ** 2, axis=1))))
    rd = float(np.sqrt(np.mean(np.sum((dst - cd) ** 2, axis=1))))
    s = rd / rs if with_scale and rs > 0 and rd > 0 else 1.0
    return Sim3(s, np.eye(3), cd - s * cs)


def _align_points(args, model: AlignInput, reference: AlignInput, say) -> tuple[dict, tuple]:
    import numpy as np

    from raybundle.errors import InputError
    from raybundle.registration.icp import ICPOptions, icp
    from raybundle.registration.umeyama import SimilarityOptions, estimate_similarity, umeyama

    src, dst, with_scale = model.points, reference.points, not args.no_scale
    say(f"{args.model}: {len(src)} points; {args.reference}: {len(dst)} points")
    report = {"model": args.model, "reference": args.reference, "kind": "points", "with_scale": with_scale}
    if args.correspondences:
        if len(src) != len(dst):
            raise InputError(args.model, f"--correspondences needs row-aligned points, but it has {len(src)} and "
                             f"{args.reference} has {len(dst)}")
        if args.ransac_threshold is None:
            T, mask = umeyama(src, dst, with_scale), np.ones(len(src), dtype=bool)
            report["method"] = "umeyama"
        else:
            res = estimate_similarity(src, dst, SimilarityOptions(args.ransac_threshold, with_scale=with_scale))
            if not res.success:
                return {**report, "failed": True, "message": res.message}, ()
            T, mask = res.transform, res.inlier_mask
            report.update(method="umeyama_ransac", ransac_iterations=res.iterations)
        d = np.linalg.norm(T.apply(src) - dst, axis=1)
        rms, median = float(np.sqrt(np.mean(d[mask] ** 2))), float(np.median(d[mask]))
        report.update(num_inliers=int(mask.sum()), rms=rms, median_error=median, max_error=float(d[mask].max()))
        say(f"{report['method']}: {int(mask.sum())} of {len(src)} correspondences used; RMS {rms:.6g}, median "
            f"{median:.6g}, max {float(d[mask].max()):.6g}")
    else:
        options = ICPOptions(method=args.icp, with_scale=with_scale, max_iterations=args.max_iterations,
                             max_correspondence_distance=args.max_distance, trim_fraction=args.trim)
        start = _centroid_start(src, dst, with_scale) if args.init == "centroid" else None
        res = icp(src, dst, start, options)
        T = res.transform
        report.update(method=f"icp_{args.icp}", iterations=res.iterations, converged=res.converged, rms=res.rmse,
                      fitness=res.fitness, rms_history=res.rmse_history, message=res.message)
        if res.iterations == 0:
            return {**report, "failed": True, "message": f"ICP made no step: {res.message}"}, ()
        say(f"ICP {args.icp}: {res.message}; RMS {res.rmse:.6g} over {res.fitness:.1%} of the model points")
        if not res.converged:
            say("warning: ICP did not converge; raise --max-iterations or start closer (--init centroid)")
    report["transform"] = _transform_json(T)
    _say_transform(say, T)
    return report, (T.apply(src), model.colors)


def _align_cameras(args, model: AlignInput, reference: AlignInput, say) -> tuple[dict, tuple]:
    import numpy as np

    from raybundle.registration.evaluate import PoseAlignmentOptions, align_and_compare_poses

    options = PoseAlignmentOptions(max_error=args.ransac_threshold, with_scale=not args.no_scale)
    cmp = align_and_compare_poses(model.poses, reference.poses, options)
    auc = cmp.rotation_auc()
    reg = cmp.registered
    say(f"{args.model}: {len(model.poses)} images; {args.reference}: {len(reference.poses)} images")
    say(cmp.message)
    say(f"RMS centre error {cmp.rms_center_error:.6g}; rotation AUC " + ", ".join(
        f"@{k}° {v:.3f}" for k, v in auc.items()))
    T = cmp.reference_from_model
    _say_transform(say, T)
    report = {
        "model": args.model, "reference": args.reference, "kind": "cameras", "with_scale": not args.no_scale,
        "num_reference_images": len(cmp.names), "num_registered": cmp.num_registered,
        "num_inliers": int(cmp.inlier_mask.sum()), "median_rotation_error_deg": cmp.median_rotation_error_deg,
        "median_center_error": cmp.median_center_error, "rms_center_error": cmp.rms_center_error,
        "alignment_rmse": cmp.alignment_rmse, "rotation_auc": auc, "transform": _transform_json(T),
        "images": {n: {"registered": bool(r), "inlier": bool(i), "rotation_error_deg": float(e) if r else None,
                       "center_error": float(c) if r else None}
                   for n, r, i, e, c in zip(cmp.names, reg, cmp.inlier_mask, cmp.rotation_errors_deg,
                                            cmp.center_errors, strict=True)},
        "unmatched_model_images": list(cmp.unmatched_model_names),
    }
    centres = np.array([model.poses[n].inverse().translation for n in sorted(model.poses)])
    return report, (T.apply(centres), None)


def _say_transform(say, T) -> None:
    import numpy as np

    from raybundle.geometry.rotation import matrix_to_rotvec

    angle = float(np.degrees(np.linalg.norm(matrix_to_rotvec(T.rotation))))
    say(f"reference_from_model: scale {T.scale:.6g}, rotation {angle:.4g}°, translation "
        f"[{', '.join(f'{v:.6g}' for v in T.translation)}]")


def run_align(args) -> int:
    from raybundle.errors import DegenerateConfigurationError, InputError

    if problem := check_outputs({"-o": args.output, "--report": args.report}):
        return fail(problem, EXIT_BAD_INPUT)
    if not 0.0 < args.trim <= 1.0:
        return fail(f"--trim must lie in (0, 1], got {args.trim}", EXIT_BAD_INPUT)
    if not args.max_distance > 0 or (args.ransac_threshold is not None and not args.ransac_threshold > 0):
        return fail("--max-distance and --ransac-threshold must be positive", EXIT_BAD_INPUT)
    try:
        model = _load("model", args.model, args.model_format)
        reference = _load("reference", args.reference, args.reference_format)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    say = (lambda *a, **k: None) if args.quiet or args.json else print
    try:
        if model.poses is not None and reference.poses is not None:
            report, aligned = _align_cameras(args, model, reference, say)
        elif model.points is not None and reference.points is not None:
            report, aligned = _align_points(args, model, reference, say)
        else:
            kinds = ["camera poses" if x.poses is not None else "points" for x in (model, reference)]
            return fail(f"{args.model} holds {kinds[0]} but {args.reference} holds {kinds[1]}: cannot align them",
                        EXIT_BAD_INPUT)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    except (DegenerateConfigurationError, ValueError) as exc:  # e.g. collinear cameras, too few points
        return fail(f"{args.model} -> {args.reference}: {exc}", EXIT_BAD_INPUT)
    if report.get("failed"):
        return fail(f"{args.model} -> {args.reference}: {report['message']}", EXIT_FAILURE)
    from raybundle.io.ply import write_ply
    from raybundle.io.transaction import OutputFiles

    try:
        with OutputFiles({"-o": args.output, "--report": args.report}) as out:
            if args.report:
                write_json(out.path("--report"), report)
            if args.output:
                write_ply(out.path("-o"), *aligned)
            out.commit()
    except (OSError, InputError) as exc:
        return fail(f"could not write the results: {exc}", EXIT_FAILURE)
    for path in (args.report, args.output):
        if path:
            say(f"wrote {path}")
    if args.json:
        print(json.dumps(strict_report(report), indent=2))
    return EXIT_OK
