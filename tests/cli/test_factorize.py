"""Tests for ``raybundle factorize``: outputs on the hotel sequence, automatic missing-data mode, exit codes."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from raybundle.cli import EXIT_BAD_INPUT, EXIT_OK, main
from raybundle.factorization import factorize
from raybundle.io.images import read_image
from raybundle.io.tracks import read_tracks


def run(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def synthetic_npy(path, missing: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-50, 50, (40, 3))
    rot = Rotation.random(8, random_state=seed).as_matrix()
    w = np.vstack([rot[:, 0] @ x.T + 200, rot[:, 1] @ x.T + 150]) + rng.normal(0, 0.2, (16, 40))
    mask = rng.random((8, 40)) >= missing
    mask[:2] = True
    np.save(path, np.where(np.vstack([mask, mask]), w, np.nan))
    return path


def read_ply(path) -> np.ndarray:
    from raybundle.io.ply import read_ply as read

    return read(path).points


def test_factorize_hotel_writes_outputs(test_data, tmp_path):
    path = test_data / "cmu_hotel_tracked_points" / "point_trajectory.mat"
    code, out, err = run("factorize", path, "-o", tmp_path / "out")
    assert code == EXIT_OK, err
    expected = factorize(read_tracks(path).w)
    assert f"residual RMS {expected.residual_rms_px:.4f} px" in out
    np.testing.assert_allclose(read_ply(tmp_path / "out" / "shape.ply"), expected.shape, rtol=1e-12, atol=1e-9)
    report = json.loads((tmp_path / "out" / "motion.json").read_text())
    assert report["method"] == "svd" and report["num_frames"] == 51 and report["num_points"] == 491
    assert report["residual_rms_px"] == pytest.approx(expected.residual_rms_px)
    assert len(report["frames"]) == 51
    np.testing.assert_allclose([f["i"] for f in report["frames"]], expected.rows_i)
    np.testing.assert_allclose([f["j"] for f in report["frames"]], expected.rows_j)
    np.testing.assert_allclose([f["translation"] for f in report["frames"]], expected.translation)
    image = read_image(tmp_path / "out" / "shape.png")
    assert image.shape[0] > 200 and image.shape[1] > 3 * image.shape[0] // 2  # three panels side by side
    assert image.std() > 10  # something was drawn
    assert not list((tmp_path / "out").glob(".*.tmp"))  # atomic writes left no temporaries


def test_factorize_nan_selects_als_and_missing_forces_it(tmp_path):
    gappy = synthetic_npy(tmp_path / "gappy.npy", missing=0.3)
    code, out, err = run("factorize", gappy, "-o", tmp_path / "a", "--json")
    assert code == EXIT_OK, err
    report = json.loads(out)
    assert report["method"] == "als" and report["converged"] and report["num_observations"] < 8 * 40
    assert report["residual_rms_px"] < 0.3  # noise σ = 0.2 px per coordinate
    full = synthetic_npy(tmp_path / "full.npy")
    code, out, _ = run("factorize", full, "-o", tmp_path / "b", "--quiet")
    assert code == EXIT_OK and out == ""
    assert json.loads((tmp_path / "b" / "motion.json").read_text())["method"] == "svd"
    code, out, _ = run("factorize", full, "-o", tmp_path / "c", "--missing", "--camera", "scaled_orthographic")
    assert code == EXIT_OK and "ALS factorization (scaled_orthographic)" in out
    report = json.loads((tmp_path / "c" / "motion.json").read_text())
    assert report["method"] == "als" and report["camera"] == "scaled_orthographic"
    assert read_ply(tmp_path / "c" / "shape.ply").shape == (40, 3)


def test_factorize_bad_input_exits_2_naming_the_file(tmp_path):
    code, _, err = run("factorize", tmp_path / "nope.mat", "-o", tmp_path / "out")
    assert code == EXIT_BAD_INPUT and "nope.mat: no such file" in err
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n4 5 6\n7 8\n")
    code, _, err = run("factorize", bad, "-o", tmp_path / "out")
    assert code == EXIT_BAD_INPUT and f"{bad}:3:" in err
    flat = tmp_path / "flat.npy"
    np.save(flat, np.tile(np.arange(10.0), (8, 1)))  # every frame the same: rank deficient
    code, _, err = run("factorize", flat, "-o", tmp_path / "out")
    assert code == EXIT_BAD_INPUT and f"{flat}: " in err and "rank-deficient" in err
    few = tmp_path / "few.npy"
    np.save(few, np.zeros((4, 10)))
    code, _, err = run("factorize", few, "-o", tmp_path / "out")
    assert code == EXIT_BAD_INPUT and "at least 3 frames" in err
    good = synthetic_npy(tmp_path / "good.npy")
    (tmp_path / "file").write_text("")
    code, _, err = run("factorize", good, "-o", tmp_path / "file")
    assert code == EXIT_BAD_INPUT and "not a folder" in err
    assert not (tmp_path / "out" / "motion.json").exists()
