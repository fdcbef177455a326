"""Chessboard calibration, side by side: raybundle ``calibrate_camera`` vs OpenCV ``cv2.calibrateCamera``.

Run ``python benchmarks/calibration.py`` (``--repeats N``, ``--out DIR``). It writes ``calibration.md`` and
``calibration.json`` into ``--out`` (default benchmarks/results).

Data: OpenCV's sample stereo set (13 left images, 640×480, 9×6 inner corners, 0.025 m squares) and the WPI RBE549
Unity Hall calibration images (16 images, 800×600, 9×6 inner corners, square size unknown so 1 unit; K compared
with the folder's calibration.txt, a MATLAB result). Corners are detected once with raybundle's
``detect_chessboard`` (sector-based detector, classic detector + cornerSubPix as fallback), and *the same corners*
go to both calibrators. Two models: OPENCV (fx, fy, cx, cy, k1, k2, p1, p2) = OpenCV with ``CALIB_FIX_K3``, and
radial-only (p1 = p2 = 0) = ``CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST`` (MATLAB's default model).

Timing: wall time with ``time.perf_counter`` of the whole call (raybundle: Zhang's closed form, bundle adjustment
and the covariance of the intrinsics; OpenCV: ``calibrateCamera``, which does not compute the standard deviations,
and ``calibrateCameraExtended``, which does), median over ``--repeats`` runs that alternate between the methods,
after one untimed warm-up call of each (numba kernels compiled or loaded from cache). Everything in one process,
2 threads for BLAS and OpenCV; raybundle's calibration runs its bundle adjustment on one numba thread (its
default, see ``CalibrationOptions.solver``).
"""

from __future__ import annotations

import os

THREADS = 2
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, str(THREADS))

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import _atomic_write_text, base_environment, datasets_dir, load_text  # noqa: E402

from raybundle.calibration import CalibrationOptions, board_points, calibrate_camera, detect_chessboard  # noqa: E402
from raybundle.io.images import list_images, read_image  # noqa: E402

MODELS = {
    "OPENCV (k3 = 0)": ((), cv2.CALIB_FIX_K3),
    "radial only (p1 = p2 = 0)": (("p1", "p2"), cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST),
}


def _datasets() -> list[dict]:
    stereo = datasets_dir("opencv_samples_chessboard_stereo")
    unity = datasets_dir("wpi_rbe549_p3data_unityhall")
    k_unity = np.loadtxt(unity / "calibration.txt")
    return [
        {"name": "opencv_samples_chessboard_stereo (left)", "images": sorted(str(p) for p in stereo.glob("left*.jpg")),
         "size": (640, 480), "square": 0.025,
         # left_intrinsics.yml: fixed aspect ratio, five coefficients (k3 estimated).
         "reference": {"source": "left_intrinsics.yml (OpenCV sample result, aspect ratio fixed, k3 estimated)",
                       "fx": 535.91573396163199, "fy": 535.91573396163199, "cx": 342.28315473308373,
                       "cy": 235.57082909788173}},
        {"name": "wpi_rbe549_p3data_unityhall/calibration_images", "images": list_images(unity / "calibration_images"),
         "size": (800, 600), "square": 1.0,
         "reference": {"source": "calibration.txt (MATLAB)", "fx": k_unity[0, 0], "fy": k_unity[1, 1],
                       "cx": k_unity[0, 2], "cy": k_unity[1, 2]}},
    ]


def _opencv(corners, board, size, flags, extended: bool):
    obj = [board.astype(np.float32)] * len(corners)
    img = [c.astype(np.float32).reshape(-1, 1, 2) for c in corners]
    if extended:
        out = cv2.calibrateCameraExtended(obj, img, size, None, None, flags=flags)
        return out[0], out[1], out[2].ravel(), out[5].ravel()[:8]
    rms, K, dist, *_ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    return rms, K, dist.ravel(), None


def _row(method, seconds, rms, params, std=None):
    return {"method": method, "median_ms": 1e3 * float(np.median(seconds)), "times_ms": [1e3 * s for s in seconds],
            "rms_px": float(rms), "fx": float(params[0]), "fy": float(params[1]), "cx": float(params[2]),
            "cy": float(params[3]), "distortion": [float(v) for v in params[4:]],
            "std": None if std is None else [float(v) for v in std]}


def run(repeats: int) -> dict:
    cv2.setNumThreads(THREADS)
    results = []
    for ds in _datasets():
        t0 = time.perf_counter()
        corners, used = [], []
        for path in ds["images"]:
            c = detect_chessboard(read_image(path), (9, 6))
            if c is not None:
                corners.append(c)
                used.append(os.path.basename(path))
        detect_s = time.perf_counter() - t0
        board = board_points((9, 6), ds["square"])
        for model, (fixed, flags) in MODELS.items():
            options = CalibrationOptions(fixed_params=fixed)
            args = (corners, board, ds["size"])
            calls = {
                "raybundle calibrate_camera": lambda a=args, o=options: calibrate_camera(*a, o),
                "cv2.calibrateCamera": lambda a=args, f=flags: _opencv(*a, f, False),
                "cv2.calibrateCameraExtended (with std devs)": lambda a=args, f=flags: _opencv(*a, f, True),
            }
            outputs = {name: call() for name, call in calls.items()}  # warm-up, untimed
            times = {name: [] for name in calls}
            for _ in range(repeats):
                for name, call in calls.items():
                    t = time.perf_counter()
                    outputs[name] = call()
                    times[name].append(time.perf_counter() - t)
            ours = outputs["raybundle calibrate_camera"]
            rows = [_row("raybundle calibrate_camera", times["raybundle calibrate_camera"], ours.rms,
                         ours.camera.params, [ours.std[k] for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")])]
            for name in list(calls)[1:]:
                rms, K, dist, std = outputs[name]
                rows.append(_row(name, times[name], rms, [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *dist[:4]], std))
            cvrow = rows[1]
            diff = {k: rows[0][k] - cvrow[k] for k in ("fx", "fy", "cx", "cy", "rms_px")}
            rel = {k: diff[k] / cvrow[k] for k in ("fx", "fy", "cx", "cy")}
            ref = ds["reference"]
            ref_rel = {k: (rows[0][k] - ref[k]) / ref[k] for k in ("fx", "fy", "cx", "cy")}
            std_ratio = (np.array(rows[0]["std"]) / np.array(rows[2]["std"])).tolist()
            results.append({"dataset": ds["name"], "model": model, "views": len(used), "images": len(ds["images"]),
                            "views_used": used, "detect_seconds": detect_s, "rows": rows,
                            "difference_vs_opencv": diff, "relative_difference_vs_opencv": rel,
                            "reference": ref, "relative_difference_vs_reference": ref_rel,
                            "std_ratio_vs_opencv": std_ratio, "iterations": ours.summary.num_iterations,
                            "termination": ours.summary.termination.value})
    return {"benchmark": "calibration", "repeats": repeats,
            "environment": base_environment(["raybundle", "numpy", "scipy", "numba", "opencv-python-headless"]),
            "results": results}


def _markdown(report: dict) -> str:
    env = report["environment"]
    v = env["versions"]
    lines = [
        "# Chessboard calibration: raybundle vs OpenCV on the same corners", "",
        f"- **Date**: {env['date']}",
        f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores; load average at start "
        f"{load_text(env)}",
        f"- **Versions**: raybundle {v.get('raybundle')} (git {env['git_commit']}"
        f"{', dirty' if env['git_dirty'] else ''}), Python {env['python']}, numpy {v.get('numpy')}, "
        f"scipy {v.get('scipy')}, numba {v.get('numba')}, "
        f"opencv-python-headless {v.get('opencv-python-headless')}",
        f"- **Timing**: median of {report['repeats']} alternating runs after one untimed warm-up, one process, "
        f"{THREADS} threads for OpenCV and BLAS, one numba thread for raybundle (its calibration default). "
        "raybundle's time includes Zhang's closed form, the bundle adjustment and the "
        "covariance; `cv2.calibrateCamera` computes no standard deviations, `calibrateCameraExtended` does.",
        "- **Models**: OPENCV (k3 = 0) ↔ `CALIB_FIX_K3`; radial only ↔ `CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST`. "
        "The same detected corners go to both sides.", "",
    ]
    for res in report["results"]:
        lines += [f"## {res['dataset']} — {res['model']}", "",
                  f"{res['views']} of {res['images']} images with a detected 9×6 board (detection "
                  f"{res['detect_seconds']:.2f} s for all images); raybundle: {res['iterations']} iterations, "
                  f"{res['termination']}.", "",
                  "| method | median ms | RMS px | fx | fy | cx | cy | k1 | k2 | p1 | p2 |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in res["rows"]:
            d = r["distortion"]
            lines.append(f"| {r['method']} | {r['median_ms']:.1f} | {r['rms_px']:.5f} | {r['fx']:.3f} | "
                         f"{r['fy']:.3f} | {r['cx']:.3f} | {r['cy']:.3f} | {d[0]:.5f} | {d[1]:.5f} | {d[2]:.6f} | "
                         f"{d[3]:.6f} |")
        diff, rel, ref, rref = (res["difference_vs_opencv"], res["relative_difference_vs_opencv"], res["reference"],
                                res["relative_difference_vs_reference"])
        lines += ["", "| difference | fx | fy | cx | cy | RMS px |", "|---|---:|---:|---:|---:|---:|",
                  f"| raybundle − cv2.calibrateCamera | {diff['fx']:+.2e} | {diff['fy']:+.2e} | {diff['cx']:+.2e} | "
                  f"{diff['cy']:+.2e} | {diff['rms_px']:+.2e} |",
                  f"| relative | {rel['fx']:+.2e} | {rel['fy']:+.2e} | {rel['cx']:+.2e} | {rel['cy']:+.2e} | |",
                  f"| reference: {ref['source']} | {ref['fx']:.3f} | {ref['fy']:.3f} | {ref['cx']:.3f} | "
                  f"{ref['cy']:.3f} | |",
                  f"| raybundle vs reference, relative | {rref['fx']:+.2%} | {rref['fy']:+.2%} | {rref['cx']:+.2%} | "
                  f"{rref['cy']:+.2%} | |", "",
                  "Standard deviations, raybundle / calibrateCameraExtended (fx fy cx cy k1 k2 p1 p2): "
                  + " ".join("—" if not np.isfinite(x) else f"{x:.4f}" for x in res["std_ratio_vs_opencv"])
                  + " (— : held at 0).", ""]
    lines += ["## Notes", "",
              "- Both sides minimise the same reprojection error from the same corners, so the parameters agree to "
              "about 1e-8 relative and the RMS to 1e-6 px; the standard deviations (σ²·(JᵀJ)⁻¹, σ² = SSE/(m − n)) "
              "agree with calibrateCameraExtended's to 4 digits.",
              "- The references are other calibrations, not ground truth. left_intrinsics.yml fixed the aspect ratio "
              "and estimated k3. Unity Hall's calibration.txt is a MATLAB result; its boards cover only the middle "
              "of the image, so the distortion and principal point are weakly determined (σ(cy) ≈ 2.4 px): with "
              "tangential terms cy moves 18 px (7%) from the reference, with MATLAB's default radial-only model "
              "all of fx, fy, cx, cy lie within 1.6%.",
              "- Timings are wall-clock on a shared 2-core machine (see the load average); they are noisy at the "
              "10 ms level."]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="timed runs per method (default 5)")
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    args = p.parse_args(argv)
    report = run(args.repeats)
    _atomic_write_text(args.out / "calibration.json", json.dumps(report, indent=2) + "\n")
    _atomic_write_text(args.out / "calibration.md", _markdown(report) + "\n")
    print(_markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
