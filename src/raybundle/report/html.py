"""One self-contained HTML report of a run folder: plotly.js and the 3-D view's WebGL renderer embedded, thumbnails
as JPEG data URIs, no network.

Sections (``SECTIONS``, in page order) are each present or marked missing with what was looked for; nothing that
a stage did not write stops the report.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raybundle.report import plots, scene3d
from raybundle.report.run import RunOutputs, load_run

# (id, heading) of every section, in page order. The ids are the page's anchors (and what the browser tests look
# for).
SECTIONS = [
    ("summary", "Summary"),
    ("scene", "3-D view"),
    ("match-graph", "Match graph"),
    ("histograms", "Track length and reprojection error"),
    ("per-image-error", "Error per image"),
    ("convergence", "Bundle-adjustment convergence"),
    ("images", "Images"),
    ("failures", "Images that failed"),
    ("calibration", "Calibration"),
    ("nerf", "NeRF"),
]


@dataclass(frozen=True)
class ReportOptions:
    """What the report embeds.

    max_points: sparse points drawn (a seeded uniform sample above it; 200k). max_dense_points: dense-cloud points
    drawn (150k). max_mesh_faces: mesh triangles drawn (a sample of faces above it; 300k). thumbnail_px: the long
    side of the per-image thumbnails (160); thumbnail_quality: their JPEG quality (70). seed: of the samples.
    first_points: points of the sparse and dense clouds together that the 3-D view's first frame draws (10k, a
    uniform sample); its next frame draws them all.
    """

    max_points: int = 200_000
    max_dense_points: int = 150_000
    max_mesh_faces: int = 300_000
    thumbnail_px: int = 160
    thumbnail_quality: int = 70
    seed: int = 0
    first_points: int = 10_000

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for name in ("max_points", "max_dense_points", "max_mesh_faces", "thumbnail_px", "first_points"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not (isinstance(self.thumbnail_quality, int) and 1 <= self.thumbnail_quality <= 95):
            raise ValueError(f"thumbnail_quality must be an integer in [1, 95], got {self.thumbnail_quality!r}")


@dataclass
class ReportSummary:
    """What ``write_report`` wrote: the file, its size, the seconds it took, each section's state ("present" or
    the reason it is missing), and the sparse points drawn of those in the model."""

    path: str
    size_bytes: int
    seconds: float
    sections: dict[str, str] = field(default_factory=dict)
    points_shown: int = 0
    points_total: int = 0

    @property
    def missing(self) -> dict[str, str]:
        return {k: v for k, v in self.sections.items() if v != "present"}


# ------------------------------------------------------------------------------------------------------ helpers
def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _finite(value):
    """``value`` with every non-finite float replaced by None (the page's JSON is strict)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _fmt(value, digits: int = 3) -> str:
    if isinstance(value, bool) or value is None:
        return _e(value)
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        return f"{value:.{digits}f}" if math.isfinite(value) else "–"
    return _e(value)


def _table(rows: list[tuple[str, str]], cls: str = "kv") -> str:
    body = "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="{cls}">{body}</table>'


def thumbnail_data_uri(path: Path, size: int, quality: int) -> str | None:
    """A small JPEG of an image as a data URI (long side ``size`` px), None when the image cannot be read."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.draft("RGB", (2 * size, 2 * size))  # JPEG decodes at a fraction of full size: much faster
            im = im.convert("RGB")
            im.thumbnail((size, size))
            buf = io.BytesIO()
            im.save(buf, format="JPEG", quality=quality, optimize=True)
    except (OSError, UnidentifiedImageError, ValueError):
        return None
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def image_statistics(rec) -> dict[int, tuple[int, float]]:
    """{image id: (observations, mean reprojection error px)} of a model's registered images."""
    obs = rec.observations()
    err = rec.reprojection_errors()
    ids = obs.image_ids
    out = {}
    if len(ids):
        uniq, inverse = np.unique(ids, return_inverse=True)
        count = np.bincount(inverse)
        total = np.bincount(inverse, weights=err)
        out = {int(i): (int(c), float(t / c)) for i, c, t in zip(uniq, count, total, strict=True)}
    for i in rec.registered_image_ids():
        out.setdefault(i, (0, float("nan")))
    return out


def _registration_order(run: RunOutputs) -> list[int]:
    """The registered image ids of the model in registration order (report.json's, else by id)."""
    rec = run.model
    ids = rec.registered_image_ids()
    names = []
    if run.sfm and run.sfm.get("models"):
        names = run.sfm["models"][0].get("registration_order") or []
    by_name = {rec.images[i].name: i for i in ids}
    ordered = [by_name[n] for n in names if n in by_name]
    return ordered + [i for i in ids if i not in set(ordered)]


# ------------------------------------------------------------------------------------------------------ sections
class _Page:
    """Sections and figures as they are built."""

    def __init__(self, run: RunOutputs, options: ReportOptions) -> None:
        self.run = run
        self.options = options
        self.body: dict[str, str] = {}
        self.status: dict[str, str] = {}
        self.figures: dict[str, dict] = {}
        self.scene: dict | None = None  # the 3-D view's payload (``scene3d.scene_payload``)
        self.points_shown = 0
        self.points_total = 0

    def figure(self, fig_id: str, figure: dict, cls: str = "plot") -> str:
        self.figures[fig_id] = figure
        return f'<div class="{cls}" id="{_e(fig_id)}"></div>'

    def present(self, section: str, content: str) -> None:
        self.body[section] = content
        self.status[section] = "present"

    def missing(self, section: str, looked_for: str) -> None:
        self.status[section] = f"missing: {looked_for}"
        self.body[section] = f'<p class="missing">Missing. Looked for {_e(looked_for)}.</p>'


def _summary(page: _Page) -> None:
    run, rows = page.run, []
    sfm, rec = run.sfm, run.model
    if sfm and sfm.get("models"):
        best = sfm["models"][0]
        rows += [("images registered", f"{best['registered_images']:,} of {sfm.get('num_images', '?')}"),
                 ("points", _fmt(best.get("points"))), ("observations", _fmt(best.get("observations"))),
                 ("mean track length", _fmt(best.get("mean_track_length"), 2)),
                 ("mean reprojection error", f"{_fmt(best.get('mean_reprojection_error_px'))} px"),
                 ("models", _fmt(len(sfm["models"]))), ("preset", _fmt(sfm.get("preset")))]
        cams = best.get("cameras", {})
        for cid, cam in list(cams.items())[:4]:
            params = ", ".join(f"{v:.4g}" for v in cam.get("params", []))
            rows.append((f"camera {cid}", f"{_e(cam.get('model'))} {cam.get('width')}×{cam.get('height')}: {params}"))
    elif rec is not None:
        rows += [("images registered", _fmt(rec.num_registered_images)), ("points", _fmt(rec.num_points)),
                 ("observations", _fmt(rec.num_observations)),
                 ("mean track length", _fmt(rec.mean_track_length, 2)),
                 ("mean reprojection error", f"{_fmt(rec.mean_reprojection_error)} px")]
    if run.bundle:
        b = run.bundle
        rows += [("bundle adjustment", f"{_fmt(b.get('num_cameras'))} cameras, {_fmt(b.get('num_points'))} points, "
                                       f"{_fmt(b.get('num_observations'))} observations"),
                 ("cost", f"{b.get('initial_cost', float('nan')):.6g} → {b.get('final_cost', float('nan')):.6g} "
                          f"in {_fmt(b.get('iterations'))} iterations ({_e(b.get('termination'))})"),
                 ("RMS reprojection error", f"{_fmt(b.get('initial_rms_px'))} → {_fmt(b.get('final_rms_px'))} px")]
    if run.calibration:
        c = run.calibration
        rows += [("calibration", f"{_e(c.get('model'))} {c.get('width')}×{c.get('height')} from "
                                 f"{_fmt(c.get('num_views', len(c.get('per_view_rms_px', {}))))} views, RMS "
                                 f"{_fmt(c.get('rms_px'), 4)} px")]
    if run.dense is not None:
        rows.append(("dense cloud", f"{len(run.dense[0]):,} points"))
    if run.mesh is not None:
        rows.append(("mesh", f"{len(run.mesh.vertices):,} vertices, {len(run.mesh.faces):,} triangles"))
    if not rows:
        page.missing("summary", "report.json or sparse/0/")
        return
    content = _table(rows)
    seconds = (sfm or {}).get("seconds") or {}
    if seconds:
        stage_rows = [(k, f"{v:.2f} s") for k, v in seconds.items() if isinstance(v, int | float)]
        total = sfm.get("total_seconds")
        if isinstance(total, int | float):
            stage_rows.append(("total", f"<b>{total:.2f} s</b>"))
        content += f"<h3>Seconds per stage</h3>{_table(stage_rows, 'kv stages')}"
    page.present("summary", content)


def _scene(page: _Page) -> None:
    run, options = page.run, page.options
    rec = run.model
    points = np.zeros((0, 3))
    colors = None
    cameras, poses, names = [], [], []
    if rec is not None and rec.num_points:
        pts = list(rec.points.values())
        page.points_total = len(pts)
        keep = plots.subsample(len(pts), options.max_points, options.seed)
        points = np.array([pts[k].xyz for k in keep])
        colors = np.array([pts[k].color for k in keep], dtype=np.uint8)
        page.points_shown = len(keep)
    if rec is not None:
        for iid in _registration_order(run):
            im = rec.images[iid]
            cameras.append(rec.cameras[im.camera_id])
            poses.append(im.cam_from_world)
            names.append(im.name)
    dense = None
    if run.dense is not None:
        dpts, dcol = run.dense
        keep = plots.subsample(len(dpts), options.max_dense_points, options.seed)
        dense = (dpts[keep], dcol[keep] if dcol is not None else None)
    mesh = run.mesh
    if mesh is not None and len(mesh.faces) > options.max_mesh_faces:
        from raybundle.scene.mesh import Mesh

        mesh = Mesh(mesh.vertices, mesh.faces[plots.subsample(len(mesh.faces), options.max_mesh_faces,
                                                              options.seed)], mesh.colors)
    if not len(points) and not poses and dense is None and mesh is None:
        page.missing("scene", f"{run.missing.get('model', 'sparse/0/')}, dense/fused.ply or mesh.ply")
        return
    notes = []
    if page.points_total > page.points_shown:
        notes.append(f"{page.points_shown:,} of {page.points_total:,} sparse points shown (a uniform sample)")
    for key, what in (("dense", "dense cloud"), ("mesh", "mesh")):
        if key in run.missing:
            notes.append(f"no {what} ({_e(run.missing[key])})")
    page.scene = scene3d.scene_payload(points, colors, cameras, poses, names, dense, mesh,
                                       first=options.first_points)
    hint = ("Drag to orbit, scroll to zoom, right-drag (or shift-drag) to pan, double-click to reset; point at a "
            "camera for its name; untick a layer to hide it.")
    page.present("scene", '<div class="plot scene" id="fig-scene"></div>'
                 + f'<p class="note">{_e(hint)}' + (f" Note: {_e('; '.join(notes))}." if notes else "") + "</p>")


def _names(run: RunOutputs) -> list[str]:
    if run.sfm and run.sfm.get("image_names"):
        return list(run.sfm["image_names"])
    if run.model is not None:
        return [run.model.images[i].name for i in sorted(run.model.images)]
    return []


def _match_graph(page: _Page) -> None:
    graph = (page.run.sfm or {}).get("match_graph") or {}
    names = _names(page.run)
    pairs = graph.get("pairs")
    if pairs is None or not names:
        page.missing("match-graph", "match_graph.pairs and image_names in report.json (written by raybundle sfm "
                                    "since the report landed)")
        return
    fig = plots.match_graph_figure(names, pairs)
    inl = graph.get("inliers", {})
    note = (f"{graph.get('num_pairs_verified', len(pairs))} of {graph.get('num_pairs_tried', '?')} pairs verified; "
            f"inliers per pair min {inl.get('min', '?')} / median {inl.get('median', '?')} / max "
            f"{inl.get('max', '?')}; {graph.get('num_components', '?')} connected component(s).")
    page.present("match-graph", page.figure("fig-match-graph", fig, "plot square") + f'<p class="note">{_e(note)}</p>')


def _histograms(page: _Page, stats) -> None:
    rec = page.run.model
    if rec is None or not rec.num_points:
        page.missing("histograms", page.run.missing.get("model", "sparse/0/ with points"))
        page.missing("per-image-error", page.run.missing.get("model", "sparse/0/ with points"))
        return
    lengths = np.fromiter((p.track_length for p in rec.points.values()), dtype=np.int64, count=rec.num_points)
    errors = rec.reprojection_errors()
    page.present("histograms", '<div class="row">'
                 + page.figure("fig-track-length", plots.track_length_figure(lengths), "plot half")
                 + page.figure("fig-reprojection-error", plots.error_histogram_figure(errors), "plot half")
                 + "</div>")
    order = _registration_order(page.run)
    names = [rec.images[i].name for i in order]
    err = np.array([stats[i][1] for i in order])
    obs = np.array([stats[i][0] for i in order])
    page.present("per-image-error", page.figure("fig-per-image-error", plots.per_image_error_figure(names, err, obs)))


def _convergence(page: _Page) -> None:
    runs = []
    sfm = page.run.sfm or {}
    title = ""
    if sfm.get("models"):
        adjustments = sfm["models"][0].get("global_bundle_adjustments") or []
        for k, adj in enumerate(adjustments):
            hist = adj.get("history") or []
            if not hist:
                continue
            runs.append({"label": f"global BA {k + 1} ({adj.get('num_images', '?')} images)",
                         "iterations": [h[0] for h in hist], "costs": [h[1] for h in hist],
                         "seconds": [h[2] for h in hist]})
        title = f"Global bundle adjustments of the best model ({len(runs)}; the last drawn strongest)"
    bundle = page.run.bundle
    if bundle and bundle.get("history"):
        hist = bundle["history"]
        runs.append({"label": f"raybundle ba ({bundle.get('linear_solver', '')})",
                     "iterations": [h.get("iteration") for h in hist], "costs": [h.get("cost") for h in hist],
                     "seconds": [h.get("elapsed_seconds") for h in hist]})
        title = title or "Bundle adjustment"
    if not runs:
        page.missing("convergence", "global_bundle_adjustments in report.json, or the history of a raybundle ba "
                                    "--report JSON")
        return
    page.present("convergence", page.figure("fig-convergence", plots.convergence_figure(runs, title)))


def _images(page: _Page, stats) -> None:
    run, options = page.run, page.options
    sfm, rec = run.sfm or {}, run.model
    names = _names(run)
    if not names:
        page.missing("images", "image_names in report.json or sparse/0/")
        page.missing("failures", "report.json of raybundle sfm")
        return
    keypoints = sfm.get("num_keypoints") or []
    matches = np.zeros(len(names), np.int64)
    for i, j, n in ((sfm.get("match_graph") or {}).get("pairs") or []):
        matches[i] += n
        matches[j] += n
    by_name = {rec.images[i].name: i for i in rec.images} if rec is not None else {}
    order = {iid: k + 1 for k, iid in enumerate(_registration_order(run))} if rec is not None else {}
    reasons = sfm.get("unregistered_reasons") or {}
    rows = []
    for k, name in enumerate(names):
        iid = by_name.get(name)
        registered = iid is not None and iid in order
        thumb = thumbnail_data_uri(run.images_dir / name, options.thumbnail_px, options.thumbnail_quality) \
            if run.images_dir is not None else None
        img = f'<img class="thumb" src="{thumb}" alt="{_e(name)}">' if thumb else '<span class="nothumb">–</span>'
        obs, err = stats.get(iid, (0, float("nan"))) if registered else (0, float("nan"))
        status = (f'<span class="ok">registered #{order[iid]}</span>' if registered
                  else f'<span class="bad">not registered</span><div class="why">{_e(reasons.get(name, ""))}</div>')
        rows.append(f"<tr><td>{img}</td><td>{_e(name)}</td><td>{status}</td>"
                    f"<td>{_fmt(keypoints[k]) if k < len(keypoints) else '–'}</td>"
                    f"<td>{_fmt(int(matches[k])) if sfm.get('match_graph') else '–'}</td>"
                    f"<td>{_fmt(obs)}</td><td>{_fmt(err)}</td></tr>")
    head = ("<tr><th></th><th>image</th><th>status</th><th>keypoints</th><th>matches (verified inliers)</th>"
            "<th>observations</th><th>mean error (px)</th></tr>")
    note = "" if run.images_dir is not None else \
        f'<p class="note">No thumbnails: {_e(run.missing.get("thumbnails", "the images folder was not found"))}.</p>'
    page.present("images", f'{note}<div class="scroll"><table class="images">{head}{"".join(rows)}</table></div>')
    failed = sfm.get("failed_images") or {}
    unregistered = [n for n in (sfm.get("unregistered_images") or [])]
    if not sfm:
        page.missing("failures", "report.json of raybundle sfm (failed_images, unregistered_reasons)")
        return
    items = [(os.path.basename(p), "could not be read: " + str(why)) for p, why in failed.items()]
    items += [(n, "not registered: " + str(reasons.get(n, "no reason recorded"))) for n in unregistered]
    if not items:
        page.present("failures", '<p class="ok">Every image was read and registered.</p>')
        return
    body = "".join(f"<tr><td>{_e(n)}</td><td>{_e(why)}</td></tr>" for n, why in items)
    page.present("failures", f'<table class="images"><tr><th>image</th><th>reason</th></tr>{body}</table>')


def _calibration(page: _Page) -> None:
    from raybundle.camera.camera import Camera

    c = page.run.calibration
    if c is None:
        page.missing("calibration", page.run.missing.get("calibration", "a calibrate report"))
        return
    per_view = c.get("per_view_rms_px") or {}
    names = [os.path.basename(k) for k in per_view]
    content = page.figure("fig-calibration-views", plots.per_view_error_figure(names, list(per_view.values())),
                          "plot half")
    try:
        camera = Camera(c["model"], np.asarray(c["params"], dtype=np.float64), int(c["width"]), int(c["height"]))
        content += page.figure("fig-calibration-distortion", plots.distortion_figure(camera), "plot half")
    except (KeyError, TypeError, ValueError) as exc:
        content += f'<p class="missing">No distortion field: the camera does not read ({_e(exc)}).</p>'
    std = c.get("std") or {}
    rows = [(n, f"{v:.6g}" + (f" ± {std[n]:.2g}" if isinstance(std.get(n), int | float) else ""))
            for n, v in zip(c.get("param_names", []), c.get("params", []), strict=False)]
    page.present("calibration", f'<div class="row">{content}</div>{_table(rows)}')


_X_KEYS = ("step", "iteration", "iter", "epoch", "seconds", "elapsed_seconds", "time", "elapsed")


def psnr_curve(report: dict) -> tuple[list[float], list[float], str] | None:
    """(x, PSNR, x label) of the longest PSNR series in a NeRF report, whatever shape it has: a list of records
    with a "psnr…" key (x from a step / iteration / time key), or a list of numbers or of [x, psnr] pairs."""
    best = None

    def consider(x, y, label):
        nonlocal best
        if len(y) >= 1 and (best is None or len(y) > len(best[1])):
            best = (x, y, label)

    def visit(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if "psnr" in str(key).lower() and isinstance(value, list) and value:
                    if all(isinstance(v, int | float) for v in value):
                        consider(list(range(len(value))), list(value), "evaluation")
                    elif all(isinstance(v, list | tuple) and len(v) == 2 for v in value):
                        consider([v[0] for v in value], [v[1] for v in value], "step")
                visit(value)
        elif isinstance(node, list) and node and all(isinstance(v, dict) for v in node):
            keys = [k for k in node[0] if "psnr" in str(k).lower()]
            rows = [r for r in node if keys and isinstance(r.get(keys[0]), int | float)]
            if rows:
                xkey = next((k for k in _X_KEYS if k in rows[0]), None)
                x = [r.get(xkey) for r in rows] if xkey else list(range(len(rows)))
                consider(x, [r[keys[0]] for r in rows], xkey or "record")
            for v in node:
                visit(v)

    visit(report)
    return best


def _nerf(page: _Page) -> None:
    run, options = page.run, page.options
    if run.nerf is None and not run.nerf_renders:
        page.missing("nerf", run.missing.get("nerf", "a NeRF report"))
        return
    content = ""
    curve = psnr_curve(run.nerf) if run.nerf else None
    if curve is not None:
        content += page.figure("fig-nerf-psnr", plots.psnr_figure(*curve))
    scalars = [(k, _fmt(v, 3)) for k, v in (run.nerf or {}).items() if isinstance(v, int | float)
               and not isinstance(v, bool)]
    if scalars:
        content += _table(scalars[:16])
    thumbs = [(p.name, thumbnail_data_uri(p, 2 * options.thumbnail_px, options.thumbnail_quality))
              for p in run.nerf_renders[:8]]
    if thumbs:
        content += '<div class="gallery">' + "".join(
            f'<figure><img src="{uri}" alt="{_e(n)}"><figcaption>{_e(n)}</figcaption></figure>'
            for n, uri in thumbs if uri) + "</div>"
    page.present("nerf", content or '<p class="note">A NeRF report without a PSNR curve or renderings.</p>')


# ------------------------------------------------------------------------------------------------------ page
_CSS = """
:root{--fg:#1d2430;--muted:#5d6675;--line:#e3e6ea;--accent:#3b6ea5;--bad:#b3261e;--ok:#2e7d32}
*{box-sizing:border-box}body{margin:0;font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;
color:var(--fg);background:#f6f7f9}header{background:#1d2430;color:#fff;padding:14px 28px}
header h1{margin:0;font-size:20px;font-weight:600}header .sub{color:#aab4c3;font-size:13px}
nav{position:sticky;top:0;z-index:5;background:#fff;border-bottom:1px solid var(--line);padding:6px 28px;
display:flex;flex-wrap:wrap;gap:4px 14px}nav a{color:var(--accent);text-decoration:none;font-size:13px}
nav a.missing{color:#9aa3ae;text-decoration:line-through}main{max-width:1280px;margin:0 auto;padding:12px 28px 40px}
section{scroll-margin-top:44px;background:#fff;border:1px solid var(--line);border-radius:8px;padding:14px 18px;
margin:14px 0}
section h2{margin:0 0 10px;font-size:17px}section h3{font-size:14px;margin:14px 0 6px}
table{border-collapse:collapse}table.kv th{text-align:left;font-weight:500;color:var(--muted);padding:3px 18px 3px 0}
table.kv td{padding:3px 0}table.images{width:100%}table.images th{text-align:left;font-weight:600;
border-bottom:2px solid var(--line);padding:6px 8px;position:sticky;top:0;background:#fff}
table.images td{border-bottom:1px solid var(--line);padding:4px 8px;vertical-align:middle}
.scroll{max-height:640px;overflow:auto}.thumb{display:block;max-height:90px;border-radius:3px}
.ok{color:var(--ok)}.bad{color:var(--bad)}.why{color:var(--muted);font-size:12px;max-width:420px}
.missing{color:var(--muted);font-style:italic}.note{color:var(--muted);font-size:12px;margin:6px 0 0}
.plot{width:100%;min-height:340px}.scene{height:620px;border-radius:6px;overflow:hidden;position:relative;
background:#14181f}.scene canvas{display:block;touch-action:none;cursor:grab}
.rb-legend{position:absolute;top:8px;left:8px;background:rgba(0,0,0,.45);color:#dde;font-size:12px;padding:6px 9px;
border-radius:4px;display:flex;flex-direction:column;gap:2px}.rb-legend label{cursor:pointer;user-select:none}
.rb-colorbar{position:absolute;bottom:10px;right:12px;color:#ccd;font-size:11px;display:grid;
grid-template-columns:auto auto;gap:0 8px;background:rgba(0,0,0,.45);padding:5px 8px;border-radius:4px}
.rb-colorbar span:first-child{grid-column:1/3}.rb-colorbar i{grid-column:1/3;height:10px;width:160px;border-radius:2px}
.rb-colorbar span:last-child{text-align:right}.rb-tip{position:absolute;display:none;pointer-events:none;
background:rgba(255,255,255,.92);color:#1d2430;font-size:12px;padding:2px 6px;border-radius:3px;white-space:nowrap}
.rb-nogl{color:#ccd;padding:20px}
.row{display:flex;flex-wrap:wrap;gap:12px}.half{flex:1 1 440px;min-width:0}
.gallery{display:flex;flex-wrap:wrap;gap:10px}.gallery figure{margin:0}.gallery img{max-height:220px;border-radius:3px}
.gallery figcaption{font-size:12px;color:var(--muted)}footer{color:var(--muted);font-size:12px;text-align:center;
padding:10px}
"""

# Draws every plotly figure and marks the page ready (data-ready on <body>, for tests and for the timing of the
# benchmark) once they and the 3-D view's first frame are drawn, and data-complete once the 3-D view has drawn every
# point (its second frame). The 3-D view is not plotly's: ``scene3d.js``, which runs before plotly.js is parsed.
_LOADER = """
(function () {
  function mark(name) { document.body.setAttribute(name, String(performance.now())); }
  var figures = JSON.parse(document.getElementById('rb-figures').textContent);
  var config = {responsive: true, displaylogo: false};
  var pending = Object.keys(figures).map(function (id) {
    var fig = figures[id];
    return Plotly.newPlot(document.getElementById(id), fig.data, fig.layout, config);
  });
  Promise.all(pending.concat([window.rbScene || Promise.resolve()])).then(function () {
    mark('data-ready');
    return window.rbSceneComplete || Promise.resolve();
  }).then(function () { mark('data-complete'); });
})();
"""


def _render(page: _Page, title: str, subtitle: str) -> str:
    from plotly.offline import get_plotlyjs

    nav = "".join(f'<a href="#{sid}" class="{"" if page.status[sid] == "present" else "missing"}">{_e(head)}</a>'
                  for sid, head in SECTIONS)
    state = {sid: "present" if page.status[sid] == "present" else "missing" for sid, _ in SECTIONS}
    sections = "".join(f'<section id="{sid}" class="section" data-status="{state[sid]}">'
                       f"<h2>{_e(head)}</h2>{page.body[sid]}</section>" for sid, head in SECTIONS)
    figures = json.dumps(_finite(page.figures), allow_nan=False, separators=(",", ":")).replace("</", "<\\/")
    scene = ""
    if page.scene is not None:
        payload = json.dumps(_finite(page.scene), allow_nan=False, separators=(",", ":")).replace("</", "<\\/")
        scene = (f'<script type="application/json" id="rb-scene">{payload}</script>'
                 f"<script>{scene3d.RENDERER_JS}</script>")
    from raybundle._version import __version__

    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<link rel=\"icon\" href=\"data:,\"><title>{_e(title)}</title><style>{_CSS}</style>"
        "</head><body>"
        f"<header><h1>{_e(title)}</h1><div class=\"sub\">{_e(subtitle)}</div></header><nav>{nav}</nav>"
        f"<main>{sections}</main><footer>raybundle {_e(__version__)} · one self-contained file, no network "
        "needed</footer>"
        # The 3-D view first, then plotly.js: the browser shows the tables, thumbnails and the 3-D view while it
        # compiles the 4.8 MB script (about two seconds on a first visit on a slow machine), then the 2-D figures
        # fill in.
        + scene
        + f"<script>{get_plotlyjs()}</script>"
        f"<script type=\"application/json\" id=\"rb-figures\">{figures}</script><script>{_LOADER}</script>"
        "</body></html>\n")


def build_report(run: RunOutputs, options: ReportOptions | None = None) -> tuple[str, ReportSummary]:
    """The HTML text of the report of ``run`` and its summary (path and size left empty)."""
    options = options or ReportOptions()
    options.check()
    page = _Page(run, options)
    stats = image_statistics(run.model) if run.model is not None else {}
    _summary(page)
    _scene(page)
    _match_graph(page)
    _histograms(page, stats)
    _convergence(page)
    _images(page, stats)
    _calibration(page)
    _nerf(page)
    name = run.folder.resolve().name
    stamp = time.strftime("%Y-%m-%d %H:%M", time.localtime())
    text = _render(page, f"raybundle report: {name}", f"{run.folder} · generated {stamp}")
    summary = ReportSummary("", len(text.encode("utf-8")), 0.0, dict(page.status), page.points_shown,
                            page.points_total)
    return text, summary


def write_report(folder: str | os.PathLike, path: str | os.PathLike | None = None,
                 options: ReportOptions | None = None, shown_as: str | os.PathLike | None = None) -> ReportSummary:
    """Write the report of the run in ``folder`` to ``path`` (default ``folder/report.html``), atomically.

    ``shown_as``: the folder the page names (default ``folder``); ``raybundle sfm`` reports its staging folder
    before it swaps the outputs into the run folder, and names the run folder.

    Raises MissingInputError when the folder holds no run (the message says what was looked for), ImportError
    without plotly (the ``report`` extra), OSError when the file cannot be written.
    """
    from raybundle.io.atomic import atomic_write

    start = time.perf_counter()
    run = load_run(folder)
    if shown_as is not None:
        run.folder = Path(shown_as)
    text, summary = build_report(run, options)
    target = os.fspath(path) if path is not None else os.path.join(os.fspath(folder), "report.html")
    with atomic_write(target) as fh:
        fh.write(text)
    summary.path = target
    summary.size_bytes = os.path.getsize(target)
    summary.seconds = time.perf_counter() - start
    return summary
