"""``raybundle report``: one self-contained HTML page of everything a run folder holds."""

from __future__ import annotations

import os

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    fail,
    message_channel,
    positive_int,
    prepare_output,
)


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="an offline HTML report of a run folder (sfm, ba, calibrate, mvs, mesh, nerf)",
                       description="Read what raybundle wrote in OUT_DIR (report.json, sparse/0/, a ba or calibrate "
                                   "--report JSON, dense/fused.ply, mesh.ply, a NeRF report) and write one HTML "
                                   "file that opens offline: the summary, an interactive 3-D view, the match "
                                   "graph, histograms, bundle-adjustment convergence and a table of the images. "
                                   "Sections whose outputs are absent are marked missing.")
    p.add_argument("run_dir", metavar="OUT_DIR", help="the output folder of a raybundle run")
    p.add_argument("-o", "--output", help="the HTML file to write (default OUT_DIR/report.html)")
    p.add_argument("--max-points", type=positive_int, default=200_000,
                   help="sparse points drawn in the 3-D view, a uniform sample above it (default 200000)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_report)


def run_report(args) -> int:
    from raybundle.errors import InputError
    from raybundle.io.transaction import OutputFiles
    from raybundle.report import ReportOptions, write_report

    say = message_channel(args.quiet)
    output = args.output or os.path.join(args.run_dir, "report.html")
    if not os.path.isdir(args.run_dir):
        return fail(f"{args.run_dir}: no such folder (expected the output folder of a raybundle run)",
                    EXIT_BAD_INPUT)
    if problem := prepare_output("-o", output):
        return fail(problem, EXIT_BAD_INPUT)
    try:
        # Staged beside the target and renamed into place: a reader never sees half a page.
        with OutputFiles({"-o": output}) as files:
            summary = write_report(args.run_dir, files.path("-o"), ReportOptions(max_points=args.max_points))
            files.commit()
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    except ImportError as exc:
        return fail(f"the report needs plotly: {exc} (pip install 'raybundle[report]')", EXIT_FAILURE)
    except OSError as exc:
        return fail(f"could not write {output}: {exc}", EXIT_FAILURE)
    for section, state in summary.missing.items():
        say(f"section {section}: {state}")
    say(f"wrote {output} ({summary.size_bytes / 1e6:.1f} MB, {summary.points_shown:,} points shown, "
        f"{summary.seconds:.1f} s)")
    return EXIT_OK
