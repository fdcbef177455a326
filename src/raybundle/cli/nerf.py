"""``raybundle nerf train|eval|render|mesh``: radiance fields from posed images (torch, CPU or CUDA).

A run folder holds ``checkpoint.pt`` (the model, its optimizer and the data box), ``report.json`` (loss and
held-out PSNR over training time) and ``psnr.png`` (that curve). torch is imported inside the run functions only.
"""

from __future__ import annotations

import os
import sys

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    fail,
    message_channel,
    nonnegative_int,
    positive_float,
    positive_int,
    prepare_output,
    write_json,
)

METHODS = ("grid", "nerf", "tiny")  # raybundle.nerf.models.METHODS, without importing torch for --help
CHECKPOINT = "checkpoint.pt"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "nerf",
        help="train, evaluate and render neural radiance fields",
        description="Neural radiance fields on posed images: a transforms.json folder (Blender, "
        "instant-ngp, nerfstudio) or a raybundle sfm / COLMAP sparse model.",
    )
    nsub = p.add_subparsers(dest="nerf_command", required=True)

    t = nsub.add_parser("train", help="train a field; writes RUN/checkpoint.pt, report.json, psnr.png")
    t.add_argument("data", help="transforms.json (or its folder), a sparse model folder, or a raybundle sfm output")
    t.add_argument("-o", "--output", required=True, help="run folder")
    t.add_argument("--method", choices=METHODS, default="grid", help="grid (default, Instant-NGP), nerf, tiny")
    t.add_argument("--downscale", type=positive_int, default=1, help="integer image downscale (area averaging)")
    budget = t.add_mutually_exclusive_group()
    budget.add_argument("--max-minutes", type=positive_float, default=None, help="training-time budget")
    budget.add_argument("--steps", type=positive_int, default=None, help="number of steps")
    t.add_argument("--threads", type=positive_int, default=None, help="CPU threads (torch and numba)")
    t.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    t.add_argument("--resume", action="store_true", help="continue from RUN/checkpoint.pt")
    t.add_argument(
        "--transforms",
        default=None,
        help="transforms file in the folder (default transforms_train.json, else transforms.json)",
    )
    t.add_argument("--images", default=None, help="image folder of a sparse model")
    t.add_argument(
        "--holdout-every",
        type=nonnegative_int,
        default=0,
        metavar="N",
        help="keep every N-th frame back for evaluation (0: train on all)",
    )
    t.add_argument("--background", choices=["white", "black"], default="white", help="colour under transparent pixels")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument(
        "--eval-minutes",
        default="1,2,5,10,20",
        metavar="M,M,...",
        help="training-time marks at which the held-out views are evaluated (the clock pauses)",
    )
    t.add_argument(
        "--eval-views",
        type=positive_int,
        default=None,
        metavar="N",
        help="evaluate at most N held-out views at each mark (default all)",
    )
    t.add_argument(
        "--precision",
        choices=["float32", "bfloat16"],
        default="float32",
        help="bfloat16: the MLPs under torch.autocast (the hash table, compositing and evaluation stay float32)",
    )
    t.add_argument("--compile", action="store_true", help="torch.compile the MLPs (compiled before the clock starts)")
    t.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a model setting (levels, log2_table_size, max_resolution, hidden, grid_resolution, "
        "steps_per_diagonal, ...) or a training one (batch_samples, batch_rays, lr, lr_final, occupancy_every); "
        "repeatable",
    )
    t.add_argument("--json", action="store_true", help="print the report on standard output")
    t.add_argument("--quiet", action="store_true", help="print nothing but errors")
    t.set_defaults(run=run_train)

    e = nsub.add_parser("eval", help="render the views of a transforms file; PSNR and SSIM against them")
    e.add_argument("run_dir", help="run folder of nerf train")
    e.add_argument("--transforms", required=True, help="transforms file with the views to render")
    e.add_argument("--downscale", type=positive_int, default=None, help="default: the training downscale")
    e.add_argument("-o", "--output", default=None, help="folder for the renderings (default RUN/eval)")
    e.add_argument("--json", action="store_true", help="print the metrics (means under psnr and ssim)")
    e.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(run=run_eval)

    r = nsub.add_parser("render", help="render a video along a camera path")
    r.add_argument("run_dir")
    r.add_argument("--path", choices=["orbit", "spiral", "train"], default="orbit")
    r.add_argument("-o", "--output", required=True, help="video file (.mp4 or .gif)")
    r.add_argument("--frames", type=positive_int, default=60)
    r.add_argument("--what", choices=["color", "depth", "both"], default="color")
    r.add_argument("--fps", type=positive_int, default=24)
    r.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(run=run_render)

    m = nsub.add_parser("mesh", help="marching cubes on the density, with vertex colours")
    m.add_argument("run_dir")
    m.add_argument("-o", "--output", required=True, help="mesh file (.ply or .obj)")
    m.add_argument("--resolution", type=positive_int, default=128)
    m.add_argument(
        "--level", type=positive_float, default=None, help="density level (default: opacity 1/2 over a grid cell)"
    )
    m.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    m.add_argument("--quiet", action="store_true")
    m.set_defaults(run=run_mesh)


# What ``--set`` may change of TrainOptions (the rest have flags of their own).
_TRAIN_SETTINGS = ("batch_samples", "batch_rays", "lr", "lr_final", "occupancy_every", "checkpoint_minutes")


def apply_settings(settings: list[str], cfg, topt) -> None:
    """Apply ``--set KEY=VALUE`` items to the FieldConfig ``cfg`` or the TrainOptions ``topt``, each value parsed as
    the type of the setting's default. ValueError naming the item for an unknown key or a bad value."""
    from dataclasses import fields

    model_keys = {f.name for f in fields(cfg)} - {"method", "extra"}
    for item in settings:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item}: expected KEY=VALUE")
        target = cfg if key in model_keys else topt if key in _TRAIN_SETTINGS else None
        if target is None:
            known = ", ".join(sorted(model_keys | set(_TRAIN_SETTINGS)))
            raise ValueError(f"--set {item}: unknown setting {key!r}; known: {known}")
        kind = type(getattr(target, key)) if getattr(target, key) is not None else float
        try:
            value = kind(float(text)) if kind is int and float(text).is_integer() else kind(text)
        except ValueError:
            raise ValueError(f"--set {item}: {text!r} is not a {kind.__name__}") from None
        if kind in (int, float) and not (value > 0):
            raise ValueError(f"--set {item}: must be positive")
        setattr(target, key, value)


def _device(name: str):
    from raybundle.nerf.train import resolve_device

    return resolve_device(name)


def _plot_curve(path: str, curve: list[dict], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [(c["minutes"], c["psnr"]) for c in curve if c.get("psnr") is not None]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    if pts:
        ax.plot(*zip(*pts, strict=True), "o-")
    ax.set_xlabel("training minutes")
    ax.set_ylabel("held-out PSNR (dB)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    from raybundle.io.atomic import atomic_write

    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png")
    plt.close(fig)


def run_train(args) -> int:
    from raybundle.errors import InputError

    say = message_channel(args.quiet or args.json)
    try:
        os.makedirs(args.output, exist_ok=True)
    except OSError as exc:
        return fail(f"-o {args.output}: cannot create it ({exc.strerror or exc})", EXIT_BAD_INPUT)
    ckpt = os.path.join(args.output, CHECKPOINT)
    if args.resume and not os.path.isfile(ckpt):
        return fail(f"--resume: {ckpt} does not exist", EXIT_BAD_INPUT)
    try:
        device = _device(args.device)
    except ValueError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    import torch

    from raybundle.nerf.data import DataOptions, load_dataset
    from raybundle.nerf.models import FieldConfig
    from raybundle.nerf.train import NonFiniteLossError, TrainOptions, train
    from raybundle.progress import Progress

    try:  # a misspelt --set fails before the images are read
        apply_settings(args.set, FieldConfig(), TrainOptions())
    except ValueError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)

    bg = (1.0, 1.0, 1.0) if args.background == "white" else (0.0, 0.0, 0.0)
    opts = DataOptions(
        downscale=args.downscale, background=bg, holdout_every=args.holdout_every, transforms=args.transforms
    )
    try:
        ds = load_dataset(args.data, opts, image_dir=args.images)
        train_ds, held_out = ds.split(args.holdout_every)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    say(
        f"{len(train_ds)} training views, {0 if held_out is None else len(held_out)} held out, "
        f"{ds.width} x {ds.height} px, on {device}"
    )
    cfg = FieldConfig.for_method(args.method, max(ds.width, ds.height))
    steps, minutes = args.steps, args.max_minutes
    if steps is None and minutes is None:
        minutes = 5.0
    try:
        marks = tuple(float(m) for m in args.eval_minutes.split(",") if m.strip())
    except ValueError:
        return fail(f"--eval-minutes {args.eval_minutes}: expected numbers separated by commas", EXIT_BAD_INPUT)
    topt = TrainOptions(
        steps=steps,
        max_minutes=minutes,
        threads=args.threads,
        device=str(device),
        seed=args.seed,
        eval_minutes=marks,
        eval_views=args.eval_views,
        precision=args.precision,
        compile=args.compile,
    )
    try:
        apply_settings(args.set, cfg, topt)
    except ValueError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    from raybundle.io.transaction import RunTransaction

    total = steps if steps is not None else 1000
    # report.json and psnr.png appear together through the run transaction (which also locks RUN against a second
    # training); the checkpoint is kept out of it and written in place (atomically), so that an interrupted run
    # can --resume from it.
    try:
        txn = RunTransaction(args.output, keep=(CHECKPOINT,)).__enter__()
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    try:
        with Progress(total, f"nerf {args.method}", enabled=not (args.quiet or args.json), stream=sys.stderr) as bar:

            def progress(step, info):
                bar._bar.set_postfix(loss=f"{info['loss']:.4f}", psnr=f"{info['psnr']:.2f}")
                bar(round(info["fraction"] * total))

            try:
                result = train(
                    train_ds,
                    cfg,
                    topt,
                    held_out,
                    checkpoint=ckpt,
                    resume=args.resume,
                    progress=progress,
                    meta=_run_meta(ds, args),
                )
            except NonFiniteLossError as exc:
                return fail(f"{exc} ({ckpt})", EXIT_FAILURE)
            except InputError as exc:
                return fail(str(exc), EXIT_BAD_INPUT)
        report = {
            "method": args.method,
            "data": args.data,
            "device": str(device),
            "threads": torch.get_num_threads(),
            "views": {"train": len(train_ds), "held_out": 0 if held_out is None else len(held_out)},
            "held_out_names": [] if held_out is None else list(held_out.names),
            "image_size": [ds.width, ds.height],
            "downscale": args.downscale,
            "config": cfg.to_dict(),
            "precision": args.precision,
            "compile": args.compile,
            "settings": list(args.set),
            **result.to_dict(),
        }
        try:
            write_json(txn.path("report.json"), report)
            _plot_curve(txn.path("psnr.png"), result.curve, f"{args.method}: held-out PSNR")
            txn.commit()
        except OSError as exc:
            return fail(f"could not write the report: {exc}", EXIT_FAILURE)
    finally:
        txn.__exit__(None, None, None)
    say(f"wrote {os.path.join(args.output, 'report.json')}")
    if result.psnr is not None:
        say(
            f"held-out PSNR {result.psnr:.2f} dB, SSIM {result.ssim:.4f} after {result.steps} steps "
            f"({result.minutes:.2f} training minutes)"
        )
    if args.json:
        import json

        print(json.dumps(report, indent=2))
    return EXIT_OK


def _run_meta(ds, args) -> dict:
    """What eval, render and mesh need of the data: the box, background, downscale, a camera and the poses."""
    cam = ds.cameras[0]
    return {
        "center": ds.center.tolist(),
        "half": 1.0 / ds.scale,
        "background": list(ds.background),
        "downscale": args.downscale,
        "near": ds.near,
        "far": ds.far,
        "camera": {"model": cam.model, "params": cam.params.tolist(), "width": cam.width, "height": cam.height},
        "poses": [[p.rotation.tolist(), p.translation.tolist()] for p in ds.cam_from_scene],
    }


def _load_run(args):
    """(device, field, checkpoint payload) of ``args.run_dir`` on ``args.device``, or the exit code after saying
    why it cannot be loaded (the eval, render and mesh subcommands)."""
    from raybundle.errors import InputError
    from raybundle.nerf.train import load_checkpoint

    try:
        device = _device(args.device)
        field, _, payload = load_checkpoint(os.path.join(args.run_dir, CHECKPOINT), device)
    except (InputError, ValueError) as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    return device, field, payload


def run_eval(args) -> int:
    from raybundle.errors import InputError

    say = message_channel(args.quiet or args.json)
    loaded = _load_run(args)
    if isinstance(loaded, int):
        return loaded
    device, field, payload = loaded
    import numpy as np
    from PIL import Image

    from raybundle.nerf.data import DataOptions, load_transforms
    from raybundle.nerf.train import evaluate_views, render_image

    meta = payload["meta"]
    opts = DataOptions(downscale=args.downscale or meta["downscale"], background=tuple(meta["background"]))
    try:
        ds = load_transforms(args.transforms, opts, box=(np.array(meta["center"]), meta["half"]))
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    out_dir = args.output or os.path.join(args.run_dir, "eval")
    os.makedirs(out_dir, exist_ok=True)
    metrics = evaluate_views(field, ds, device)
    for i, name in enumerate(ds.names):
        img, _ = render_image(field, ds.cameras[i], ds.cam_from_scene[i], ds.background, device)
        pair = np.concatenate([img, ds.images[i]], axis=1)
        stem = os.path.splitext(name)[0]
        Image.fromarray((pair * 255).round().astype(np.uint8)).save(os.path.join(out_dir, f"{stem}.png"))
    metrics["transforms"] = args.transforms
    write_json(os.path.join(out_dir, "metrics.json"), metrics, say)
    say(f"{len(ds)} views: PSNR {metrics['psnr']:.2f} dB, SSIM {metrics['ssim']:.4f}")
    if args.json:
        import json

        print(json.dumps(metrics, indent=2))
    return EXIT_OK


def _meta_camera_poses(meta):
    from raybundle.camera.camera import Camera
    from raybundle.geometry.rigid import Rigid3

    c = meta["camera"]
    return Camera(c["model"], c["params"], c["width"], c["height"]), [Rigid3(r, t) for r, t in meta["poses"]]


def run_render(args) -> int:
    say = message_channel(args.quiet)
    if not args.output.lower().endswith((".mp4", ".gif")):
        return fail(f"-o {args.output}: expected a .mp4 or .gif file", EXIT_BAD_INPUT)
    problem = prepare_output("-o", args.output)
    if problem:
        return fail(problem, EXIT_BAD_INPUT)
    loaded = _load_run(args)
    if isinstance(loaded, int):
        return loaded
    device, field, payload = loaded
    from raybundle.nerf.export import camera_path, render_video
    from raybundle.progress import Progress

    meta = payload["meta"]
    camera, poses = _meta_camera_poses(meta)
    path = camera_path(poses, args.path, args.frames)
    with Progress(len(path), "render", enabled=not args.quiet, stream=sys.stderr) as bar:
        n = render_video(
            field,
            camera,
            path,
            args.output,
            tuple(meta["background"]),
            device,
            args.what,
            args.fps,
            meta["near"],
            meta["far"],
            progress=bar,
        )
    say(f"wrote {args.output} ({n} frames)")
    return EXIT_OK


def run_mesh(args) -> int:
    say = message_channel(args.quiet)
    problem = prepare_output("-o", args.output)
    if problem:
        return fail(problem, EXIT_BAD_INPUT)
    loaded = _load_run(args)
    if isinstance(loaded, int):
        return loaded
    device, field, payload = loaded
    import numpy as np

    from raybundle.io.mesh import write_mesh
    from raybundle.nerf.export import extract_mesh
    from raybundle.scene.mesh import Mesh

    meta = payload["meta"]
    try:
        verts, faces, colors = extract_mesh(field, args.resolution, args.level, device)
    except ValueError as exc:
        return fail(str(exc), EXIT_FAILURE)
    # Back to world coordinates, where the cameras of the data are.
    world = verts * meta["half"] + np.asarray(meta["center"])
    try:
        write_mesh(args.output, Mesh(world, faces, colors))  # PLY or OBJ by the extension
    except ValueError as exc:  # an extension that is neither
        return fail(str(exc), EXIT_BAD_INPUT)
    say(f"wrote {args.output} ({len(world)} vertices, {len(faces)} faces)")
    return EXIT_OK
