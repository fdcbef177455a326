"""``raybundle sfm``: a folder of photographs (or the seed's matching files) in, sparse models out."""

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
    nonnegative_int,
    positive_float,
    positive_int,
    strict_report,
    write_json,
)
from raybundle.cli.mesh import add_mesh_arguments, mesh_stage

PRESET_NAMES = ("fast", "default", "accurate")  # raybundle.sfm.pipeline.PRESETS, without importing it for --help
MATCHER_NAMES = ("exhaustive", "sequential", "retrieval", "retrieval+sequential")  # pipeline.MATCHERS, likewise


def add_parser(sub) -> None:
    p = sub.add_parser("sfm", help="incremental structure from motion on a folder of images",
                       description="Recover cameras and a sparse 3D model from a folder of photographs. Writes "
                                   "OUTPUT/sparse/N/ (COLMAP binary and text), OUTPUT/points.ply, "
                                   "OUTPUT/reconstruction.png, OUTPUT/report.json and OUTPUT/report.html.")
    p.add_argument("images", help="folder of images (.jpg, .png, ...)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--camera-model", default=None,
                   help="SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL (default), RADIAL or OPENCV")
    p.add_argument("--calibration", help="file with a known K (3 rows of 3 numbers); held fixed unless "
                                         "--refine-calibration")
    p.add_argument("--calibration-size", type=positive_int, nargs=2, metavar=("W", "H"),
                   help="the image size the --calibration K was made for; it is rescaled to the images' size")
    p.add_argument("--refine-calibration", action="store_true", help="refine the --calibration K in BA")
    p.add_argument("--matcher", default="exhaustive", choices=MATCHER_NAMES,
                   help="pairs to match: every pair (exhaustive, default), each image with its next --overlap "
                        "(sequential, video), each with its --num-neighbors most similar images (retrieval: VLAD "
                        "over the SIFT descriptors, with query expansion), or both (retrieval+sequential)")
    p.add_argument("--mapper", default="incremental", choices=["incremental", "global"],
                   help="incremental (default) or global: rotation averaging, global positioning, then one "
                        "bundle adjustment (GLOMAP's pipeline)")
    p.add_argument("--overlap", type=positive_int, default=10, help="sequential matcher: images matched ahead")
    p.add_argument("--num-neighbors", type=positive_int, default=20, metavar="K",
                   help="retrieval matchers: similar images matched with each image (default 20)")
    db = p.add_mutually_exclusive_group()
    db.add_argument("--database", metavar="PATH",
                    help="COLMAP database.db for keypoints, matches and two-view geometries (default "
                         "OUTPUT/database.db); the pairs it already holds are reused, so an interrupted run resumes")
    db.add_argument("--no-database", action="store_true", help="write no database")
    dask = p.add_mutually_exclusive_group()
    dask.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                      help="run feature extraction and pair matching on this running Dask scheduler's workers "
                           "(needs the [cluster] extra); images and features move as data")
    dask.add_argument("--workers", type=positive_int, default=None, metavar="N",
                      help="run feature extraction and pair matching on a Dask LocalCluster of N workers")
    p.add_argument("--shared-workspace", action="store_true",
                   help="with --scheduler or --workers: the workers see this machine's image and workspace paths, "
                        "so they read the images and write the feature files themselves")
    p.add_argument("--preset", choices=PRESET_NAMES, default="default",
                   help="fast: 4096 keypoints, detection at most 1600 px wide, shorter bundle adjustments; accurate: "
                        "16384 keypoints at half the peak threshold, longer adjustments. The options below override "
                        "it")
    p.add_argument("--max-features", type=positive_int, default=None,
                   help="SIFT keypoints kept per image, the strongest (default 8192)")
    p.add_argument("--max-image-size", type=nonnegative_int, default=None, metavar="N",
                   help="detect features on a copy at most N px wide or high (default 3200; 0: full size)")
    p.add_argument("--max-worker-memory", type=nonnegative_int, default=None, metavar="MB",
                   help="memory each feature or matching worker process may allocate; an image that needs more is "
                        "skipped by name (default 4096, or RAYBUNDLE_WORKER_MEMORY_MB; 0: no limit)")
    p.add_argument("--sift-peak-threshold", type=nonnegative_float, default=None, metavar="T",
                   help="SIFT contrast threshold in OpenCV's units (default 0.02, COLMAP's 0.02/3 per layer)")
    p.add_argument("--sift-edge-threshold", type=positive_float, default=None, metavar="R",
                   help="reject edge-like SIFT extrema above this curvature ratio (default 10)")
    p.add_argument("--sift-octave-layers", type=positive_int, default=None, metavar="N",
                   help="SIFT scale-space layers per octave (default 3)")
    p.add_argument("--upright", action="store_true",
                   help="upright SIFT: no rotation invariance (for images without camera roll)")
    p.add_argument("--matches", help="folder of RBE549 matchingI.txt files to use instead of extracted features")
    p.add_argument("--workspace", help="feature cache folder (default OUTPUT/workspace)")
    p.add_argument("--threads", type=positive_int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--focal-from-pairs", action="store_true",
                   help="without EXIF, start from the median focal length of the pairs' F (Sturm) instead of "
                        "1.2 x max(w, h)")
    cams = p.add_mutually_exclusive_group()
    cams.add_argument("--per-image-camera", action="store_true", help="one camera per image instead of shared")
    cams.add_argument("--single-camera", action="store_true",
                      help="one camera for all images (they must have one size), even with different EXIF focal "
                           "lengths; by default images share a camera when size and EXIF focal length agree")
    add_mesh_arguments(p)
    p.add_argument("--no-plot", action="store_true", help="do not render reconstruction.png")
    p.add_argument("--no-report", action="store_true", help="do not write report.html (see raybundle report)")
    p.add_argument("--dense", action="store_true", help="then run `raybundle mvs` on the best model into OUTPUT/dense")
    p.add_argument("--json", action="store_true", help="print the report on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_sfm)




def sfm_options(args):
    """The ``SfmOptions`` of parsed arguments: the preset, then every option given explicitly. Raises ValueError
    for a bad combination (e.g. an unknown camera model)."""
    import dataclasses

    from raybundle.sfm.pipeline import preset_options

    options = preset_options(args.preset)
    given = {"max_num_features": args.max_features, "peak_threshold": args.sift_peak_threshold,
             "edge_threshold": args.sift_edge_threshold, "num_octave_layers": args.sift_octave_layers}
    features = {k: v for k, v in given.items() if v is not None}
    if args.max_image_size is not None:
        features["max_image_size"] = args.max_image_size or None
    if args.upright:
        features["upright"] = True
    shared = True if args.single_camera else False if args.per_image_camera else None
    options = dataclasses.replace(options, camera_model=args.camera_model, matcher=args.matcher,
                                  sequential_overlap=args.overlap, num_neighbors=args.num_neighbors,
                                  features=dataclasses.replace(options.features, **features),
                                  refine_calibration=args.refine_calibration, shared_camera=shared,
                                  focal_from_pairs=args.focal_from_pairs, mapping=args.mapper,
                                  num_workers=args.threads or os.cpu_count() or 1)
    options.check()
    return options


def _fit_calibration(args, K, paths):
    """The --calibration K checked against the images' sizes (from their headers), rescaled from
    --calibration-size when given. InputError naming the calibration file (or the odd image)."""
    from raybundle.errors import InputError
    from raybundle.io.calibration import check_calibration, scale_calibration
    from raybundle.io.images import image_size

    sizes = {}
    for path in paths:
        size = image_size(path)
        if size is not None:
            sizes.setdefault(size, path)
    if args.calibration_size:
        if len(sizes) > 1:
            (a, first), (b, odd) = list(sizes.items())[:2]
            raise InputError(odd, f"is {b[0]} × {b[1]}, {first} is {a[0]} × {a[1]}: --calibration-size rescales K "
                                  "to one image size")
        if sizes:
            K = scale_calibration(K, tuple(args.calibration_size), next(iter(sizes)))
    for size in sizes:
        check_calibration(args.calibration, K, size)
    return K


def _progress_factory(enabled: bool):
    from raybundle.progress import Progress

    def make(label: str, total: int):
        return Progress(total, label, enabled=enabled, stream=sys.stderr)

    return make


def run_sfm(args) -> int:
    from raybundle.errors import InputError
    from raybundle.io.calibration import read_calibration
    from raybundle.io.images import list_images
    from raybundle.io.transaction import RunTransaction

    say = message_channel(args.quiet or args.json)
    if args.mesh and not getattr(args, "dense", False):
        return fail("--mesh needs --dense: the mesh is made from the dense stage's fused cloud", EXIT_BAD_INPUT)
    try:
        paths = list_images(args.images)
        calibration = read_calibration(args.calibration) if args.calibration else None
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    if len(paths) < 2:
        return fail(f"{args.images}: found {len(paths)} image(s); need at least two", EXIT_BAD_INPUT)
    if args.calibration_size and not args.calibration:
        return fail("--calibration-size needs --calibration", EXIT_BAD_INPUT)
    if calibration is not None:
        try:
            calibration = _fit_calibration(args, calibration, paths)
        except InputError as exc:
            return fail(str(exc), EXIT_BAD_INPUT)
    if args.matches and not os.path.isdir(args.matches):
        return fail(f"--matches {args.matches}: no such folder", EXIT_BAD_INPUT)
    try:
        options = sfm_options(args)
    except ValueError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    if args.max_worker_memory is not None:
        # Read by each worker process as it starts (they inherit the environment), Dask's local workers too.
        os.environ["RAYBUNDLE_WORKER_MEMORY_MB"] = str(args.max_worker_memory)
    engine = None
    if args.scheduler or args.workers:
        try:
            from raybundle.cluster import ClusterOptions, open_engine

            engine = open_engine(ClusterOptions(args.scheduler, args.workers, args.shared_workspace))
        except ImportError:
            return fail("--scheduler and --workers need Dask: pip install 'raybundle[cluster]'", EXIT_BAD_INPUT)
        except (ValueError, OSError) as exc:
            return fail(f"--scheduler {args.scheduler}: {exc}" if args.scheduler else str(exc), EXIT_BAD_INPUT)
        say(f"Dask: {engine.num_workers} worker(s)" + (f" at {args.scheduler}" if args.scheduler else ""))
    # One run, one transaction: OUT is locked for the whole run, the results are staged and swapped in at the end;
    # the feature cache (OUT/workspace) and the match database are written in place while the run goes on, so
    # that an interrupted run leaves them for the next one to resume from.
    try:
        # With --dense, OUT/dense is written in place too (finished depth maps survive an interruption); without
        # it, a dense workspace and mesh that an earlier --dense run left are removed at the swap: they belong to
        # that run's model.
        keep = ("workspace", "database.db", *(("dense",) if getattr(args, "dense", False) else ()))
        with RunTransaction(args.output, keep=keep) as txn:
            return _run_locked(args, paths, calibration, options, txn, engine, say)
    except InputError as exc:
        return fail(f"-o {exc}" if exc.path == os.path.abspath(args.output) else str(exc), EXIT_BAD_INPUT)
    finally:
        if engine is not None:
            engine.close()


def _run_locked(args, paths, calibration, options, txn, engine, say) -> int:
    import sqlite3

    from raybundle._warmup import compile_kernels
    from raybundle.errors import InputError
    from raybundle.sfm.pipeline import reconstruct_from_matches, reconstruct_images

    workspace = args.workspace or os.path.join(args.output, "workspace")
    if os.path.exists(workspace) and not os.path.isdir(workspace):
        return fail(f"--workspace {workspace}: exists and is not a folder", EXIT_BAD_INPUT)
    try:
        os.makedirs(workspace, exist_ok=True)
    except OSError as exc:
        return fail(f"--workspace {workspace}: cannot create it ({exc.strerror or exc})", EXIT_BAD_INPUT)
    if not os.access(workspace, os.W_OK):
        return fail(f"--workspace {workspace}: not writable", EXIT_BAD_INPUT)
    # A first run compiles the numba kernels, several processes at once (later runs find them in the cache).
    compile_kernels(["sfm"], jobs=args.threads or os.cpu_count() or 1, say=say)
    try:
        if args.matches:
            result = reconstruct_from_matches(args.matches, paths, options, calibration, say)
        else:
            database = None if args.no_database else args.database or os.path.join(args.output, "database.db")
            result = reconstruct_images(paths, options, workspace, calibration, say,
                                        _progress_factory(not (args.quiet or args.json)), database=database,
                                        engine=engine)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    except ValueError as exc:
        return fail(str(exc), EXIT_FAILURE)
    except sqlite3.Error as exc:
        return fail(f"database: {exc}", EXIT_FAILURE)
    mapping = result.mapping
    if not mapping.models:
        return fail(f"no usable initial image pair: {_why_no_pair(result, options)}; the workspace is left as it is",
                    EXIT_FAILURE)
    report = _report(result, args, options)
    try:
        staged = [*_write_models(mapping, txn.staging, plot=not args.no_plot), txn.path("report.json")]
        write_json(staged[-1], report)
        staged.append(_write_transforms(mapping.models[0], args.images, txn.path("transforms.json"), args.output))
        # The page is part of the run: written from the staged outputs, it is swapped in with them.
        html = None if args.no_report else _write_html_report(txn.staging, txn.path("report.html"), args.output, say)
        staged += [html] if html else []
        written = [txn.final_path(os.path.relpath(p, txn.staging)) for p in staged]
        txn.commit()
    except OSError as exc:
        return fail(f"could not write the results: {exc}", EXIT_FAILURE)
    best = report["models"][0]
    say(f"model: {best['registered_images']}/{len(result.image_paths)} images, {best['points']} points, "
        f"{best['observations']} observations, mean track length {best['mean_track_length']:.2f}, mean "
        f"reprojection error {best['mean_reprojection_error_px']:.3f} px")
    for path in written:
        say(f"wrote {path}")
    if getattr(args, "dense", False):
        from raybundle.cli.mvs import default_dense_args, run_dense

        dense_args = default_dense_args(threads=args.threads, no_pictures=args.no_plot, quiet=args.quiet or args.json)
        code, _ = run_dense(mapping.models[0], args.images, os.path.join(args.output, "dense"), dense_args, say)
        if code != EXIT_OK:
            return code
        txn.record("dense")
    if args.mesh:  # after the dense stage, which writes OUTPUT/dense
        code, _ = mesh_stage(os.path.join(args.output, "dense"), os.path.join(args.output, "mesh.ply"),
                             args.mesh_method, say)
        if code != EXIT_OK:
            return code
        txn.record(*(n for n in ("mesh.ply", "mesh.png", "mesh.json") if os.path.exists(txn.final_path(n))))
    if getattr(args, "dense", False) and not args.no_report:
        # Again, now with the dense cloud and the mesh, which came after the sparse outputs' swap.
        if _write_html_report(args.output, txn.final_path("report.html"), args.output, say):
            say(f"wrote {txn.final_path('report.html')} (with the dense stage)")
    if args.json:
        print(json.dumps(strict_report(report), indent=2))
    return EXIT_OK


def _write_transforms(rec, images: str, path: str, output: str) -> str:
    """transforms.json of the best model (nerfstudio / instant-ngp) at ``path``, its file paths relative to the
    final output folder ``output`` (``path`` is its staged copy)."""
    from raybundle.io.nerf import write_transforms_json

    folder = os.path.relpath(os.path.abspath(images), os.path.abspath(output)).replace(os.sep, "/")
    write_transforms_json(rec, path, image_folder=folder)
    return path


def _why_no_pair(result, options) -> str:
    """Why no pair could start a model, with the counts: too few features, too few matches, or no baseline."""
    stats = result.match_statistics
    tried = stats.get("num_pairs_tried", stats.get("pairs_tried", 0))
    verified = stats.get("num_pairs_verified", stats.get("pairs_verified", 0))
    most = (stats.get("inliers") or {}).get("max", max(stats.get("inliers_per_pair") or [0]))
    need = options.mapper.init_min_num_inliers
    configs = {k: v for k, v in (stats.get("configurations") or {}).items() if v}
    usable = len(result.image_paths)
    if verified == 0:
        return (f"too few matches: 0 of {tried} image pairs of the {usable} usable images verified (too few "
                "features, or images that do not overlap)")
    if most < need:
        return f"too few matches: the best of {verified} verified pairs has {most} inliers, a first pair needs {need}"
    shown = ", ".join(f"{n} {k}" for k, n in sorted(configs.items()))
    return (f"no baseline: {verified} verified pairs ({shown}, best {most} inliers), but every one is planar, a pure "
            "rotation or too narrow to triangulate")


def _write_html_report(run_dir: str, path: str, shown_as: str, say) -> str | None:
    """The HTML report of the run in ``run_dir`` (named ``shown_as`` in the page) at ``path``; a failure here
    costs the run nothing but the report (it is said, not raised)."""
    from raybundle.report import write_report

    try:
        write_report(run_dir, path, shown_as=shown_as)
    except ImportError as exc:  # the [report] extra (plotly) is not installed
        say(f"report.html not written: {exc} (pip install 'raybundle[report]')")
        return None
    except (OSError, ValueError) as exc:
        say(f"report.html not written: {exc}")
        return None
    return path


def _write_models(mapping, output: str, plot: bool) -> list[str]:
    """sparse/N/ for every model (COLMAP binary and text), then points.ply and reconstruction.png of the best."""
    import numpy as np

    from raybundle.io.colmap import write_model
    from raybundle.io.ply import camera_frustum_wireframe, write_ply
    from raybundle.report.figures import plot_reconstruction

    written = []
    for k, rec in enumerate(mapping.models):
        folder = os.path.join(output, "sparse", str(k))
        os.makedirs(folder, exist_ok=True)
        write_model(rec, folder, binary=True)
        write_model(rec, folder, binary=False)
        written.append(folder)
    best = mapping.models[0]
    points = np.stack([p.xyz for p in best.points.values()])
    colors = np.stack([p.color for p in best.points.values()])
    centers = np.stack(list(best.camera_centers().values()))
    # Frusta a twentieth of the scene's extent, so that they show without hiding the points.
    size = 0.05 * float(np.linalg.norm(np.percentile(points, 95, axis=0) - np.percentile(points, 5, axis=0)))
    size = size if size > 0 else 0.05 * float(np.ptp(centers)) or 1.0
    vertices, edges = [points], []
    offset = len(points)
    for iid in best.registered_image_ids():
        im = best.images[iid]
        frame = camera_frustum_wireframe(best.cameras[im.camera_id], im.cam_from_world, size)
        vertices.append(frame.vertices)
        edges.append(frame.edges + offset)
        offset += len(frame.vertices)
    frusta_colors = np.tile(np.array([[255, 0, 0]], np.uint8), (offset - len(points), 1))
    ply = os.path.join(output, "points.ply")
    write_ply(ply, np.vstack(vertices), np.vstack([colors, frusta_colors]), edges=np.vstack(edges))
    written.append(ply)
    if plot:
        png = os.path.join(output, "reconstruction.png")
        plot_reconstruction(best, png, title=f"{best.num_registered_images} cameras, {best.num_points} points")
        written.append(png)
    return written


def _bundle_record(summary) -> dict:
    """A global adjustment in report.json: its size, costs and the cost at each iteration (for the report's
    convergence plot)."""
    return {"num_images": summary.num_images, "num_points": summary.num_points,
            "num_observations": summary.num_observations, "initial_cost": summary.initial_cost,
            "final_cost": summary.final_cost, "termination": summary.termination.value,
            "seconds": summary.total_seconds,
            "history": [[r.iteration, r.cost, r.elapsed_seconds] for r in summary.iterations]}


def _report(result, args, options) -> dict:
    import dataclasses

    names = [os.path.basename(p) for p in result.image_paths]
    mapping = result.mapping
    models = []
    for k, rec in enumerate(mapping.models):
        order = mapping.registration_order[k] if k < len(mapping.registration_order) else []
        adjustments = mapping.global_adjustments[k] if k < len(mapping.global_adjustments) else []
        models.append({
            "registered_images": rec.num_registered_images,
            "images": [rec.images[i].name for i in rec.registered_image_ids()],
            "points": rec.num_points,
            "observations": rec.num_observations,
            "mean_track_length": rec.mean_track_length,
            "mean_reprojection_error_px": rec.mean_reprojection_error,
            "cameras": {str(c): {"model": cam.model, "params": cam.params.tolist(), "width": cam.width,
                                 "height": cam.height} for c, cam in rec.cameras.items()},
            "registration_order": [names[i] for i in order],
            "global_bundle_adjustments": [_bundle_record(s) for s in adjustments],
        })
    return {
        "images_dir": args.images,
        "images_dir_absolute": os.path.abspath(args.images),
        "preset": args.preset,
        "feature_options": dataclasses.asdict(options.feature_options()),
        "num_images": len(result.image_paths),
        "image_names": names,
        "num_keypoints": list(result.num_keypoints),
        "failed_images": result.failed_images,
        "unregistered_images": [names[i] for i in result.mapping.unregistered],
        "unregistered_reasons": {names[i]: why for i, why in result.mapping.unregistered_reasons.items()},
        "models": models,
        "match_graph": result.match_statistics,
        "pairs": result.pairs,
        "seconds": result.seconds,
        "peak_rss_mb": result.peak_rss_mb,
        "total_seconds": sum(v for k, v in result.seconds.items() if "/" not in k),
    }
