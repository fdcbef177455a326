"""``raybundle warmup``: compile the numba kernels into numba's cache ahead of their first use."""

from __future__ import annotations

import json
import os

from raybundle.cli._common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, fail, message_channel, positive_int


def add_parser(sub) -> None:
    p = sub.add_parser("warmup", help="compile the numba kernels ahead of their first use",
                       description="Compile raybundle's numba kernels into numba's cache (__pycache__ beside the "
                                   "sources), several processes at once. Stale kernels only; later runs load them "
                                   "in milliseconds. `raybundle sfm` does this by itself for the kernels it needs.")
    p.add_argument("what", nargs="*", default=["all"],
                   help="all (default), sfm, ba, mvs, or kernel groups: fundamental, essential, homography, refine, "
                        "p3p, bundle, bundle-parallel, cholesky, dense")
    p.add_argument("--jobs", type=positive_int, default=None, help="processes (default: all cores)")
    p.add_argument("--force", action="store_true", help="compile (load) even what the cache already holds")
    p.add_argument("--json", action="store_true", help="print a JSON summary on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_warmup)


def run_warmup(args) -> int:
    from raybundle._warmup import compile_kernels

    say = message_channel(args.quiet or args.json)
    try:
        report = compile_kernels(args.what, jobs=args.jobs or os.cpu_count() or 1, force=args.force, say=say)
    except ValueError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    if report.compiled:
        say(f"compiled {len(report.compiled)} group(s) in {report.wall_seconds:.1f} s")
    else:
        say("every kernel is in the cache already")
    if args.json:
        print(json.dumps({"compiled": report.compiled, "cpu_seconds": report.seconds,
                          "wall_seconds": report.wall_seconds, "errors": report.errors}, indent=2))
    return EXIT_FAILURE if report.errors else EXIT_OK
