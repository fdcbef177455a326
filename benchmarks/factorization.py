"""Tomasi–Kanade factorization on the CMU hotel sequence (51 frames, 491 tracked points).

Run ``python benchmarks/factorization.py`` (``--out DIR``, default benchmarks/results). It writes
``factorization.md`` (residual RMS, timings, singular values, the check against a plain numpy rank-3 SVD fit, the
missing-data variant on 30% of the entries removed) and ``factorization_hotel.png`` (the model M S + t reprojected
over frames 0 and 50: measured points as circles, reprojections as crosses).

Timings are the median of ``--repeats`` calls (``time.perf_counter`` around the call alone, after one untimed call),
with numpy's BLAS limited to 1 thread.
"""

from __future__ import annotations

import os

# One BLAS thread: the matrices are small (102 × 491), and on a shared 2-core machine a second thread mostly waits
# (measured: 5 ms per SVD with 1 thread, 25–170 ms with 2 under load).
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # before numpy creates its pool
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import io  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.linalg import orthogonal_procrustes  # noqa: E402

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _common import _atomic_write_bytes, _atomic_write_text, base_environment, datasets_dir, load_text  # noqa: E402

from raybundle.factorization import FactorizationOptions, factorize, factorize_missing  # noqa: E402
from raybundle.io.images import read_image  # noqa: E402
from raybundle.io.tracks import read_tracks  # noqa: E402

DATA = "cmu_hotel_tracked_points"  # under $RAYBUNDLE_DATASETS
MISSING_FRACTION, MISSING_SEED = 0.3, 0
SHOWN_FRAMES = (0, 50)


def timed(fn, repeats: int):
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def numpy_rank3_rms(w: np.ndarray) -> float:
    """The independent check: 2D RMS of the rank-3 truncation of the row-centred W, straight from numpy's SVD."""
    c = w - w.mean(axis=1, keepdims=True)
    u, s, vt = np.linalg.svd(c, full_matrices=False)
    return float(np.sqrt(np.sum((c - (u[:, :3] * s[:3]) @ vt[:3]) ** 2) / (w.size // 2)))


def draw(path: Path, data: Path, w: np.ndarray, model: np.ndarray, title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = w.shape[0] // 2
    fig = Figure(figsize=(12, 5.6), layout="constrained")
    FigureCanvasAgg(fig)
    for k, frame in enumerate(SHOWN_FRAMES):
        ax = fig.add_subplot(1, 2, k + 1)
        # imshow puts pixel centres on integer coordinates: raybundle's convention (read_tracks made W 0-based).
        ax.imshow(read_image(data / "images" / f"hotel.seq{frame}.png"), cmap="gray")
        ax.scatter(w[frame], w[f + frame], s=22, facecolors="none", edgecolors="lime", linewidths=0.8,
                   label="measured")
        ax.scatter(model[frame], model[f + frame], s=14, marker="x", c="red", linewidths=0.8, label="M S + t")
        err = np.hypot(w[frame] - model[frame], w[f + frame] - model[f + frame])
        ax.set_title(f"frame {frame}: RMS {np.sqrt(np.mean(err**2)):.2f} px, max {err.max():.1f} px", fontsize=10)
        ax.set_axis_off()
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(title, fontsize=11)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    _atomic_write_bytes(path, buf.getvalue())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    data = datasets_dir(DATA)
    tracks = read_tracks(data / "point_trajectory.mat")
    w, num_frames, num_points = tracks.w, tracks.num_frames, tracks.num_points
    ortho, t_ortho = timed(lambda: factorize(w), args.repeats)
    scaled, t_scaled = timed(lambda: factorize(w, FactorizationOptions(camera="scaled_orthographic")), args.repeats)
    check, t_numpy = timed(lambda: numpy_rank3_rms(w), args.repeats)
    mask = np.random.default_rng(MISSING_SEED).random(tracks.mask.shape) >= MISSING_FRACTION
    gappy = np.where(np.vstack([mask, mask]), w, np.nan)
    als, t_als = timed(lambda: factorize_missing(gappy, mask), max(3, args.repeats // 4))
    model = ortho.reproject()
    err = np.hypot(*(w - model).reshape(2, num_frames, num_points))
    # The ALS model predicts the removed entries too: their error says how well the gaps are filled.
    gap_err = np.hypot(*(w - als.reproject()).reshape(2, num_frames, num_points))[~mask]
    align, _ = orthogonal_procrustes(als.shape, ortho.shape)  # reflection allowed: the depth reversal ambiguity
    shape_diff = float(np.sqrt(np.mean(np.sum((als.shape @ align - ortho.shape) ** 2, axis=1))))
    sv = ortho.singular_values
    worst = np.argsort(err.max(axis=0))[::-1]
    trimmed = factorize(w[:, np.setdiff1d(np.arange(num_points), worst[:10])])
    draw(args.out / "factorization_hotel.png", data, w, model,
         f"CMU hotel, Tomasi–Kanade rank-3 (orthographic): residual RMS {ortho.residual_rms_px:.3f} px over "
         f"{num_frames} frames × {num_points} points")

    env = base_environment(["raybundle", "numpy", "scipy"])
    rows = [
        ("factorize, orthographic", ortho, t_ortho),
        ("factorize, scaled_orthographic", scaled, t_scaled),
        (f"factorize_missing, {100 * MISSING_FRACTION:.0f}% removed (seed {MISSING_SEED})", als, t_als),
    ]
    lines = [
        "# Factorization: Tomasi–Kanade on the CMU hotel sequence\n",
        f"- **Date**: {env['date']}; **machine**: {env['cpu']}, {env['logical_cores']} logical cores, load average "
        f"at start {load_text(env)}",
        f"- **Versions**: raybundle {env['versions']['raybundle']} (git {env['git_commit']}"
        f"{', dirty' if env['git_dirty'] else ''}), numpy {env['versions']['numpy']}, "
        f"scipy {env['versions']['scipy']}; BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}",
        f"- **Data**: `point_trajectory.mat` (Xs, Ys: {num_frames} frames × {num_points} points, complete), read "
        "with `read_tracks` (MATLAB's 1-based pixels shifted to raybundle's 0-based convention; the fit does not "
        "depend on the shift).",
        "- **Residual RMS** = sqrt(mean over observations of |x − x̂|²), the 2D distance in pixels between each "
        "measured point and M S + t. Per coordinate it is that / √2.",
        f"- **Times**: median of {args.repeats} calls ({max(3, args.repeats // 4)} for the ALS), after one "
        "untimed call.\n",
        "| method | residual RMS px | time ms | sweeps | PD fallback | max abs(i·j) | scales (min–max) |",
        "|---|---:|---:|---:|---|---:|---|",
    ]
    for name, r, t in rows:
        lines.append(f"| {name} | {r.residual_rms_px:.4f} | {1e3 * t:.2f} | {r.iterations} | "
                     f"{'yes' if r.used_pd_fallback else 'no'} | {np.abs(np.sum(r.rows_i * r.rows_j, 1)).max():.4f}"
                     f" | {r.scales.min():.4f}–{r.scales.max():.4f} |")
    lines += [
        f"| numpy `linalg.svd` of the row-centred W, rank-3 truncation (independent check) | {check:.4f} | "
        f"{1e3 * t_numpy:.2f} | — | — | — | — |\n",
        f"**Check**: |raybundle − numpy| = {abs(ortho.residual_rms_px - check):.2e} px (the metric upgrade is an "
        "invertible 3×3 change of basis, so it must leave the rank-3 fit unchanged).\n",
        f"**Singular values** of the registered W (first 8): {', '.join(f'{s:.1f}' for s in sv[:8])}. "
        f"σ3/σ1 = {sv[2] / sv[0]:.4f}, σ3/σ4 = {sv[2] / sv[3]:.2f}: a clear third dimension, but no clean gap after "
        f"it. Without the 10 worst tracks (below) σ3/σ4 = {trimmed.singular_values[2] / trimmed.singular_values[3]:.2f}"
        ": most of σ4 comes from a few bad tracks, the rest from perspective the affine model cannot express.\n",
        f"**Residual distribution** (complete data, orthographic): median {np.median(err):.2f} px, 90th percentile "
        f"{np.percentile(err, 90):.2f} px, max {err.max():.2f} px. Worst tracks (largest error over the frames): "
        + ", ".join(f"point {p} {err[:, p].max():.1f} px" for p in np.argsort(err.max(axis=0))[::-1][:3])
        + " (the first is a tracking error: the model has no freedom to follow it, and it stands off the walls "
        "in the `raybundle factorize` shape plot). Per-frame RMS, frames 0–50: "
        + " ".join(f"{v:.1f}" for v in np.sqrt(np.mean(err**2, axis=1)))
        + f" px. Refitted without the 10 worst tracks the residual RMS is {trimmed.residual_rms_px:.3f} px: the "
        "RMS over all tracks measures the few tracking failures more than the model.\n",
        f"**Missing data**: with {100 * (1 - mask.mean()):.1f}% of the entries removed, the ALS fits the observed "
        f"entries to {als.residual_rms_px:.3f} px and predicts the removed ones to {np.sqrt(np.mean(gap_err**2)):.3f}"
        f" px RMS; its shape differs from the complete-data shape by {shape_diff:.2f} px RMS after an orthogonal "
        f"alignment (the shape spans about {np.ptp(ortho.shape, axis=0).max():.0f} px).\n",
        "Figure: `factorization_hotel.png`, frames 0 and 50 with the measured points (circles) and the "
        "reprojected rank-3 model (crosses).",
    ]
    _atomic_write_text(args.out / "factorization.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
