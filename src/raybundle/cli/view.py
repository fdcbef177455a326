"""``raybundle view``: a live 3-D viewer of a run folder in the browser (viser)."""

from __future__ import annotations

from raybundle.cli._common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, fail, message_channel, positive_int


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="a live 3-D viewer of a run folder in the browser (viser)",
                       description="Serve the cameras (frusta textured with their images), the points, the dense "
                                   "cloud and the mesh of OUT_DIR on a local web page; click a camera to see its "
                                   "image. Prints the URL; Ctrl-C stops it.")
    p.add_argument("run_dir", metavar="OUT_DIR", help="the output folder of a raybundle run")
    p.add_argument("--port", type=positive_int, default=8080, help="port to listen on (default 8080)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--max-points", type=positive_int, default=1_000_000, help="sparse points shown (default 1M)")
    p.set_defaults(run=run_view)


def run_view(args) -> int:
    import os
    import sys
    import time

    from raybundle.errors import InputError

    say = message_channel(False)
    if not os.path.isdir(args.run_dir):
        return fail(f"{args.run_dir}: no such folder (expected the output folder of a raybundle run)",
                    EXIT_BAD_INPUT)
    try:
        from raybundle.viewer import ViewerOptions, start_viewer

        viewer = start_viewer(args.run_dir, port=args.port, host=args.host,
                              options=ViewerOptions(max_points=args.max_points))
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    except ImportError as exc:
        return fail(f"the viewer needs viser: {exc} (pip install 'raybundle[viewer]')", EXIT_FAILURE)
    except OSError as exc:
        return fail(f"--port {args.port}: cannot listen there ({exc.strerror or exc})", EXIT_BAD_INPUT)
    say(f"viewer: {len(viewer.frusta)} cameras at {viewer.url} (Ctrl-C stops it)")
    sys.stdout.flush()
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    say("viewer stopped")
    return EXIT_OK
