"""Surface reconstruction on a fused dense cloud: raybundle's Poisson and Delaunay against COLMAP's meshers.

    RAYBUNDLE_DATASETS=/path/to/datasets python benchmarks/mesh.py [DENSE_WORKSPACE] [--out DIR]

DENSE_WORKSPACE (default: the environment variable RAYBUNDLE_MESH_WORKSPACE) is a dense workspace of the Middlebury
templeSparseRing images in COLMAP's layout (fused.ply, fused.ply.vis, sparse/, images/), as ``raybundle sfm
--dense`` or COLMAP write it. Each mesher runs in a fresh process, as a user would start it, on 2 threads:

- raybundle ``raybundle mesh WS -o M --method poisson`` and ``--method delaunay`` (command line, imports and numba
  cache loads included);
- pycolmap ``poisson_meshing`` (COLMAP 4.x's PoissonRecon) with its default options and ``num_threads = 2``;
- COLMAP's ``delaunay_mesher`` (Labatut et al.; needs CGAL): pycolmap has it only when built with CGAL, and the
  wheel is not, so the Debian ``colmap`` package's binary runs it where it is installed.

Each mesh is scored by its face count, the Chamfer distance to the fused cloud (``raybundle.mesh.chamfer_distance``:
mesh area samples to the nearest cloud point, cloud points to the mesh, and their mean), and the silhouette IoU: for
each of the 16 views the mesh is ray-cast with the ground-truth camera (templeSR_par.txt, read by
``raybundle.io.middlebury``) into a mask, compared with the object's silhouette in the photograph (the background
is black but for a grey cloth in some views: tan pixels, red above blue by ``--threshold``, see ``silhouettes``). If
the workspace's model is not in the ground-truth frame (an SfM model), the meshes are mapped into it by the
similarity that best aligns the camera centres (Umeyama), named by image.

``--standin DIR`` writes a development stand-in workspace instead: SIFT matches of neighbouring views triangulated
with the ground-truth cameras (OpenCV), a few thousand points. It is far too sparse to score a mesher and is only
for exercising this script while the dense stage is being built.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _common import (  # noqa: E402
    Targets,
    base_environment,
    datasets_dir,
    fmt,
    machine_line,
    notes_list,
    targets_table,
    thread_env,
    write_report,
)

REPO = HERE.parent
TEMPLE = "middlebury_templeSparseRing"
THREADS = 2
WORKSPACE_VAR = "RAYBUNDLE_MESH_WORKSPACE"
IOU_TARGET = 0.90


def _python_env() -> dict:
    env = {**os.environ, **thread_env(THREADS)}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")])
    return env


def _run(label: str, cmd: list[str], timeout: float) -> dict:
    """Run cmd in a fresh process; wall seconds, exit code, the tail of its output and the load average before."""
    load = os.getloadavg()
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_python_env(), timeout=timeout, check=False)
        code, tail = proc.returncode, (proc.stdout + proc.stderr)[-800:]
    except subprocess.TimeoutExpired:
        code, tail = None, f"timed out after {timeout:.0f} s"
    return {
        "label": label,
        "seconds": time.perf_counter() - t0,
        "returncode": code,
        "load_before": load,
        "load_after": os.getloadavg(),
        "tail": tail,
    }


def _colmap_binary() -> str | None:
    return shutil.which("colmap")


def _colmap_version(binary: str) -> str:
    out = subprocess.run([binary, "-h"], capture_output=True, text=True, check=False).stdout
    return out.splitlines()[0].strip() if out else "unknown"


def _pycolmap_has_delaunay() -> bool:
    import pycolmap

    return hasattr(pycolmap, "delaunay_meshing")


def runs(ws: Path, tmp: Path, depth: int, timeout: float) -> list[dict]:
    py = sys.executable
    out = []
    for method in ("poisson", "delaunay"):
        target = tmp / f"raybundle_{method}.ply"
        cmd = [
            py,
            "-m",
            "raybundle.cli",
            "mesh",
            str(ws),
            "-o",
            str(target),
            "--method",
            method,
            "--no-render",
            "--quiet",
        ]
        if method == "poisson":
            cmd += ["--depth", str(depth)]
        out.append(
            {**_run(f"raybundle {method}", cmd, timeout), "tool": "raybundle", "method": method, "mesh": str(target)}
        )
    # pycolmap's defaults (depth 13, trim 10) trim every vertex of this cloud away; depth 9 with trim 5 is the setting
    # that gives it a surface here, run as well so that the comparison has a mesh to compare with.
    for name, depth_, trim in (("defaults", None, None), ("depth 9, trim 5", 9, 5.0)):
        target = tmp / f"pycolmap_poisson_{depth_}.ply"
        code = "import sys, pycolmap\no = pycolmap.PoissonMeshingOptions()\n" + f"o.num_threads = {THREADS}\n"
        if depth_ is not None:
            code += f"o.depth = {depth_}\no.trim = {trim}\n"
        code += "pycolmap.poisson_meshing(sys.argv[1], sys.argv[2], o)\n"
        out.append(
            {
                **_run(
                    f"pycolmap poisson_meshing ({name})", [py, "-c", code, str(ws / "fused.ply"), str(target)], timeout
                ),
                "tool": "pycolmap",
                "method": "poisson",
                "mesh": str(target),
            }
        )
    binary = _colmap_binary()
    if _pycolmap_has_delaunay():
        target = tmp / "pycolmap_delaunay.ply"
        code = (
            "import sys, pycolmap\n"
            "o = pycolmap.DelaunayMeshingOptions()\n"
            f"o.num_threads = {THREADS}\n"
            "pycolmap.dense_delaunay_meshing(sys.argv[1], sys.argv[2], o)\n"
        )
        out.append(
            {
                **_run("pycolmap delaunay", [py, "-c", code, str(ws), str(target)], timeout),
                "tool": "pycolmap",
                "method": "delaunay",
                "mesh": str(target),
            }
        )
    elif binary:
        target = tmp / "colmap_delaunay.ply"
        cmd = [
            binary,
            "delaunay_mesher",
            "--input_path",
            str(ws),
            "--input_type",
            "dense",
            "--output_path",
            str(target),
            "--DelaunayMeshing.num_threads",
            str(THREADS),
        ]
        out.append(
            {
                **_run("COLMAP delaunay_mesher (Debian)", cmd, timeout),
                "tool": "colmap",
                "method": "delaunay",
                "mesh": str(target),
            }
        )
    return out


def silhouettes(temple: Path, threshold: int) -> dict[str, np.ndarray]:
    """{image name: (H, W) bool}: the temple's pixels. The background is black but for a dark grey cloth that
    shows at the side of some views, so a pixel is the (tan) temple where red exceeds blue by ``threshold`` and its
    brightest channel exceeds 30; a 5-px median filter, then holes under 400 px filled and specks under 200 px
    dropped (skimage), keep the gaps between the columns open."""
    from scipy import ndimage
    from skimage.morphology import remove_small_holes, remove_small_objects

    from raybundle.io.images import read_image

    masks = {}
    for path in sorted(temple.glob("templeSR*.png")):
        image = read_image(str(path), grayscale=False).astype(np.int32)
        tan = ((image[..., 0] - image[..., 2]) > threshold) & (image.max(axis=2) > 30)
        tan = ndimage.median_filter(tan.astype(np.uint8), size=5).astype(bool)
        masks[path.name] = remove_small_objects(remove_small_holes(tan, max_size=399), max_size=199)
    return masks


def to_ground_truth_frame(ws_data, gt: dict):
    """The Sim3 (scale, R, t) that maps the workspace's frame onto the ground truth's, from the camera centres of
    the images both name; identity where they already agree."""
    from raybundle.registration.umeyama import umeyama

    rec = ws_data.reconstruction
    names = {rec.images[i].name: i for i in rec.images}
    common = sorted(set(names) & set(gt))
    if len(common) < 3:
        raise SystemExit(f"the workspace and templeSR_par.txt share {len(common)} image names; need 3")
    src = np.stack([rec.images[names[n]].projection_center() for n in common])
    dst = np.stack([gt[n].cam_from_world.inverse().translation for n in common])
    if np.abs(src - dst).max() < 1e-6 * np.abs(dst).max():
        return 1.0, np.eye(3), np.zeros(3), 0.0
    sim = umeyama(src, dst, with_scale=True)
    mapped = sim.apply(src)
    return float(sim.scale), sim.rotation, sim.translation, float(np.abs(mapped - dst).max())


def score(result: dict, ws_data, gt, masks, sim, cloud_sample) -> dict:
    import open3d as o3d

    from raybundle.mesh import chamfer_distance, silhouette, silhouette_iou
    from raybundle.scene import Mesh

    if result["returncode"] != 0 or not os.path.isfile(result["mesh"]):
        return {**result, "faces": None}
    o3d_mesh = o3d.io.read_triangle_mesh(result["mesh"])
    mesh = Mesh(np.asarray(o3d_mesh.vertices), np.asarray(o3d_mesh.triangles))
    d = chamfer_distance(mesh, cloud_sample, 100_000)
    scale, R, t, _ = sim
    in_gt = Mesh(scale * mesh.vertices @ R.T + t, mesh.faces)
    ious = {}
    for name, mask in masks.items():
        cam = gt[name]
        h, w = mask.shape
        ious[name] = silhouette_iou(silhouette(in_gt, cam.K, cam.cam_from_world, w, h), mask)
    return {
        **result,
        "faces": mesh.num_faces,
        "vertices": mesh.num_vertices,
        "chamfer": d.chamfer,
        "accuracy": d.accuracy,
        "completeness": d.completeness,
        "iou_mean": float(np.mean(list(ious.values()))),
        "iou_min": float(np.min(list(ious.values()))),
        "iou": ious,
    }


def build_standin(folder: Path, temple: Path) -> None:
    """A sparse stand-in workspace: SIFT matches of views k, k+1 and k, k+2 triangulated with the ground-truth
    cameras, kept where both reprojections fall within 1 px (OpenCV throughout)."""
    import cv2

    from raybundle.camera import Camera
    from raybundle.io.colmap import write_model
    from raybundle.io.colmap_dense import write_visibility
    from raybundle.io.middlebury import read_middlebury_par
    from raybundle.scene import PointVisibility, Reconstruction

    gt = read_middlebury_par(temple / "templeSR_par.txt")
    names = sorted(gt)
    images = [cv2.imread(str(temple / n)) for n in names]
    sift = cv2.SIFT_create(8000)
    feats = [sift.detectAndCompute(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY), None) for im in images]
    P = [gt[n].K @ np.hstack([gt[n].cam_from_world.rotation, gt[n].cam_from_world.translation[:, None]]) for n in names]
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    pts, cols, lists = [], [], []
    for a in range(len(names)):
        for b in (a + 1, a + 2):
            b %= len(names)
            knn = matcher.knnMatch(feats[a][1], feats[b][1], k=2)
            good = [m for m, n in (p for p in knn if len(p) == 2) if m.distance < 0.8 * n.distance]
            xa = np.float64([feats[a][0][m.queryIdx].pt for m in good])
            xb = np.float64([feats[b][0][m.trainIdx].pt for m in good])
            X = cv2.triangulatePoints(P[a], P[b], xa.T, xb.T)
            X = (X[:3] / X[3]).T
            ok = np.ones(len(X), bool)
            for Pk, xk in ((P[a], xa), (P[b], xb)):
                proj = np.hstack([X, np.ones((len(X), 1))]) @ Pk.T
                ok &= (proj[:, 2] > 0) & (np.linalg.norm(proj[:, :2] / proj[:, 2:] - xk, axis=1) < 1.0)
            pts.append(X[ok])
            px = np.round(xa[ok]).astype(int)
            cols.append(images[a][px[:, 1], px[:, 0], ::-1])
            lists += [[a, b]] * int(ok.sum())
    folder.mkdir(parents=True, exist_ok=True)
    X, C = np.vstack(pts), np.vstack(cols).astype(np.uint8)
    rows = np.empty(
        len(X), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    )
    for i, a in enumerate("xyz"):
        rows[a] = X[:, i]
    for i, a in enumerate(("red", "green", "blue")):
        rows[a] = C[:, i]
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(X)}\nproperty float x\nproperty float y\n"
        "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    (folder / "fused.ply").write_bytes(head.encode() + rows.tobytes())
    write_visibility(folder / "fused.ply.vis", PointVisibility.from_lists(lists))
    rec = Reconstruction()
    h, w = images[0].shape[:2]
    for k, n in enumerate(names):
        K = gt[n].K
        cid = rec.add_camera(Camera("PINHOLE", [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], w, h))
        rec.add_image(n, cid, np.zeros((0, 2)), image_id=k + 1, cam_from_world=gt[n].cam_from_world)
    write_model(rec, folder / "sparse")
    (folder / "images").mkdir(exist_ok=True)
    for n in names:
        shutil.copyfile(temple / n, folder / "images" / n)
    (folder / "STANDIN").write_text(
        "sparse SIFT points triangulated with the ground-truth cameras (benchmarks/mesh.py --standin)\n"
    )
    print(f"wrote a stand-in workspace with {len(X)} points to {folder}")


def scaling(data, depth: int, fractions=(0.25, 0.5, 1.0)) -> list[dict]:
    """In-process wall seconds of raybundle's two methods on seeded subsets of the cloud (kernels already loaded by
    a first small run), for how the cost grows with the number of points."""
    from raybundle.mesh import PoissonOptions, delaunay, poisson
    from raybundle.scene import PointVisibility

    rng = np.random.default_rng(1)
    order = rng.permutation(len(data.points))
    few = np.sort(order[:200])
    delaunay(data.points[few], PointVisibility.from_lists([data.visibility[i] for i in few]), data.camera_centers)
    rows = []
    for fraction in fractions:
        keep = np.sort(order[: max(100, int(fraction * len(order)))])
        vis = PointVisibility.from_lists([data.visibility[i] for i in keep])
        normals = None if data.normals is None else data.normals[keep]
        t0 = time.perf_counter()
        p = poisson(
            data.points[keep],
            normals,
            None,
            PoissonOptions(depth=depth, threads=THREADS),
            cameras=data.camera_centers,
            visibility=vis,
        )
        t1 = time.perf_counter()
        d = delaunay(data.points[keep], vis, data.camera_centers)
        t2 = time.perf_counter()
        rows.append(
            {
                "points": len(keep),
                "poisson_seconds": t1 - t0,
                "poisson_faces": p.mesh.num_faces,
                "delaunay_seconds": t2 - t1,
                "delaunay_faces": d.mesh.num_faces,
                "delaunay_steps": d.seconds,
                "load": os.getloadavg(),
            }
        )
    return rows


def _exponent(rows: list[dict], key: str) -> float | None:
    """The slope of log(seconds) against log(points): cost ∝ points^slope."""
    if len(rows) < 2:
        return None
    x = np.log([r["points"] for r in rows])
    y = np.log([max(r[key], 1e-6) for r in rows])
    return float(np.polyfit(x, y, 1)[0])


def temple_box(temple: Path) -> np.ndarray | None:
    """(2, 3) the temple's tight bounding box as the dataset's README.txt states it, or None."""
    import re

    text = (temple / "README.txt").read_text(errors="replace") if (temple / "README.txt").is_file() else ""
    rows = re.findall(r"\(\s*([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*\)", text)
    return np.array(rows[:2], dtype=np.float64) if len(rows) >= 2 else None


def _write_cloud(path: Path, points, normals, colors) -> None:
    """A fused.ply as COLMAP writes it: float x y z, float nx ny nz, uchar red green blue."""
    fields = [(a, "<f4") for a in ("x", "y", "z", "nx", "ny", "nz")] + [(a, "u1") for a in ("red", "green", "blue")]
    rows = np.empty(len(points), dtype=fields)
    for i, a in enumerate("xyz"):
        rows[a] = points[:, i]
        rows["n" + a] = normals[:, i]
    for i, a in enumerate(("red", "green", "blue")):
        rows[a] = colors[:, i]
    head = "".join(f"property {'float' if t == '<f4' else 'uchar'} {a}\n" for a, t in fields)
    path.write_bytes(
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{head}end_header\n".encode()
        + rows.tobytes()
    )


def cropped_workspace(ws: Path, data, box: np.ndarray, margin: float, folder: Path):
    """A copy of the workspace whose fused cloud keeps the points inside ``box`` grown by ``margin`` (with their
    visibility); sparse/ and images/ are linked. Returns the folder and the number of points kept."""
    from raybundle.io.colmap_dense import write_visibility
    from raybundle.scene import PointVisibility

    keep = np.all((data.points >= box[0] - margin) & (data.points <= box[1] + margin), axis=1)
    idx = np.flatnonzero(keep)
    folder.mkdir(parents=True, exist_ok=True)
    _write_cloud(folder / "fused.ply", data.points[idx], data.normals[idx], data.colors[idx])
    write_visibility(folder / "fused.ply.vis", PointVisibility.from_lists([data.visibility[i] for i in idx]))
    for name in ("sparse", "images"):
        if (ws / name).exists():
            os.symlink((ws / name).resolve(), folder / name)
    return folder, len(idx)


def _workspace_note(ws: Path) -> str:
    """Where the cloud came from: the workspace's image size and, when raybundle wrote it, its fusion summary."""
    import json

    from raybundle.io.images import read_image

    images = sorted((ws / "images").glob("*")) if (ws / "images").is_dir() else []
    size = "images of unknown size"
    if images:
        h, w = read_image(images[0], grayscale=True).shape[:2]
        size = f"{len(images)} images of {w}×{h}"
    report = ws / "report.json"
    fusion = json.loads(report.read_text()).get("fusion", {}) if report.is_file() else {}
    told = (f"; raybundle's fusion wrote {fusion['points']} points after its free-space check dropped "
            f"{fusion['free_space_dropped']}" if "free_space_dropped" in fusion else "")
    return f"Dense workspace: {size}{told}."


def render(report: dict) -> str:
    env = report["environment"]
    lines = [
        "# Surface reconstruction: raybundle against COLMAP",
        "",
        f"- **Date**: {env['date']}; git {env['git_commit']}{' (dirty)' if env['git_dirty'] else ''}",
        machine_line(env),
        f"- **Workspace**: {report['workspace_kind']}; {report['points']} fused points"
        + (
            f" inside the temple's box from README.txt (grown by {report['crop_margin']}), of "
            f"{report['points_before_crop']}"
            if report.get("crop_box")
            else " (not cropped)"
        ),
        f"- **COLMAP**: {report['colmap']}",
        "",
        "| mesher | seconds | load before | faces | Chamfer (mean) | accuracy | completeness | mean IoU | min IoU |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["results"]:
        lines.append(
            f"| {r['label']} | {fmt(r['seconds'], '.1f')} | {fmt(r['load_before'][0], '.2f')} | "
            f"{r.get('faces') if r.get('faces') is not None else 'failed'} | {fmt(r.get('chamfer'), '.5f')} "
            f"| {fmt(r.get('accuracy'), '.5f')} | {fmt(r.get('completeness'), '.5f')} | "
            f"{fmt(r.get('iou_mean'), '.3f')} | {fmt(r.get('iou_min'), '.3f')} |"
        )
    if report.get("scaling"):
        lines += [
            "",
            "## Cost against cloud size (raybundle, in-process, kernels loaded)",
            "",
            "| points | Poisson s | Poisson faces | Delaunay s | Delaunay faces | load |",
            "|---|---|---|---|---|---|",
        ]
        for r in report["scaling"]:
            lines.append(
                f"| {r['points']} | {r['poisson_seconds']:.2f} | {r['poisson_faces']} | "
                f"{r['delaunay_seconds']:.2f} | {r['delaunay_faces']} | {r['load'][0]:.2f} |"
            )
        lines += [
            "",
            f"Fitted growth: Poisson ∝ N^{fmt(report['poisson_exponent'], '.2f')}, Delaunay ∝ "
            f"N^{fmt(report['delaunay_exponent'], '.2f')} (N fused points).",
        ]
    lines += ["", *targets_table(report["targets"], 300), "", *notes_list(report["notes"], 600), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("workspace", nargs="?", default=os.environ.get(WORKSPACE_VAR))
    p.add_argument("--out", default=str(HERE / "results"))
    p.add_argument("--depth", type=int, default=9, help="raybundle's Poisson depth")
    p.add_argument("--threshold", type=int, default=25, help="silhouette: red minus blue above this")
    p.add_argument("--timeout", type=float, default=1800.0)
    p.add_argument("--standin", help="write a sparse development stand-in workspace here and exit")
    p.add_argument("--no-scaling", action="store_true", help="skip the in-process runs on subsets of the cloud")
    p.add_argument(
        "--no-crop",
        action="store_true",
        help="mesh the whole fused cloud (by default it is cropped to the temple's box from README.txt)",
    )
    p.add_argument("--crop-margin", type=float, default=0.005, help="grow the box by this much (world units)")
    args = p.parse_args(argv)
    temple = datasets_dir(TEMPLE)
    if args.standin:
        build_standin(Path(args.standin), temple)
        return 0
    if not args.workspace:
        raise SystemExit(f"give the dense workspace as an argument or in {WORKSPACE_VAR}")
    from raybundle.io.middlebury import read_middlebury_par
    from raybundle.mesh.workspace import read_dense_workspace

    ws = Path(args.workspace)
    data = read_dense_workspace(ws, need_visibility=True, need_cameras=True)
    total_points = len(data.points)
    box = None if args.no_crop else temple_box(temple)
    crop_dir = tempfile.TemporaryDirectory()
    if box is not None:
        # The fused cloud holds the dark cloth the temple stands on as well; the silhouettes are the temple's. Every
        # mesher gets the same cropped cloud, as Middlebury's evaluation crops to this box.
        ws, _ = cropped_workspace(ws, data, box, args.crop_margin, Path(crop_dir.name) / "cropped")
        data = read_dense_workspace(ws, need_visibility=True, need_cameras=True)
    gt = read_middlebury_par(temple / "templeSR_par.txt")
    sim = to_ground_truth_frame(data, gt)
    masks = silhouettes(temple, args.threshold)
    rng = np.random.default_rng(0)
    sample = (
        data.points
        if len(data.points) <= 200_000
        else data.points[rng.choice(len(data.points), 200_000, replace=False)]
    )
    env = base_environment(["raybundle", "numpy", "scipy", "numba", "open3d", "PyMaxflow", "pycolmap"])
    binary = _colmap_binary()
    colmap = (
        "pycolmap has delaunay_meshing"
        if _pycolmap_has_delaunay()
        else f"pycolmap {env['versions'].get('pycolmap')} has no delaunay_meshing (built without CGAL); "
        + (
            f"delaunay_mesher from the Debian package ({_colmap_version(binary)})"
            if binary
            else "no colmap binary installed: COLMAP's Delaunay mesher not run"
        )
    )
    with tempfile.TemporaryDirectory() as tmp:
        results = [score(r, data, gt, masks, sim, sample) for r in runs(ws, Path(tmp), args.depth, args.timeout)]
    rows = [] if args.no_scaling else scaling(data, args.depth)
    by = {(r["tool"], r["method"]): r for r in results}
    targets = Targets()
    for method in ("poisson", "delaunay"):
        mine = by.get(("raybundle", method), {})
        iou = mine.get("iou_mean")
        targets.add(
            f"{method}: mean silhouette IoU ≥ {IOU_TARGET}",
            None if iou is None else iou >= IOU_TARGET,
            f"{fmt(iou, '.3f')}",
        )
        peers = [r for r in results if r["tool"] != "raybundle" and r["method"] == method and r.get("faces")]
        peer = max(peers, key=lambda r: r["iou_mean"]) if peers else None
        if peer and peer.get("iou_mean") is not None and iou is not None:
            targets.add(
                f"{method}: IoU ≥ {peer['label']}'s",
                iou >= peer["iou_mean"] - 1e-9,
                f"{iou:.3f} vs {peer['iou_mean']:.3f}",
            )
            targets.add(
                f"{method}: time ≤ {peer['label']}'s (2 threads, fresh processes)",
                mine["seconds"] <= peer["seconds"],
                f"{mine['seconds']:.1f} s vs {peer['seconds']:.1f} s ({mine['seconds'] / peer['seconds']:.2f}×)",
            )
        else:
            targets.add(f"{method}: IoU and time against COLMAP's", None, "no COLMAP result to compare with")
    notes = [
        f"Silhouettes: red − blue > {args.threshold} and brightest channel > 30 (the temple is tan, the background "
        "black with a grey cloth in some views), 5-px median, holes < 400 px filled, specks < 200 px dropped; the "
        "mesh is ray-cast at every pixel centre with the ground-truth K, R, t.",
        f"Frame: similarity to the ground truth from camera centres: scale {sim[0]:.4g}, largest centre residual "
        f"{sim[3]:.3g} (0 when the workspace is already in the ground-truth frame).",
        "Chamfer against the fused cloud (a sample of at most 200,000 points), in the workspace's units.",
        "Timings are wall seconds from process start (imports, numba cache loads, reading and writing "
        "included), one run each on a shared machine: the load average before each run is beside it.",
    ]
    notes += [f"{r['label']} failed (exit {r['returncode']}): {r['tail']}" for r in results if r.get("faces") is None]
    notes.append(_workspace_note(Path(args.workspace)))
    report = {
        "environment": env,
        "workspace_kind": "stand-in (sparse, development only)" if (ws / "STANDIN").exists() else "dense",
        "points": len(data.points),
        "points_before_crop": total_points,
        "crop_box": None if box is None else box.tolist(),
        "crop_margin": args.crop_margin,
        "colmap": colmap,
        "results": [{k: v for k, v in r.items() if k not in ("mesh",)} for r in results],
        "scaling": rows,
        "poisson_exponent": _exponent(rows, "poisson_seconds"),
        "delaunay_exponent": _exponent(rows, "delaunay_seconds"),
        "targets": targets,
        "notes": notes,
    }
    _, md = write_report(Path(args.out), "mesh", report, render)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
