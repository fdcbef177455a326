"""``raybundle factorize``: affine shape and motion from a measurement matrix (Tomasi–Kanade)."""

from __future__ import annotations

import json
import os

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    fail,
    positive_int,
    strict_report,
    write_json,
)


def add_parser(sub) -> None:
    p = sub.add_parser("factorize", help="orthographic shape and motion by factorization of tracked points",
                       description="Tomasi–Kanade factorization of a measurement matrix (.mat with Xs/Ys, .npy or "
                                   ".txt). Writes OUT/shape.ply, OUT/motion.json and OUT/shape.png. Tracks with "
                                   "missing entries (NaN) use the iterative (ALS) variant.")
    p.add_argument("tracks", help="measurement matrix: .mat (Xs, Ys: frames × points), .npy or .txt (2F × P)")
    p.add_argument("-o", "--output", required=True, help="output folder (created if needed)")
    p.add_argument("--camera", default="orthographic", choices=["orthographic", "scaled_orthographic"])
    p.add_argument("--missing", action="store_true",
                   help="use the iterative missing-data variant even for complete tracks (automatic with NaNs)")
    p.add_argument("--max-iterations", type=positive_int, default=500, help="ALS sweeps of the missing-data variant")
    p.add_argument("--json", action="store_true", help="print the JSON summary (motion.json) on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_factorize)


def run_factorize(args) -> int:
    from raybundle.errors import InputError
    from raybundle.io.tracks import read_tracks
    from raybundle.io.transaction import RunTransaction

    try:
        tracks = read_tracks(args.tracks)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    try:
        with RunTransaction(args.output, keep=()) as txn:
            return _run_locked(args, tracks, txn)
    except InputError as exc:
        return fail(f"-o {exc}", EXIT_BAD_INPUT)


# Above this fraction of missing measurements the residual on the observed entries says little about the error.
MOSTLY_MISSING = 0.5


def _held_out_error(tracks, options, fraction: float = 0.1, seed: int = 0) -> float | None:
    """RMS 2D error (px) at observed entries left out of the fit: a tenth of the observations whose point and frame
    keep enough others; None when none can be spared or the reduced fit fails."""
    import numpy as np

    from raybundle.factorization import MIN_POINTS, factorize_missing

    mask = np.asarray(tracks.mask, bool)
    rng = np.random.default_rng(seed)
    held = np.zeros_like(mask)
    per_point, per_frame = mask.sum(axis=0), mask.sum(axis=1)
    for f, p in rng.permutation(np.argwhere(mask))[: max(1, int(fraction * mask.sum()))]:
        if per_point[p] > 2 and per_frame[f] > MIN_POINTS:
            held[f, p] = True
            per_point[p] -= 1
            per_frame[f] -= 1
    if not held.any():
        return None
    try:
        fit = factorize_missing(tracks.w, mask & ~held, options)
    except ValueError:
        return None
    err = (tracks.w - fit.reproject()).reshape(2, *mask.shape)
    value = float(np.sqrt(np.mean(np.sum(err[:, held] ** 2, axis=0))))
    return value if np.isfinite(value) else None


def _run_locked(args, tracks, txn) -> int:
    import numpy as np

    from raybundle.factorization import FactorizationOptions, factorize, factorize_missing
    from raybundle.io.ply import write_ply
    from raybundle.report.figures import plot_point_views

    out = args.output
    say = (lambda *a, **k: None) if args.quiet or args.json else print
    iterative = args.missing or not tracks.complete
    say(f"{args.tracks}: {tracks.num_frames} frames, {tracks.num_points} points, "
        f"{int(tracks.mask.sum())} observations ({100 * (1 - tracks.mask.mean()):.1f}% missing)")
    options = FactorizationOptions(camera=args.camera, max_num_iterations=args.max_iterations)
    try:
        res = factorize_missing(tracks.w, tracks.mask, options) if iterative else factorize(tracks.w, options)
    except ValueError as exc:
        return fail(f"{args.tracks}: {exc}", EXIT_BAD_INPUT)
    if not np.all(np.isfinite(res.shape)):
        return fail("the factorization produced non-finite points", EXIT_FAILURE)
    missing = 1.0 - float(tracks.mask.mean())
    estimated = _held_out_error(tracks, options) if missing > MOSTLY_MISSING else None
    if missing > MOSTLY_MISSING:
        import sys

        what = f"{estimated:.3g} px" if estimated is not None else "unknown (too few observations to hold out)"
        print(f"raybundle: warning: {args.tracks}: {100 * missing:.0f}% of the measurements are missing; the fit "
              f"is weakly constrained: its residual RMS {res.residual_rms_px:.3g} px on the observed entries is "
              f"optimistic, the error on held-out entries is {what}", file=sys.stderr)
    report = {
        "input": args.tracks,
        "method": "als" if iterative else "svd",
        "camera": args.camera,
        "num_frames": res.num_frames,
        "num_points": res.num_points,
        "num_observations": int(tracks.mask.sum()),
        "residual_rms_px": res.residual_rms_px,
        "missing_fraction": missing,
        "estimated_error_px": estimated,
        "singular_values": res.singular_values.tolist(),
        "used_pd_fallback": res.used_pd_fallback,
        "iterations": res.iterations,
        "converged": res.converged,
        "frames": [{"i": res.rows_i[f].tolist(), "j": res.rows_j[f].tolist(),
                    "translation": res.translation[f].tolist(), "scale": float(res.scales[f])}
                   for f in range(res.num_frames)],
    }
    try:
        write_ply(txn.path("shape.ply"), res.shape)
        write_json(txn.path("motion.json"), report)
        plot_point_views(txn.path("shape.png"), res.shape,
                     f"{os.path.basename(args.tracks)}: {res.num_points} points, {res.num_frames} frames, "
                     f"residual RMS {res.residual_rms_px:.3f} px")
        txn.commit()
    except OSError as exc:
        return fail(f"could not write the results: {exc}", EXIT_FAILURE)
    notes = [n for n, on in (("metric upgrade clipped L to positive definite", res.used_pd_fallback),
                             (f"ALS did not converge in {res.iterations} sweeps", not res.converged)) if on]
    say(f"{'ALS' if iterative else 'SVD'} factorization ({args.camera}): residual RMS {res.residual_rms_px:.4f} px"
        + (f", {res.iterations} sweeps" if iterative else "") + "".join(f"; {n}" for n in notes))
    say(f"singular values: {', '.join(f'{s:.6g}' for s in res.singular_values[:5])}")
    say(f"wrote {out}/shape.ply, motion.json, shape.png")
    if args.json:
        print(json.dumps(strict_report(report), indent=2))
    return EXIT_OK
