"""``raybundle mesh``: a dense workspace (fused.ply, fused.ply.vis, sparse/) in, a triangle mesh and its picture
out."""

from __future__ import annotations

import json
import os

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

METHODS = ("poisson", "delaunay")
SMOOTHERS = ("laplacian", "taubin")  # raybundle.mesh.postprocess.SMOOTHERS, without importing Open3D for --help


def add_parser(sub) -> None:
    p = sub.add_parser(
        "mesh",
        help="surface reconstruction from a fused dense cloud",
        description="Mesh the fused point cloud of a dense workspace (COLMAP's layout: fused.ply, "
        "fused.ply.vis, sparse/) by screened Poisson or by Delaunay with visibility. "
        "Writes the mesh (.ply or .obj, with vertex colours) and a shaded three-view "
        "picture beside it (OUTPUT with .png).",
    )
    p.add_argument("dense", help="dense workspace folder (or its fused .ply file)")
    p.add_argument("-o", "--output", required=True, help="mesh file to write (.ply or .obj)")
    p.add_argument(
        "--method",
        choices=METHODS,
        default="poisson",
        help="poisson (needs normals; estimates them if the cloud has none) or delaunay (needs "
        "fused.ply.vis and sparse/)",
    )
    p.add_argument("--depth", type=positive_int, default=None, help="Poisson octree depth (default 9)")
    p.add_argument("--point-weight", type=nonnegative_float, default=None, help="Poisson screening weight (4)")
    p.add_argument(
        "--trim",
        type=nonnegative_float,
        default=None,
        metavar="Q",
        help="Poisson: remove the fraction Q of vertices with the lowest density (default 0.05; 0: closed)",
    )
    p.add_argument(
        "--voxel-size",
        type=nonnegative_float,
        default=None,
        help="Delaunay: merging grid cell in world units (default: the median point spacing)",
    )
    p.add_argument("--target-faces", type=positive_int, default=None, help="decimate to at most N faces")
    p.add_argument("--smooth", choices=SMOOTHERS, default=None, help="smooth the mesh (default: no smoothing)")
    p.add_argument("--smooth-iterations", type=positive_int, default=10)
    p.add_argument(
        "--min-component",
        type=nonnegative_float,
        default=0.1,
        metavar="F",
        help="remove components smaller than F times the largest (default 0.1; 0 keeps all)",
    )
    p.add_argument("--no-render", action="store_true", help="do not write the three-view picture")
    p.add_argument("--report", help="write a JSON summary to this file")
    p.add_argument("--json", action="store_true", help="print the JSON summary on standard output")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_mesh)


def add_mesh_arguments(p) -> None:
    """``--mesh`` and ``--mesh-method`` for ``raybundle sfm``, which then meshes its dense workspace."""
    p.add_argument(
        "--mesh",
        action="store_true",
        help="after --dense, mesh the fused cloud into OUTPUT/mesh.ply (with mesh.png and mesh.json)",
    )
    p.add_argument("--mesh-method", choices=METHODS, default="poisson", help="surface method for --mesh")


def mesh_stage(dense: str, output: str, method: str, say) -> tuple[int, dict | None]:
    """The mesh stage of ``raybundle sfm --dense --mesh``: (exit code, report or None), with the ``mesh``
    subcommand's defaults; the report is also written beside the mesh (``output`` with .json)."""
    import argparse

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    args = parser.parse_args(["mesh", dense, "-o", output, "--method", method])
    report = mesh_workspace(dense, output, args, say, report_path=os.path.splitext(output)[0] + ".json")
    return (report, None) if isinstance(report, int) else (EXIT_OK, report)


def run_mesh(args) -> int:
    if os.path.splitext(args.output)[1].lower() not in (".ply", ".obj"):
        return fail(f"-o {args.output}: expected a .ply or .obj file name", EXIT_BAD_INPUT)
    if args.trim is not None and not args.trim < 1:
        return fail(f"--trim must be below 1, got {args.trim}", EXIT_BAD_INPUT)
    if args.min_component > 1:
        return fail(f"--min-component must lie in [0, 1], got {args.min_component}", EXIT_BAD_INPUT)
    say = message_channel(args.quiet or args.json)
    report = mesh_workspace(args.dense, args.output, args, say, report_path=args.report)
    if isinstance(report, int):
        return report
    if args.json:
        print(json.dumps(report, indent=2))
    return EXIT_OK


def mesh_workspace(dense: str, output: str, args, say, report_path: str | None = None) -> dict | int:
    """Mesh the workspace ``dense`` into ``output`` with the options of parsed ``args`` (the ``mesh`` subcommand's
    names; ``raybundle sfm --mesh`` passes its own). The mesh, its picture (``output`` with .png, unless
    ``args.no_render``) and the JSON report (``report_path``, if given) appear together or not at all
    (``io.transaction.OutputFiles``). Returns the JSON-ready report, or an exit code on failure (the message
    already printed)."""
    import dataclasses

    from raybundle.errors import DegenerateConfigurationError, InputError
    from raybundle.io.mesh import write_mesh
    from raybundle.io.transaction import OutputFiles, check_output_paths
    from raybundle.mesh import DelaunayOptions, PoissonOptions, PostprocessOptions, delaunay, poisson, postprocess
    from raybundle.mesh.render import render_views
    from raybundle.mesh.workspace import read_dense_workspace

    method = args.method
    png = None if args.no_render else os.path.splitext(output)[0] + ".png"
    outputs = {"-o": output, "picture": png, "--report": report_path}
    try:
        check_output_paths(outputs)  # before any work
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    try:
        import maxflow  # noqa: F401
        import open3d  # noqa: F401
    except ImportError as exc:
        return fail(
            f"raybundle mesh needs the [dense] extra ({exc.name} is missing): pip install 'raybundle[dense]'",
            EXIT_FAILURE,
        )
    try:
        data = read_dense_workspace(dense, need_visibility=method == "delaunay", need_cameras=method == "delaunay")
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    say(
        f"read {len(data.points)} points from {data.cloud_path}"
        + (f" and their visibility from {data.vis_path}" if data.vis_path else "")
    )
    try:
        if method == "poisson":
            given = {
                "depth": args.depth,
                "point_weight": args.point_weight,
                "trim": 0.05 if args.trim is None else args.trim,
            }
            options = PoissonOptions(**{k: v for k, v in given.items() if v is not None})
            if data.normals is None:
                say("the cloud has no normals: estimating them, turned towards the cameras")
            result = poisson(
                data.points,
                data.normals,
                data.colors,
                options,
                cameras=data.camera_centers if len(data.camera_centers) else None,
                visibility=data.visibility if len(data.camera_centers) else None,
            )
        else:
            options = DelaunayOptions(voxel_size=args.voxel_size or None, min_component_fraction=args.min_component)
            result = delaunay(data.points, data.visibility, data.camera_centers, options, data.colors)
        post = PostprocessOptions(
            min_component_fraction=args.min_component,
            smoothing=args.smooth,
            smoothing_iterations=args.smooth_iterations,
            target_faces=args.target_faces,
        )
        mesh = postprocess(result.mesh, post)
    except (ValueError, DegenerateConfigurationError) as exc:
        return fail(f"{data.cloud_path}: {exc}", EXIT_BAD_INPUT)
    if mesh.num_faces == 0:
        return fail(f"{data.cloud_path}: the {method} mesher produced no faces", EXIT_FAILURE)
    report = {
        "dense": dense,
        "method": method,
        "output": output,
        "written": [p for p in (output, png, report_path) if p],
        "options": dataclasses.asdict(options),
        "postprocess": dataclasses.asdict(post),
        "vertices": mesh.num_vertices,
        "faces": mesh.num_faces,
        "seconds": result.seconds,
        "stats": result.stats,
    }
    try:
        with OutputFiles(outputs) as files:
            write_mesh(files.path("-o"), mesh)
            if png:
                title = f"{method}: {mesh.num_vertices} vertices, {mesh.num_faces} faces"
                render_views(mesh, files.path("picture"), up=_up_direction(data), title=title)
            if report_path:
                write_json(files.path("--report"), report)
            written = files.commit()
    except (OSError, InputError) as exc:
        return fail(f"could not write the mesh: {exc}", EXIT_FAILURE)
    say(result.brief_report() + (f"; {mesh.num_faces} faces after post-processing" if mesh is not result.mesh else ""))
    for path in written:
        say(f"wrote {path}")
    return report


def _up_direction(data):
    """The scene's up: minus the mean camera y axis (cameras are y-down), or +z without a model."""
    import numpy as np

    rec = data.reconstruction
    if rec is None or not rec.images:
        return (0.0, 0.0, 1.0)
    ys = np.stack([rec.images[i].cam_from_world.rotation[1] for i in rec.images])
    up = -ys.mean(axis=0)
    return tuple(up / np.linalg.norm(up)) if np.linalg.norm(up) > 1e-6 else (0.0, 0.0, 1.0)
