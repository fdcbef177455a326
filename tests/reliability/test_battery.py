"""A battery of hostile inputs on every subcommand (issue 16).

Each case asserts the exit code, that the message names the offending file (and line where there is one), that
the outputs of an earlier run survive byte for byte, that no partial file remains, and that no traceback reaches the
user. The table of cases, with their verdicts before and after, is tests/reliability/README.md.
"""

from __future__ import annotations

import bz2
import json
import os
import resource
from pathlib import Path

import numpy as np
import pytest
from _hostile import DATA, DUBROVNIK, leftovers, noise_images, png_header_only, run_cli, snapshot

from raybundle.cli import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK
from raybundle.io.bal import read_bal, write_bal

SEED = DATA / "wpi_rbe549_p3data_unityhall"


def _earlier_run(tmp: Path) -> None:
    """What an earlier, good run left: single-file outputs and an output folder, with known contents."""
    (tmp / "out.txt").write_text("earlier BAL\n")
    (tmp / "report.json").write_text('{"earlier": true}\n')
    (tmp / "OUT" / "sparse" / "0").mkdir(parents=True)
    (tmp / "OUT" / "sparse" / "0" / "cameras.txt").write_text("earlier model\n")
    (tmp / "OUT" / "report.json").write_text('{"earlier": true}\n')


def _bal_variant(tmp: Path, edit) -> Path:
    problem = read_bal(DUBROVNIK)
    edit(problem)
    path = tmp / "problem.txt"
    write_bal(path, problem)
    return path


def _behind(problem) -> None:
    # x_cam = R(−X) − t = −(R X + t): every depth changes sign while every projection stays the same.
    problem.points *= -1.0
    problem.cam_from_world[:, 3:] *= -1.0


# --- inputs: each returns (argv after the subcommand, the text the error must name) -----------------------------


def ba_bomb(tmp):
    path = tmp / "bomb.txt.bz2"
    # bz2 streams may be concatenated: one stream with the header, then one 1 MiB stream of zeros 127 times over.
    zeros = bz2.compress(b"0 " * 2**19)
    path.write_bytes(bz2.compress(b"3 7 19\n" + b"0 " * 2**19) + zeros * 127)  # 128 MiB inflated
    return ["ba", path, "-o", tmp / "out.txt", "--report", tmp / "report.json"], str(path)


def ba_empty(tmp):
    (tmp / "empty.txt").write_text("0 0 0\n")
    return ["ba", tmp / "empty.txt", "-o", tmp / "out.txt"], str(tmp / "empty.txt")


def ba_all_behind(tmp):
    path = _bal_variant(tmp, _behind)
    return ["ba", path, "-o", tmp / "out.txt", "--report", tmp / "report.json"], str(path)


def ba_point_at_1e300(tmp):
    path = _bal_variant(tmp, lambda p: p.points.__setitem__(3, [1e300, 1e300, 1e300]))
    return ["ba", path, "-o", tmp / "out.txt"], str(path)


def ba_conflicting_duplicate(tmp):
    lines = DUBROVNIK.read_text().splitlines()
    cam, pt, x, y = lines[2].split()
    lines.insert(3, f"{cam} {pt} {float(x) + 50} {y}")  # observation 0 again, 50 px away
    lines[0] = "3 7 20"
    path = tmp / "dup.txt"
    path.write_text("\n".join(lines) + "\n")
    return ["ba", path, "-o", tmp / "out.txt"], f"{path}:4"


def ba_same_output_twice(tmp):
    return ["ba", DUBROVNIK, "-o", tmp / "report.json", "--report", tmp / "report.json"], str(tmp / "report.json")


def ba_output_fifo(tmp):
    os.mkfifo(tmp / "fifo")
    return ["ba", DUBROVNIK, "-o", tmp / "fifo"], str(tmp / "fifo")


def ba_output_device(tmp):
    return ["ba", DUBROVNIK, "-o", "/dev/null"], "/dev/null"


def ba_output_folder(tmp):
    return ["ba", DUBROVNIK, "-o", tmp / "OUT"], str(tmp / "OUT")


def sfm_output_is_file(tmp):
    images = noise_images(tmp / "images", 2, (64, 48))
    return ["sfm", images, "-o", tmp / "out.txt"], str(tmp / "out.txt")


def sfm_workspace_is_file(tmp):
    images = noise_images(tmp / "images", 2, (64, 48))
    return ["sfm", images, "-o", tmp / "OUT", "--workspace", tmp / "report.json"], str(tmp / "report.json")


def _calibration(tmp, fx, cx, cy) -> Path:
    path = tmp / "K.txt"
    path.write_text(f"{fx} 0 {cx}\n0 {fx} {cy}\n0 0 1\n")
    return path


def sfm_calibration_for_another_size(tmp):
    images = noise_images(tmp / "images", 2, (400, 300))
    calib = _calibration(tmp, 700.0, 400.2, 297.9)  # an 800 × 600 K
    return ["sfm", images, "-o", tmp / "OUT", "--calibration", calib], str(calib)


def sfm_calibration_tiny_focal(tmp):
    images = noise_images(tmp / "images", 2, (400, 300))
    calib = _calibration(tmp, 5.3, 199.5, 149.5)  # a focal length in millimetres
    return ["sfm", images, "-o", tmp / "OUT", "--calibration", calib], str(calib)


def sfm_tiny_images(tmp):
    images = noise_images(tmp / "images", 3, (1, 1))
    return ["sfm", images, "-o", tmp / "OUT"], str(images)


def sfm_pixel_bomb(tmp):
    images = tmp / "images"
    images.mkdir()
    for k in range(2):
        png_header_only(images / f"big{k}.png", 12000, 12000)
    return ["sfm", images, "-o", tmp / "OUT", "--threads", "1"], str(images)


def _matches(tmp, line: str):
    images = noise_images(tmp / "images", 2, (64, 48))
    folder = tmp / "matches"
    folder.mkdir()
    (folder / "matching1.txt").write_text(f"nFeatures: 1\n{line}\n")
    return ["sfm", images, "-o", tmp / "OUT", "--matches", folder], f"{folder / 'matching1.txt'}:2"


def sfm_match_image_beyond(tmp):
    return _matches(tmp, "2 255 0 0 10 10 9 12 12")


def sfm_match_outside_image(tmp):
    return _matches(tmp, "2 255 0 0 -1e9 1e9 2 12 12")


def factorize_output_is_file(tmp):
    return ["factorize", DATA / "cmu_hotel_tracked_points" / "point_trajectory.mat", "-o", tmp / "out.txt"], str(
        tmp / "out.txt"
    )


def factorize_npy_header_bomb(tmp):
    import numpy.lib.format as npy_format

    path = tmp / "tracks.npy"
    with open(path, "wb") as fh:  # a header declaring 80 GB, then 64 bytes
        npy_format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (100_000, 100_000)})
        fh.write(b"\0" * 64)
    return ["factorize", path, "-o", tmp / "OUT"], str(path)


def align_coincident_points(tmp):
    np.save(tmp / "model.npy", np.ones((500, 3)))
    np.save(tmp / "ref.npy", np.random.default_rng(0).normal(size=(500, 3)))
    return ["align", tmp / "model.npy", tmp / "ref.npy", "-o", tmp / "out.txt"], str(tmp / "model.npy")


def align_same_output_twice(tmp):
    np.save(tmp / "model.npy", np.random.default_rng(0).normal(size=(50, 3)))
    return (
        ["align", tmp / "model.npy", tmp / "model.npy", "-o", tmp / "out.txt", "--report", tmp / "out.txt"],
        str(tmp / "out.txt"),
    )


def calibrate_same_output_twice(tmp):
    return (
        ["calibrate", tmp / "none.png", "-o", tmp / "report.json", "--report", tmp / "report.json"],
        str(tmp / "report.json"),
    )


CASES = {
    "ba: bz2 bomb (128 MiB from 10 KB)": (ba_bomb, EXIT_BAD_INPUT),
    "ba: 0 0 0 problem": (ba_empty, EXIT_BAD_INPUT),
    "ba: every point behind its cameras": (ba_all_behind, EXIT_BAD_INPUT),
    "ba: a point at 1e300": (ba_point_at_1e300, EXIT_BAD_INPUT),
    "ba: conflicting duplicate observation": (ba_conflicting_duplicate, EXIT_BAD_INPUT),
    "ba: -o X --report X": (ba_same_output_twice, EXIT_BAD_INPUT),
    "ba: -o a FIFO": (ba_output_fifo, EXIT_BAD_INPUT),
    "ba: -o /dev/null": (ba_output_device, EXIT_BAD_INPUT),
    "ba: -o a folder": (ba_output_folder, EXIT_BAD_INPUT),
    "sfm: -o a file": (sfm_output_is_file, EXIT_BAD_INPUT),
    "sfm: --workspace a file": (sfm_workspace_is_file, EXIT_BAD_INPUT),
    "sfm: 800x600 K on 400x300 images": (sfm_calibration_for_another_size, EXIT_BAD_INPUT),
    "sfm: K with f = 5.3 px": (sfm_calibration_tiny_focal, EXIT_BAD_INPUT),
    "sfm: all images 1x1": (sfm_tiny_images, EXIT_BAD_INPUT),
    "sfm: 12000x12000 PNG headers": (sfm_pixel_bomb, EXIT_BAD_INPUT),
    "sfm: match names image 9 of 2": (sfm_match_image_beyond, EXIT_BAD_INPUT),
    "sfm: match at (-1e9, 1e9)": (sfm_match_outside_image, EXIT_BAD_INPUT),
    "factorize: -o a file": (factorize_output_is_file, EXIT_BAD_INPUT),
    "factorize: .npy header declaring 80 GB": (factorize_npy_header_bomb, EXIT_BAD_INPUT),
    "align: ICP of 500 coincident points": (align_coincident_points, EXIT_BAD_INPUT),
    "align: -o X --report X": (align_same_output_twice, EXIT_BAD_INPUT),
    "calibrate: -o X --report X": (calibrate_same_output_twice, EXIT_BAD_INPUT),
}


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_input(tmp_path, name):
    build, expected = CASES[name]
    _earlier_run(tmp_path)
    argv, named = build(tmp_path)
    before = snapshot(tmp_path / "OUT"), (tmp_path / "out.txt").read_bytes(), (tmp_path / "report.json").read_bytes()
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    code, out, err = run_cli(*argv)
    assert code == expected, f"{name}: exit {code}\nstdout: {out}\nstderr: {err}"
    assert named in err, f"{name}: the message does not name {named}: {err}"
    assert "Traceback" not in err + out
    after = snapshot(tmp_path / "OUT"), (tmp_path / "out.txt").read_bytes(), (tmp_path / "report.json").read_bytes()
    assert after == before, f"{name}: an earlier output changed"
    assert leftovers(tmp_path) == []
    # No input of the battery may take memory: the pytest process's high-water mark grows by < 500 MB.
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before < 500_000
    if name.startswith("ba: -o a FIFO"):
        assert (tmp_path / "fifo").is_fifo()


def test_tiny_and_oversized_images_are_named_in_warnings(tmp_path):
    """Skipped images are each named with the reason (stdout carries the warnings)."""
    images = noise_images(tmp_path / "images", 2, (1, 1))
    png_header_only(images / "huge.png", 12000, 12000)
    code, out, err = run_cli("sfm", images, "-o", tmp_path / "OUT", "--threads", "1")
    assert code == EXIT_BAD_INPUT
    assert "0.png: is 1 × 1 px, below the minimum" in out and "1.png" in out
    assert "huge.png: is 12000 × 12000 = 144 MP, above the limit of 100 MP" in out
    assert "only 0 of 3 images are usable" in err


def test_ba_warns_or_drops_points_behind(tmp_path):
    from raybundle.geometry.rotation import rotvec_to_matrix

    problem = read_bal(DUBROVNIK)
    assert not problem.points_behind().any()
    obs = problem.observations
    for p in (0, 1):  # reflect the point through the centre of a camera that sees it: its depth there flips sign
        img = int(obs.image[np.flatnonzero(obs.point == p)[0]])
        R, t = rotvec_to_matrix(problem.cam_from_world[img, :3]), problem.cam_from_world[img, 3:]
        problem.points[p] = 2.0 * (-R.T @ t) - problem.points[p]
    behind = int(problem.points_behind().sum())
    assert behind == 2
    path = tmp_path / "two_behind.txt"
    write_bal(path, problem)
    code, _, err = run_cli("ba", path, "--report", tmp_path / "r.json", "--max-iterations", "3", "--quiet")
    rep = json.loads((tmp_path / "r.json").read_text())
    assert code == EXIT_OK and "2 of 7 points lie behind a camera" in err
    assert rep["cheirality"]["points_behind_before"] == 2 and rep["cheirality"]["points_dropped"] == 0
    code, _, err = run_cli(
        "ba", path, "--report", tmp_path / "r.json", "--max-iterations", "3", "--drop-behind", "--quiet"
    )
    rep = json.loads((tmp_path / "r.json").read_text())
    assert code == EXIT_OK, err
    assert rep["cheirality"]["points_dropped"] == 2 and rep["num_points"] == 5
    assert rep["cheirality"]["points_behind_after"] == 0


def test_factorize_mostly_missing_warns_with_an_estimated_error_and_writes_strict_json(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.uniform(-50, 50, (60, 3))
    from scipy.spatial.transform import Rotation

    rot = Rotation.random(12, random_state=1).as_matrix()
    w = np.vstack([rot[:, 0] @ x.T + 200, rot[:, 1] @ x.T + 150]) + rng.normal(0, 0.3, (24, 60))
    mask = rng.random((12, 60)) < 0.25
    mask[:3] = True
    np.save(tmp_path / "w.npy", np.where(np.vstack([mask, mask]), w, np.nan))
    code, _out, err = run_cli("factorize", tmp_path / "w.npy", "-o", tmp_path / "F")
    assert code == EXIT_OK, err
    assert "of the measurements are missing" in err and "held-out" in err

    def no_constants(name):
        raise AssertionError(f"motion.json holds {name}")

    rep = json.loads((tmp_path / "F" / "motion.json").read_text(), parse_constant=no_constants)
    assert 0.5 < rep["missing_fraction"] < 0.6
    # The held-out error is an honest error estimate: at least the noise (0.3 px per axis), and finite.
    assert 0.3 < rep["estimated_error_px"] < 50


def test_unexpected_error_has_no_traceback_unless_debug(monkeypatch, tmp_path):
    import raybundle.io.bal as bal

    def broken(path):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(bal, "read_bal", broken)
    code, _out, err = run_cli("ba", DUBROVNIK)
    assert code == EXIT_FAILURE and "disk on fire" in err and "--debug" in err and "Traceback" not in err
    with pytest.raises(RuntimeError, match="disk on fire"):
        run_cli("--debug", "ba", DUBROVNIK)
    with pytest.raises(RuntimeError, match="disk on fire"):
        run_cli("ba", DUBROVNIK, "--debug")


def test_ctrl_c_exits_130(monkeypatch):
    import raybundle.io.bal as bal

    def interrupted(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(bal, "read_bal", interrupted)
    code, _, err = run_cli("ba", DUBROVNIK)
    assert code == 130 and "interrupted" in err


def test_mat_variables_are_sized_before_they_are_inflated(tmp_path, monkeypatch):
    import scipy.io

    monkeypatch.setenv("RAYBUNDLE_MAX_DECOMPRESSED_MB", "1")  # so that a small file shows the ceiling
    path = tmp_path / "tracks.mat"
    scipy.io.savemat(path, {"Xs": np.zeros((400, 400)), "Ys": np.zeros((400, 400))}, do_compression=True)
    assert path.stat().st_size < 20_000  # 2.6 MB of zeros, compressed
    code, _, err = run_cli("factorize", path, "-o", tmp_path / "OUT")
    assert code == EXIT_BAD_INPUT and f"{path}: Xs declares shape (400, 400), more than the 1 MiB allowed" in err
    assert not (tmp_path / "OUT" / "motion.json").exists()


def test_no_initial_pair_says_why_with_counts(tmp_path):
    """Two unrelated noise images: exit 1 (the method found nothing on valid input), saying which test failed."""
    images = noise_images(tmp_path / "images", 2, (160, 120))
    _earlier_run(tmp_path)
    before = snapshot(tmp_path / "OUT")
    code, _, err = run_cli("sfm", images, "-o", tmp_path / "OUT", "--threads", "1", "--no-plot", "--quiet")
    assert code == EXIT_FAILURE
    assert "no usable initial image pair: too few matches: 0 of 1 image pairs of the 2 usable images" in err
    # The resumable caches (the feature workspace and the match database) are written in place, by design; every
    # earlier output is untouched.
    assert snapshot(tmp_path / "OUT") == {
        **before,
        **{k: v for k, v in snapshot(tmp_path / "OUT").items() if k.startswith("workspace/") or k == "database.db"},
    }
    assert leftovers(tmp_path) == []
