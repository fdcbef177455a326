"""``raybundle triangulate``: known cameras and images in, the same cameras with triangulated points out."""

from __future__ import annotations

import json
import os

from raybundle.cli._common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, fail, message_channel, positive_int, write_json


def add_parser(sub) -> None:
    p = sub.add_parser("triangulate", help="triangulate points for fixed, known cameras (COLMAP's point_triangulator)",
                       description="Match the images of a model whose cameras are known and triangulate points, "
                                   "keeping the cameras fixed. MODEL is a COLMAP sparse model folder, a Middlebury "
                                   "*_par.txt file or a folder of Strecha *.camera files. Writes OUTPUT/ as a COLMAP "
                                   "model (binary and text), OUTPUT/points.ply and OUTPUT/report.json.")
    p.add_argument("model", help="COLMAP model folder, Middlebury *_par.txt, or folder of Strecha .camera files")
    p.add_argument("--images", required=True, help="folder of the model's images")
    p.add_argument("-o", "--output", required=True, help="output model folder")
    p.add_argument("--max-features", type=positive_int, default=8192, help="SIFT keypoints per image")
    p.add_argument("--max-image-size", type=positive_int, default=3200, metavar="N",
                   help="detect features on a copy at most N px wide or high")
    p.add_argument("--threads", type=positive_int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--json", action="store_true", help="print the report on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_triangulate)


def _load_model(path: str, images: str):
    """The known-camera model named by ``path`` (COLMAP folder, Middlebury file or Strecha folder)."""
    from raybundle.io.colmap import read_model
    from raybundle.io.images import read_image
    from raybundle.io.known_cameras import model_from_middlebury, model_from_strecha

    if os.path.isfile(path):
        from raybundle.io.middlebury import read_middlebury_par

        names = sorted(read_middlebury_par(path))
        first = read_image(os.path.join(images, names[0]))
        return model_from_middlebury(path, first.shape[1], first.shape[0])
    if os.path.isdir(path) and any(n.endswith(".camera") for n in os.listdir(path)):
        return model_from_strecha(path)
    return read_model(path)


def run_triangulate(args) -> int:
    import dataclasses
    import sys

    from raybundle.errors import InputError
    from raybundle.features.detect import FeatureOptions
    from raybundle.features.extract import extract_features
    from raybundle.io.colmap import write_model
    from raybundle.io.ply import write_ply
    from raybundle.progress import Progress
    from raybundle.sfm.known_poses import triangulate_known_poses

    say = message_channel(args.quiet or args.json)
    if not os.path.isdir(args.images):
        return fail(f"--images {args.images}: no such folder", EXIT_BAD_INPUT)
    try:
        rec = _load_model(args.model, args.images)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    ids = rec.registered_image_ids()
    if len(ids) < 2:
        return fail(f"{args.model}: the model has {len(ids)} posed image(s); need at least two", EXIT_BAD_INPUT)
    paths = [os.path.join(args.images, rec.images[i].name) for i in ids]
    missing = [p for p in paths if not os.path.isfile(p)]
    for p in missing:
        say(f"warning: {p}: no such file; the image is left out")
    options = dataclasses.replace(FeatureOptions(), max_num_features=args.max_features,
                                  max_image_size=args.max_image_size)
    quiet = args.quiet or args.json
    with Progress(len(paths) - len(missing), "features", enabled=not quiet, stream=sys.stderr) as bar:
        features = extract_features([p for p in paths if p not in missing], options,
                                    num_workers=args.threads or os.cpu_count() or 1, progress=bar)
    for path, message in features.failed.items():
        say(f"warning: {path}: {message}; the image is left out")
    read = {os.path.abspath(p) for p in features.paths}
    used = [i for i, p in zip(ids, paths, strict=True) if os.path.abspath(p) in read]
    if len(used) < 2:
        return fail(f"{args.images}: only {len(used)} of the model's images could be read; need two", EXIT_BAD_INPUT)
    for iid in ids:
        if iid not in used:
            rec.images[iid].cam_from_world = None  # left out of the written model
    with Progress(0, "matching", enabled=not quiet, stream=sys.stderr) as bar:
        summary = triangulate_known_poses(rec, features, used, progress=bar)
    out = summary.reconstruction
    say(f"{summary.pairs_matched} pairs, {summary.matches_kept} epipolar-consistent matches, {summary.points} points")
    try:
        os.makedirs(args.output, exist_ok=True)
        write_model(out, args.output, binary=True)
        write_model(out, args.output, binary=False)
        if out.points:
            import numpy as np

            write_ply(os.path.join(args.output, "points.ply"), np.stack([p.xyz for p in out.points.values()]))
        report = {"model": args.model, "images": len(used), "left_out": sorted(set(missing) | set(features.failed)),
                  "pairs_matched": summary.pairs_matched, "matches_kept": summary.matches_kept,
                  "tracks": summary.tracks, "points": summary.points,
                  "mean_reprojection_error_px": out.mean_reprojection_error}
        write_json(os.path.join(args.output, "report.json"), report, say)
    except (OSError, ValueError) as exc:
        return fail(f"could not write {args.output}: {exc}", EXIT_FAILURE)
    if args.json:
        print(json.dumps(report, indent=2))
    if not out.points:
        return fail("no point could be triangulated: no match agrees with the known cameras", EXIT_FAILURE)
    return EXIT_OK
