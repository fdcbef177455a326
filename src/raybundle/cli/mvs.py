"""``raybundle mvs``: a sparse model and its images in, a dense workspace (depth maps, fused cloud) out."""

from __future__ import annotations

import json
import os
import sys

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    fail,
    message_channel,
    nonnegative_float,
    positive_int,
    write_json,
)


def add_parser(sub) -> None:
    p = sub.add_parser("mvs", help="dense multi-view stereo (PatchMatch depth maps and fusion) on the CPU",
                       description="Undistort the images of a sparse model, compute a depth and normal map per image "
                                   "(PatchMatch, photometric then geometric pass) and fuse them. Writes DENSE_DIR in "
                                   "COLMAP's layout (images/, sparse/, stereo/, fused.ply, fused.ply.vis), "
                                   "DENSE_DIR/depth_overview.png and DENSE_DIR/report.json. A second run on the "
                                   "same DENSE_DIR keeps the depth maps already finished.")
    p.add_argument("sparse", metavar="SPARSE_DIR",
                   help="folder of a COLMAP sparse model (cameras, images, points3D; .bin or .txt)")
    p.add_argument("--images", required=True, metavar="IMAGES_DIR", help="folder of the model's images")
    p.add_argument("-o", "--output", required=True, metavar="DENSE_DIR", help="dense workspace folder")
    add_dense_arguments(p)
    p.add_argument("--json", action="store_true", help="print the report on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_mvs)


def add_dense_arguments(p) -> None:
    """The options of the dense stage (shared with ``sfm --dense``)."""
    p.add_argument("--max-image-size", type=positive_int, default=None, metavar="N",
                   help="shrink images so that neither side exceeds N px (default: full size)")
    p.add_argument("--num-sources", type=positive_int, default=None, metavar="K",
                   help="source views per image (default 6)")
    p.add_argument("--geom-consistency", action=argparse_boolean(), default=True,
                   help="run the geometric-consistency pass (default; --no-geom-consistency skips it)")
    p.add_argument("--window-radius", type=positive_int, default=None, help="NCC window radius in px (default 5)")
    p.add_argument("--iterations", type=positive_int, default=None,
                   help="photometric iterations (default 5; at half resolution with --multi-scale)")
    p.add_argument("--multi-scale", action=argparse_boolean(), default=True,
                   help="solve at half resolution first, then one full-resolution iteration from there (default; "
                        "--no-multi-scale runs every iteration at full resolution)")
    p.add_argument("--geom-iterations", type=positive_int, default=None,
                   help="iterations of the geometric-consistency pass (default 1)")
    p.add_argument("--min-consistent", type=positive_int, default=None, metavar="N",
                   help="sources that must agree with a pixel's depth for it to be kept (default: half the sources, "
                        "between 2 and 3; COLMAP's is 2)")
    p.add_argument("--min-local-texture", type=nonnegative_float, default=None, metavar="STD",
                   help="least intensity standard deviation (in [0, 1]) of a pixel's 3x3 neighbourhood for it to keep "
                        "its depth in the fused maps (default 0.01; 0 keeps every pixel)")
    p.add_argument("--threads", type=positive_int, default=None, help="numba threads (default: all cores)")
    p.add_argument("--no-pictures", action="store_true", help="do not write the depth pictures")


def default_dense_args(**given):
    """The dense options as ``add_dense_arguments`` defaults them, with ``given`` replacing some (for
    ``sfm --dense``, whose parser does not carry them)."""
    import argparse

    values = {"max_image_size": None, "num_sources": None, "geom_consistency": True, "window_radius": None,
              "iterations": None, "multi_scale": True,
              "geom_iterations": None, "min_consistent": None, "min_local_texture": None,
              "threads": None, "no_pictures": False, "quiet": False,
              "json": False}
    values.update(given)
    return argparse.Namespace(**values)


def argparse_boolean():
    import argparse

    return argparse.BooleanOptionalAction


def mvs_options(args):
    """The ``MvsOptions`` of parsed arguments; ValueError for bad values."""
    import dataclasses

    from raybundle.dense.pipeline import MvsOptions

    options = MvsOptions()
    options.undistort.max_image_size = args.max_image_size
    pm = options.patch_match
    if args.num_sources:
        pm.view_selection = dataclasses.replace(pm.view_selection, num_sources=args.num_sources)
    if args.window_radius:
        pm.window_radius = args.window_radius
        pm.window_step = min(pm.window_step, args.window_radius)
    if args.iterations:
        pm.num_iterations = args.iterations
    if args.geom_iterations:
        pm.geom_iterations = args.geom_iterations
    if args.min_consistent:
        pm.filter_min_num_consistent = args.min_consistent
    if args.min_local_texture is not None:
        pm.min_local_texture = args.min_local_texture
    pm.geom_consistency = bool(args.geom_consistency)
    pm.multi_scale = bool(args.multi_scale)
    if not pm.geom_consistency:
        options.fusion.input_type = "photometric"
    options.pictures = not args.no_pictures
    options.check()
    return options


def run_dense(rec, images: str, output: str, args, say) -> tuple[int, dict | None]:
    """Run the dense stage and write its report; (exit code, report or None). Shared with ``sfm --dense``."""
    from raybundle._threads import thread_limits
    from raybundle.dense.pipeline import reconstruct_dense
    from raybundle.errors import InputError
    from raybundle.progress import Progress

    try:
        options = mvs_options(args)
    except ValueError as exc:
        return fail(str(exc), EXIT_BAD_INPUT), None
    if not os.path.isdir(images):
        return fail(f"--images {images}: no such folder", EXIT_BAD_INPUT), None
    try:
        os.makedirs(output, exist_ok=True)
    except OSError as exc:
        return fail(f"-o {output}: cannot create it ({exc.strerror or exc})", EXIT_BAD_INPUT), None
    from raybundle.io.transaction import RunTransaction

    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    say(f"dense: {rec.num_registered_images} images, {rec.num_points} sparse points -> {output}")
    try:
        # The workspace is written in place, so that an interrupted run keeps its finished depth maps (and the next
        # resumes from them); the transaction locks the folder against a second run and puts report.json in place
        # only when everything is done.
        with RunTransaction(output, keep=_WORKSPACE_ENTRIES) as txn:
            with thread_limits(numba_threads=args.threads), \
                    Progress(0, "depth maps", enabled=not quiet, stream=sys.stderr) as bar:
                result = reconstruct_dense(rec, images, output, options, bar)
            report = result.report()
            code = _finish(result, report, txn, say)
            if code == EXIT_OK:
                txn.commit()
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT), None
    except OSError as exc:
        return fail(f"could not write the dense workspace: {exc}", EXIT_FAILURE), None
    if code == EXIT_OK:
        say(f"wrote {os.path.join(output, 'report.json')}")
    return code, report


# What ``reconstruct_dense`` writes in place: kept by the run transaction, which stages only report.json.
_WORKSPACE_ENTRIES = ("images", "sparse", "stereo", "fused.ply", "fused.ply.vis", "depth_overview.png")


def _finish(result, report: dict, txn, say) -> int:
    skipped = {n: s["skipped"] for n, s in report["images"].items() if s.get("skipped")}
    for name, why in skipped.items():
        say(f"skipped {name}: {why}")
    secs = report["seconds"]
    say("seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in secs.items()))
    say(f"fused {result.fusion.num_points} points -> {result.fusion.ply_path}")
    if result.fusion.num_points == 0:
        return fail("fusion produced no points: no depth map agreed with another", EXIT_FAILURE)
    write_json(txn.path("report.json"), report)
    return EXIT_OK


def run_mvs(args) -> int:
    from raybundle.errors import InputError
    from raybundle.io.colmap import read_model

    say = message_channel(args.quiet or args.json)
    try:
        rec = read_model(args.sparse)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    if not rec.points:
        return fail(f"{args.sparse}: the sparse model has no points; depth ranges and source views need them (run "
                    f"`raybundle triangulate` first)", EXIT_BAD_INPUT)
    code, report = run_dense(rec, args.images, args.output, args, say)
    if args.json and report is not None:
        print(json.dumps(report, indent=2))
    return code
