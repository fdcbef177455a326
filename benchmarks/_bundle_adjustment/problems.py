"""The problems every solver gets: a BAL file or a seeded synthetic scene, reduced to its front observations.

Each problem is reduced once to the observations in front of their camera (BAL convention P_z < 0: pycolmap gives
a point behind its camera a zero residual), points and cameras left without observations are dropped and
re-indexed, and the result is written to one BAL file that every solver reads. numpy, raybundle and _peers are
imported inside the functions: they run in child processes only.
"""

from __future__ import annotations

from pathlib import Path

from _common import _atomic_write_text

from .config import BAL_CAMERA_UNKNOWNS, BAL_PROBLEMS, SYNTHETIC_COMMON, SYNTHETIC_PROBLEMS, WARMUP_PROBLEM, bal_file


def write_bal_arrays(path: Path, cameras, points, cam_idx, pt_idx, xy) -> None:
    """Write BAL-convention arrays as a BAL text file with round-trip (17 significant digit) precision."""
    import numpy as np

    lines = [f"{len(cameras)} {len(points)} {len(cam_idx)}\n"]
    lines.extend(
        f"{c} {p} {x:.17g} {y:.17g}\n"
        for c, p, x, y in zip(cam_idx.tolist(), pt_idx.tolist(), xy[:, 0].tolist(), xy[:, 1].tolist(),
                              strict=True)
    )
    lines.extend(f"{v:.17g}\n" for v in np.asarray(cameras, dtype=np.float64).ravel().tolist())
    lines.extend(f"{v:.17g}\n" for v in np.asarray(points, dtype=np.float64).ravel().tolist())
    _atomic_write_text(path, "".join(lines))


def front_problem(cameras, points, cam_idx, pt_idx, xy) -> tuple[tuple, dict]:
    """Keep the observations in front of their camera (BAL: P_z < 0); drop and re-index unobserved points/cameras."""
    import _peers
    import numpy as np

    keep = _peers.front_mask(cameras, points, cam_idx, pt_idx)
    cam_idx, pt_idx, xy = cam_idx[keep], pt_idx[keep], xy[keep]
    used_cams, new_cam = np.unique(cam_idx, return_inverse=True)
    used_pts, new_pt = np.unique(pt_idx, return_inverse=True)
    info = {
        "raw_cameras": len(cameras), "raw_points": len(points), "raw_observations": int(keep.size),
        "dropped_observations": int(keep.size - keep.sum()),
        "dropped_points": len(points) - used_pts.size,
        "dropped_cameras": len(cameras) - used_cams.size,
        "min_observations_per_point": int(np.bincount(new_pt).min()) if new_pt.size else 0,
    }
    arrays = (cameras[used_cams], points[used_pts], new_cam.astype(np.int64), new_pt.astype(np.int64), xy)
    return arrays, info


def synthetic_bal_arrays(opts: dict, workdir: Path) -> tuple:
    """A seeded synthetic scene as BAL arrays (written with raybundle.write_bal, read with _peers.read_bal)."""
    import _peers

    import raybundle
    from raybundle.synthetic.bundle import make_problem

    scene = make_problem(**opts)
    raw = workdir / "synthetic-raw.txt"
    raybundle.write_bal(raw, scene.problem)
    arrays = _peers.read_bal(raw)
    raw.unlink()
    return arrays


def build(spec: dict) -> dict:
    """Write the front problem of ``spec["name"]`` (a problem name or the warm-up scene) to ``spec["path"]``."""
    import _peers

    name, workdir = spec["name"], Path(spec["path"]).parent
    if name in BAL_PROBLEMS:
        source = bal_file(name)
        arrays = _peers.read_bal(source)
        desc = {"source": str(source)}
    else:
        opts = WARMUP_PROBLEM if name == "warm-up" else {**SYNTHETIC_PROBLEMS[name], **SYNTHETIC_COMMON}
        arrays = synthetic_bal_arrays(opts, workdir)
        desc = {"source": "raybundle.synthetic.make_problem", "synthetic_options": opts}
    front, info = front_problem(*arrays)
    write_bal_arrays(Path(spec["path"]), *front)
    check = _peers.read_bal(spec["path"])  # exactly what every solver reads
    cameras, points, cam_idx, _, _ = check
    desc.update(info)
    desc.update(
        cameras=len(cameras), points=len(points), observations=int(cam_idx.size),
        reduced_unknowns=BAL_CAMERA_UNKNOWNS * len(cameras),
        initial_cost_bal_formula=_peers.bal_cost(*check),
    )
    return desc

