"""The static figures (PNG) of the command line, in one place: the picture of a sparse model (``raybundle sfm``'s
reconstruction.png) and the three views of a factorized shape (``raybundle factorize``'s shape.png).

Each builds a ``matplotlib.figure.Figure`` on its own Agg canvas: no ``pyplot``, no ``matplotlib.use`` and no
figure left registered, so a caller's matplotlib session (backend, rcParams, open figures) is untouched. The
interactive figures of the HTML report are in ``raybundle.report.plots``.
"""

from __future__ import annotations

import os

import numpy as np

from raybundle.scene.reconstruction import Reconstruction


def _robust_extent(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 2nd–98th percentile box of the points (padded), so that a few far-away points do not shrink the
    picture."""
    lo, hi = np.percentile(points, [2, 98], axis=0)
    pad = 0.1 * np.maximum(hi - lo, 1e-9)
    return lo - pad, hi + pad


def _new_figure(figsize: tuple[float, float], **kwargs):
    """A Figure with its own Agg canvas, not pyplot: no global backend switch and no figure left registered."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def _save_png(fig, path: str | os.PathLike, dpi: int) -> None:
    from raybundle.io.atomic import atomic_write

    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)


def plot_reconstruction(rec: Reconstruction, path: str | os.PathLike, title: str = "") -> None:
    """Write a PNG with a top view (x–z, the ground plane of a y-down camera) and an oblique 3D view."""
    ids = rec.registered_image_ids()
    X = np.stack([p.xyz for p in rec.points.values()]) if rec.points else np.zeros((0, 3))
    colors = np.stack([p.color for p in rec.points.values()]) / 255.0 if rec.points else np.zeros((0, 3))
    poses = [rec.images[i].cam_from_world for i in ids]
    centers = np.stack([p.inverse().translation for p in poses]) if poses else np.zeros((0, 3))
    axes_z = np.stack([p.rotation[2] for p in poses]) if poses else np.zeros((0, 3))  # viewing directions
    lo, hi = _robust_extent(X) if len(X) else (np.zeros(3) - 1, np.zeros(3) + 1)
    if len(centers):  # every camera stays in the picture
        pad = 0.05 * np.maximum(hi - lo, 1e-9)
        lo, hi = np.minimum(lo, centers.min(axis=0) - pad), np.maximum(hi, centers.max(axis=0) + pad)
    arrow = 0.08 * float(np.max(hi - lo))
    keep = np.all((X >= lo) & (X <= hi), axis=1) if len(X) else np.zeros(0, bool)

    fig = _new_figure((12, 5.5))
    top = fig.add_subplot(1, 2, 1)
    top.scatter(X[keep, 0], X[keep, 2], s=1.5, c=colors[keep], linewidths=0)
    top.scatter(centers[:, 0], centers[:, 2], s=25, c="crimson", marker="^", label="cameras")
    for c, d in zip(centers, axes_z, strict=True):
        top.plot([c[0], c[0] + arrow * d[0]], [c[2], c[2] + arrow * d[2]], color="crimson", lw=1)
    top.set_xlim(lo[0], hi[0])
    top.set_ylim(lo[2], hi[2])
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("x")
    top.set_ylabel("z")
    top.set_title("top view")
    top.legend(loc="upper right", fontsize=8)

    oblique = fig.add_subplot(1, 2, 2, projection="3d")
    # Plot (x, z, −y) so that "up" (−y for cameras with y down) is up on the page.
    oblique.scatter(X[keep, 0], X[keep, 2], -X[keep, 1], s=1.0, c=colors[keep], linewidths=0, depthshade=False)
    oblique.scatter(centers[:, 0], centers[:, 2], -centers[:, 1], s=25, c="crimson", marker="^")
    for c, d in zip(centers, axes_z, strict=True):
        oblique.plot([c[0], c[0] + arrow * d[0]], [c[2], c[2] + arrow * d[2]], [-c[1], -c[1] - arrow * d[1]],
                     color="crimson", lw=1)
    oblique.set_xlim(lo[0], hi[0])
    oblique.set_ylim(lo[2], hi[2])
    oblique.set_zlim(-hi[1], -lo[1])
    oblique.view_init(elev=25, azim=-60)
    oblique.set_title("oblique view")
    fig.suptitle(title or f"{len(ids)} cameras, {len(X)} points")
    fig.tight_layout()
    _save_png(fig, path, dpi=110)


def plot_point_views(path: str | os.PathLike, points: np.ndarray, title: str = "") -> None:
    """Write a PNG of points (N, 3) seen from the front (x, y), the top (x, z) and the side (z, y), coloured by z.

    The axes follow the camera convention of the first frame: x right, y down, z forward."""
    fig = _new_figure((12, 4.2), layout="constrained")
    for k, (name, a, b) in enumerate((("front (x, y)", 0, 1), ("top (x, z)", 0, 2), ("side (z, y)", 2, 1))):
        ax = fig.add_subplot(1, 3, k + 1)
        ax.scatter(points[:, a], points[:, b], s=4, c=points[:, 2], cmap="viridis")
        ax.set(title=name, xlabel="xyz"[a], ylabel="xyz"[b], aspect="equal")
        if b == 1:
            ax.invert_yaxis()
    fig.suptitle(title)
    _save_png(fig, path, dpi=100)
