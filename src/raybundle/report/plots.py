"""The interactive figures of the HTML report, as plotly figure dictionaries (``{"data": [...], "layout": {...}}``).

They are plain dicts, not ``plotly.graph_objects``: building them needs no plotly import, and the page hands them
to plotly.js as they are. Large arrays travel as plotly.js typed arrays (``{"dtype": "f4", "bdata": base64}``),
which keeps a large heat map compact. The 3-D view is not a plotly figure: ``raybundle.report.scene3d`` builds it
from the frusta and the up direction defined here.
"""

from __future__ import annotations

import base64

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3

# The palette of the report's 2-D figures and its dark 3-D scene.
ACCENT = "#3b6ea5"
SCENE_BACKGROUND = "#14181f"
_AXIS = {"gridcolor": "#e3e6ea", "zerolinecolor": "#c9ced6"}
_MARGIN = {"l": 60, "r": 20, "t": 40, "b": 50}
# plotly.js knows only a few colour scales by name (not matplotlib's); these are matplotlib's plasma and magma,
# sampled.
PLASMA = [[0.0, "#0d0887"], [0.2, "#6a00a8"], [0.4, "#b12a90"], [0.6, "#e16462"], [0.8, "#fca636"],
          [1.0, "#f0f921"]]
MAGMA = [[0.0, "#000004"], [0.2, "#3b0f70"], [0.4, "#8c2981"], [0.6, "#de4968"], [0.8, "#fe9f6d"],
         [1.0, "#fcfdbf"]]


def typed(values, dtype: str = "f4") -> dict:
    """A plotly.js typed array of ``values`` (any shape; 2-D arrays keep their shape)."""
    arr = np.ascontiguousarray(values, dtype={"f4": np.float32, "f8": np.float64, "i4": np.int32,
                                              "u1": np.uint8}[dtype])
    out = {"dtype": dtype, "bdata": base64.b64encode(arr.tobytes()).decode("ascii")}
    if arr.ndim > 1:
        out["shape"] = ",".join(str(n) for n in arr.shape)
    return out


def subsample(count: int, limit: int, seed: int = 0) -> np.ndarray:
    """Sorted indices of at most ``limit`` of ``count`` items, a seeded uniform sample (all of them when fewer)."""
    if count <= limit:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, size=limit, replace=False))


def frustum_size(points: np.ndarray, centers: np.ndarray) -> float:
    """Depth of the drawn frusta: half the median distance from a camera centre (C, 3) to its nearest neighbour,
    so that neighbours do not overlap, at most a tenth of the robust extent of points (N, 3) and cameras
    together; a twentieth of that extent with a single camera."""
    everything = np.vstack([points, centers]) if len(points) or len(centers) else np.zeros((0, 3))
    extent = 0.0
    if len(everything) >= 2:
        extent = float(np.linalg.norm(np.percentile(everything, 98, axis=0) - np.percentile(everything, 2, axis=0)))
    if len(centers) >= 2:
        dist = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=2)
        np.fill_diagonal(dist, np.inf)
        spacing = 0.5 * float(np.median(dist.min(axis=1)))
        size = min(spacing, 0.1 * extent) if extent > 0 else spacing
        if size > 0:
            return size
    return 0.05 * extent if extent > 0 else 1.0


def scene_up(poses: list[Rigid3]) -> np.ndarray:
    """The world direction that looks "up" in the photographs: minus the mean of the cameras' y axes (y points
    down in a camera), or +z without cameras."""
    if not poses:
        return np.array([0.0, 0.0, 1.0])
    up = -np.mean([p.rotation[1] for p in poses], axis=0)
    norm = np.linalg.norm(up)
    return up / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def frusta_segments(cameras: list[Camera], poses: list[Rigid3], size: float) -> tuple[np.ndarray, np.ndarray]:
    """Line segments of every camera's viewing pyramid for one plotly line trace: vertices (S, 3) with a NaN row
    after each segment (a gap), and the index of the camera each row belongs to (S,)."""
    from raybundle.io.ply import camera_frustum_wireframe

    rows, owner = [], []
    for k, (cam, pose) in enumerate(zip(cameras, poses, strict=True)):
        wire = camera_frustum_wireframe(cam, pose, size)
        for a, b in wire.edges:
            rows += [wire.vertices[a], wire.vertices[b], np.full(3, np.nan)]
            owner += [k, k, k]
    if not rows:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.array(rows), np.array(owner)


def _layout(title: str, xtitle: str, ytitle: str, **extra) -> dict:
    return {"title": {"text": title, "x": 0.02, "font": {"size": 14}}, "margin": _MARGIN, "height": 340,
            "plot_bgcolor": "white", "xaxis": {"title": {"text": xtitle}, **_AXIS},
            "yaxis": {"title": {"text": ytitle}, **_AXIS}, "bargap": 0.05, **extra}


def match_graph_figure(names: list[str], pairs: list[list[int]]) -> dict:
    """Heat map of the verified inliers of each image pair: names (I,), pairs [[i, j, inliers], ...]."""
    n = len(names)
    z = np.full((n, n), np.nan)
    for i, j, count in pairs:
        z[i, j] = z[j, i] = count
    labels = [f"{k + 1}: {name}" for k, name in enumerate(names)]
    trace = {"type": "heatmap", "z": typed(z), "x": labels, "y": labels, "colorscale": "Viridis",
             "colorbar": {"title": {"text": "inliers"}}, "hoverongaps": False,
             "hovertemplate": "%{y}<br>%{x}<br>%{z} inliers<extra></extra>"}
    side = int(min(max(340, 14 * n + 120), 900))
    layout = _layout(f"Verified inliers per image pair ({len(pairs)} pairs)", "", "", height=side)
    ticks = {"showticklabels": n <= 60, "tickfont": {"size": 9}}
    layout["xaxis"] = {**ticks, "scaleanchor": "y", "constrain": "domain"}
    layout["yaxis"] = {**ticks, "autorange": "reversed", "constrain": "domain"}
    layout["margin"] = {"l": 140 if n <= 60 else 40, "r": 20, "t": 40, "b": 140 if n <= 60 else 40}
    return {"data": [trace], "layout": layout}


def track_length_figure(lengths: np.ndarray) -> dict:
    """Bar chart of how many points have each track length (lengths (P,) int)."""
    counts = np.bincount(lengths.astype(np.int64)) if len(lengths) else np.zeros(0, np.int64)
    x = np.flatnonzero(counts)
    trace = {"type": "bar", "x": x.tolist(), "y": counts[x].tolist(), "marker": {"color": ACCENT},
             "hovertemplate": "%{y} points seen in %{x} images<extra></extra>"}
    mean = float(np.mean(lengths)) if len(lengths) else 0.0
    return {"data": [trace], "layout": _layout(f"Track length (mean {mean:.2f})", "images per point", "points")}


def error_histogram_figure(errors: np.ndarray, bins: int = 60) -> dict:
    """Histogram of reprojection errors (M,) px up to the 99.5th percentile; the rest is counted in the title."""
    if not len(errors):
        return {"data": [], "layout": _layout("Reprojection error (no observations)", "px", "observations")}
    top = float(np.percentile(errors, 99.5)) or float(errors.max()) or 1.0
    counts, edges = np.histogram(errors, bins=bins, range=(0.0, top))
    beyond = int(np.count_nonzero(errors > top))
    trace = {"type": "bar", "x": (0.5 * (edges[1:] + edges[:-1])).tolist(), "y": counts.tolist(),
             "width": float(edges[1] - edges[0]), "marker": {"color": ACCENT},
             "hovertemplate": "%{x:.3f} px: %{y}<extra></extra>"}
    title = (f"Reprojection error (mean {float(np.mean(errors)):.3f} px, median {float(np.median(errors)):.3f} px"
             + (f"; {beyond} beyond {top:.2f} px" if beyond else "") + ")")
    return {"data": [trace], "layout": _layout(title, "error (px)", "observations")}


def per_image_error_figure(names: list[str], errors: np.ndarray, observations: np.ndarray) -> dict:
    """Mean reprojection error of each registered image (names (I,), errors (I,) px, observations (I,))."""
    trace = {"type": "bar", "x": names, "y": np.round(errors, 4).tolist(), "marker": {"color": ACCENT},
             "customdata": observations.tolist(),
             "hovertemplate": "%{x}<br>%{y:.3f} px over %{customdata} observations<extra></extra>"}
    layout = _layout("Mean reprojection error per image", "", "error (px)")
    layout["xaxis"]["tickangle"] = -45 if len(names) > 12 else 0
    layout["xaxis"]["showticklabels"] = len(names) <= 80
    return {"data": [trace], "layout": layout}


def convergence_figure(runs: list[dict], title: str) -> dict:
    """Cost against iteration (left) and against time (right) of bundle adjustments: runs [{"label",
    "iterations", "costs", "seconds"}, ...], oldest first; the last is drawn strongest."""
    data = []
    for k, run in enumerate(runs):
        last = k == len(runs) - 1
        shade = 0.25 + 0.6 * (k / max(len(runs) - 1, 1))
        style = {"color": ACCENT if last else f"rgba(59,110,165,{shade:.2f})", "width": 2.5 if last else 1}
        common = {"type": "scatter", "mode": "lines+markers" if last else "lines", "line": style,
                  "name": run["label"], "legendgroup": str(k), "showlegend": last or len(runs) <= 6,
                  "marker": {"size": 4}}
        data.append({**common, "x": run["iterations"], "y": run["costs"], "xaxis": "x", "yaxis": "y"})
        data.append({**common, "x": run["seconds"], "y": run["costs"], "xaxis": "x2", "yaxis": "y2",
                     "showlegend": False})
    layout = _layout(title, "", "")
    layout.update({"xaxis": {"domain": [0, 0.47], "title": {"text": "iteration"}, **_AXIS},
                   "yaxis": {"type": "log", "title": {"text": "cost (½ Σ squared residuals)"}, **_AXIS},
                   "xaxis2": {"domain": [0.53, 1], "anchor": "y2", "title": {"text": "seconds"}, **_AXIS},
                   "yaxis2": {"type": "log", "anchor": "x2", **_AXIS}, "height": 360,
                   "legend": {"orientation": "h", "y": -0.25}})
    return {"data": data, "layout": layout}


def per_view_error_figure(names: list[str], rms: list[float]) -> dict:
    """Bar chart of a calibration's RMS reprojection error per board view."""
    trace = {"type": "bar", "x": names, "y": list(rms), "marker": {"color": ACCENT},
             "hovertemplate": "%{x}<br>%{y:.4f} px<extra></extra>"}
    layout = _layout("RMS reprojection error per view", "", "RMS (px)")
    layout["xaxis"]["tickangle"] = -45 if len(names) > 10 else 0
    return {"data": [trace], "layout": layout}


def distortion_displacement(camera: Camera, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Where the lens moves the pixels of an ideal pinhole image: grid pixels (G, 2) every ``step`` px and the
    displacement (G, 2) px from each to its distorted position (the camera's projection of the same ray)."""
    from raybundle.camera.models import get_camera_model
    from raybundle.camera.projection import project_general

    g = get_camera_model(camera.model).expand @ camera.params
    u, v = np.meshgrid(np.arange(0, camera.width + 1, step, dtype=np.float64),
                       np.arange(0, camera.height + 1, step, dtype=np.float64))
    grid = np.column_stack([u.ravel(), v.ravel()])
    rays = np.column_stack([(grid[:, 0] - g[2]) / g[0], (grid[:, 1] - g[3]) / g[1], np.ones(len(grid))])
    distorted = project_general(np.broadcast_to(g, (len(grid), 8)).copy(), rays)
    return grid, distorted - grid


def distortion_figure(camera: Camera) -> dict:
    """The distortion field of a camera: the displacement's magnitude as a heat map, and arrows (scaled to be
    seen) on a coarser grid."""
    fine = max(camera.width, camera.height) // 60 or 1
    _, shift = distortion_displacement(camera, fine)
    nu = len(np.arange(0, camera.width + 1, fine))
    magnitude = np.linalg.norm(shift, axis=1).reshape(-1, nu)
    coarse = max(camera.width, camera.height) // 14 or 1
    agrid, ashift = distortion_displacement(camera, coarse)
    longest = float(np.max(np.linalg.norm(ashift, axis=1))) if len(ashift) else 0.0
    scale = 0.9 * coarse / longest if longest > 0 else 1.0
    seg = np.full((3 * len(agrid), 2), np.nan)
    seg[0::3], seg[1::3] = agrid, agrid + scale * ashift
    data = [{"type": "heatmap", "z": typed(magnitude), "x0": 0, "dx": fine, "y0": 0, "dy": fine,
             "colorscale": MAGMA, "colorbar": {"title": {"text": "px"}},
             "hovertemplate": "(%{x}, %{y}): %{z:.2f} px<extra></extra>"},
            {"type": "scatter", "mode": "lines", "x": typed(seg[:, 0]), "y": typed(seg[:, 1]),
             "line": {"color": "white", "width": 1.2}, "hoverinfo": "skip", "showlegend": False},
            {"type": "scatter", "mode": "markers", "x": typed(agrid[:, 0]), "y": typed(agrid[:, 1]),
             "marker": {"color": "white", "size": 3}, "hoverinfo": "skip", "showlegend": False}]
    layout = _layout(f"Distortion field (largest shift {float(magnitude.max()):.1f} px; arrows ×{scale:.1f})",
                     "u (px)", "v (px)", height=420)
    layout["yaxis"].update({"autorange": "reversed", "scaleanchor": "x"})
    return {"data": data, "layout": layout}


def psnr_figure(x: list[float], psnr: list[float], xlabel: str, label: str = "PSNR") -> dict:
    trace = {"type": "scatter", "mode": "lines+markers", "x": x, "y": psnr, "name": label,
             "line": {"color": ACCENT}}
    return {"data": [trace], "layout": _layout("NeRF: PSNR during training", xlabel, "PSNR (dB)")}
