"""``raybundle calibrate``: calibrate a camera from chessboard images."""

from __future__ import annotations

import json
import sys

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    check_outputs,
    fail,
    positive_float,
    strict_report,
    write_json,
)


def _board(text: str):
    import argparse

    cols, sep, rows = text.lower().partition("x")
    try:
        pattern = (int(cols), int(rows))
    except ValueError:
        pattern = None
    if not sep or pattern is None or min(pattern) < 2:
        raise argparse.ArgumentTypeError(f"expected COLUMNSxROWS of inner corners such as 9x6, got {text!r}")
    return pattern



def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="calibrate a camera from chessboard images",
                       description="Calibrate one OPENCV camera (fx, fy, cx, cy, k1, k2, p1, p2) from images of a "
                                   "planar chessboard: Zhang's closed form, then bundle adjustment.")
    p.add_argument("images", nargs="+", help="image files showing the board")
    p.add_argument("--board", type=_board, default=(9, 6), help="inner corners per row x per column (default 9x6)")
    p.add_argument("--square", type=positive_float, default=1.0,
                   help="side of one square, in the unit wanted for the poses (default 1)")
    p.add_argument("--fix", default="",
                   help="comma-separated parameters held at their start value, e.g. p1,p2 (start values are 0 for "
                        "the distortion)")
    p.add_argument("-o", "--output", help="write the camera (JSON) here")
    p.add_argument("--report", help="write the full JSON report (camera, per-view errors, solver) to this file")
    p.add_argument("--json", action="store_true", help="print the JSON report on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors and skipped images")
    p.set_defaults(run=run_calibrate)


def colmap_camera_line(camera, camera_id: int = 1) -> str:
    """``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`` as in COLMAP's cameras.txt: COLMAP puts the centre of the
    top-left pixel at (0.5, 0.5), raybundle (like OpenCV) at (0, 0), so cx and cy gain 0.5."""
    params = camera.params.copy()
    params[2:4] += 0.5
    return " ".join([str(camera_id), camera.model, str(camera.width), str(camera.height),
                     *(f"{v:.10g}" for v in params)])


def run_calibrate(args) -> int:
    import os

    import numpy as np

    from raybundle.calibration import CalibrationOptions, board_points, calibrate_camera, detect_chessboard
    from raybundle.calibration.calibrate import PARAM_NAMES
    from raybundle.errors import InputError
    from raybundle.io.images import read_image
    from raybundle.io.transaction import OutputFiles

    say = (lambda *a, **k: None) if args.quiet or args.json else print
    fixed = tuple(name.strip() for name in args.fix.split(",") if name.strip())
    options = CalibrationOptions(fixed_params=fixed)
    try:
        options.check()
    except ValueError as exc:
        return fail(f"--fix: {exc}", EXIT_BAD_INPUT)
    if problem_with_path := check_outputs({"-o": args.output, "--report": args.report}):
        return fail(problem_with_path, EXIT_BAD_INPUT)

    def skip(path: str, why: str) -> None:
        skipped.append({"image": path, "reason": why})
        print(f"raybundle: skipping {path}: {why}", file=sys.stderr)

    corners, used, skipped, size = [], [], [], None
    cols, rows = args.board
    for k, path in enumerate(args.images, 1):
        try:
            image = read_image(path)
        except InputError as exc:
            skip(path, exc.what)
            continue
        shape = (image.shape[1], image.shape[0])
        if size is not None and shape != size:
            skip(path, f"its size {shape[0]}x{shape[1]} differs from the first image's {size[0]}x{size[1]}")
            continue
        found = detect_chessboard(image, args.board)
        if found is None:
            skip(path, f"no {cols}x{rows} chessboard found")
            continue
        size = shape
        corners.append(found)
        used.append(path)
        say(f"[{k}/{len(args.images)}] {os.path.basename(path)}: board found", flush=True)
    if len(corners) < 3:
        return fail(f"only {len(corners)} of {len(args.images)} images show a {cols}x{rows} board; "
                    "calibration needs at least 3", EXIT_BAD_INPUT)
    try:
        result = calibrate_camera(corners, board_points(args.board, args.square), size, options)
    except RuntimeError as exc:
        return fail(str(exc), EXIT_FAILURE)
    except ValueError as exc:  # degenerate views (boards parallel to each other, ...)
        return fail(f"the board views do not determine the camera: {exc}", EXIT_BAD_INPUT)
    cam = result.camera
    camera = {
        "model": cam.model,
        "param_names": list(PARAM_NAMES),
        "params": [float(v) for v in cam.params],
        "width": cam.width,
        "height": cam.height,
        "rms_px": result.rms,
        "per_view_rms_px": {path: float(e) for path, e in zip(used, result.per_view_rms, strict=True)},
        "std": result.std,
        "pixel_convention": "centre of the top-left pixel at (0, 0), as in OpenCV",
        "colmap_camera_line": colmap_camera_line(cam),
    }
    report = {
        **camera,
        "board": [cols, rows],
        "square": args.square,
        "fixed_params": list(fixed),
        "num_views": len(used),
        "images_used": used,
        "images_skipped": skipped,
        "initial_K": result.initial_K.tolist(),
        "cam_from_board": [{"rotation": p.rotation.tolist(), "translation": p.translation.tolist()}
                           for p in result.cam_from_board],
        "solver": {k: v for k, v in result.summary.to_dict().items() if k != "iterations"},
    }
    say(f"calibrated from {len(used)} of {len(args.images)} images ({cols}x{rows} board, square {args.square:g})")
    for name, value in zip(PARAM_NAMES, cam.params, strict=True):
        say(f"  {name:3s} {value:14.6f}  ± {result.std[name]:.6f}")
    say(f"RMS reprojection error {result.rms:.4f} px (per view {np.min(result.per_view_rms):.4f} – "
        f"{np.max(result.per_view_rms):.4f})")
    worst = int(np.argmax(result.per_view_rms))
    say(f"worst view: {used[worst]} ({result.per_view_rms[worst]:.4f} px)")
    say("COLMAP camera line (COLMAP's pixel centres are at +0.5, so its cx, cy = ours + 0.5):")
    say(f"  {camera['colmap_camera_line']}")
    try:
        with OutputFiles({"-o": args.output, "--report": args.report}) as out:
            if args.output:
                write_json(out.path("-o"), camera)
            if args.report:
                write_json(out.path("--report"), report)
            out.commit()
    except (OSError, InputError) as exc:
        return fail(f"could not write the results: {exc}", EXIT_FAILURE)
    for path in (args.output, args.report):
        if path:
            say(f"wrote {path}")
    if args.json:
        print(json.dumps(strict_report(report), indent=2))
    return EXIT_OK
