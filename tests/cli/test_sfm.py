"""``raybundle sfm`` end to end on the Unity Hall sample, plus its bad-input paths."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from raybundle.cli import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, main

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "data" / "unityhall"


@pytest.fixture(scope="module")
def unityhall_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sfm") / "out"
    code = main(["sfm", str(SAMPLE), "-o", str(out), "--calibration", str(SAMPLE / "calibration.txt"), "--quiet"])
    return code, out


def test_writes_the_model_the_ply_the_picture_and_the_report(unityhall_run):
    code, out = unityhall_run
    assert code == EXIT_OK
    for name in ("cameras", "images", "points3D"):
        assert (out / "sparse" / "0" / f"{name}.bin").is_file()
        assert (out / "sparse" / "0" / f"{name}.txt").is_file()
    assert (out / "reconstruction.png").stat().st_size > 10_000
    report = json.loads((out / "report.json").read_text())
    best = report["models"][0]
    assert best["registered_images"] == 5 and report["num_images"] == 5
    assert report["unregistered_images"] == [] and report["unregistered_reasons"] == {}
    assert best["points"] > 500
    assert best["mean_reprojection_error_px"] < 1.0
    assert best["mean_track_length"] >= 2.0
    assert best["cameras"]["1"]["params"] == pytest.approx([531.122155322710, 531.541737503901,
                                                            407.192550839899, 313.308715048366])  # held fixed
    for stage in ("features", "matching", "mapping"):
        assert report["seconds"][stage] > 0
    # What the HTML report draws: it is written beside report.json.
    assert (out / "report.html").stat().st_size > 1_000_000
    assert sorted(report["image_names"]) == sorted(best["images"]) == sorted(best["registration_order"])
    assert len(report["num_keypoints"]) == 5 and min(report["num_keypoints"]) > 500
    graph = report["match_graph"]
    assert len(graph["pairs"]) == graph["num_pairs_verified"]
    assert max(n for _, _, n in graph["pairs"]) == graph["inliers"]["max"]
    assert all(0 <= i < j < 5 for i, j, _ in graph["pairs"])
    adjustments = best["global_bundle_adjustments"]
    assert adjustments and adjustments[-1]["num_images"] == 5
    for adj in adjustments:
        costs = [c for _, c, _ in adj["history"]]
        assert costs[0] == pytest.approx(adj["initial_cost"]) and min(costs) == pytest.approx(adj["final_cost"])


def test_pycolmap_reads_the_model_and_agrees(unityhall_run):
    import pycolmap
    _, out = unityhall_run
    ours = json.loads((out / "report.json").read_text())["models"][0]
    rec = pycolmap.Reconstruction(str(out / "sparse" / "0"))
    assert rec.num_reg_images() == 5
    assert rec.num_points3D() == ours["points"]
    # COLMAP averages the points' mean errors; recomputed by pycolmap from our poses, cameras and tracks.
    from raybundle.io.colmap import read_model

    mine = read_model(out / "sparse" / "0")
    rec.update_point_3d_errors()
    per_point = np.mean([p.error for p in mine.points.values()])
    assert rec.compute_mean_reprojection_error() == pytest.approx(per_point, rel=1e-6)


def test_ply_holds_the_points_and_camera_frusta(unityhall_run):
    from raybundle.io.ply import read_ply

    _, out = unityhall_run
    cloud = read_ply(out / "points.ply")
    points = json.loads((out / "report.json").read_text())["models"][0]["points"]
    assert len(cloud.points) == points + 5 * 5  # each frustum: the centre and four image corners
    assert np.all(cloud.colors[points:] == [255, 0, 0])


def test_second_run_reuses_the_cached_features(unityhall_run, capsys):
    _, out = unityhall_run
    again = out.parent / "again"
    code = main(["sfm", str(SAMPLE), "-o", str(again), "--calibration", str(SAMPLE / "calibration.txt"),
                 "--workspace", str(out / "workspace"), "--no-plot", "--no-report"])
    assert code == EXIT_OK
    assert "(5 from the cache)" in capsys.readouterr().out
    assert (again / "report.json").is_file() and not (again / "report.html").exists()


def test_corrupt_image_is_reported_and_skipped(tmp_path, capsys):
    images = tmp_path / "images"
    images.mkdir()
    for name in ("1.png", "2.png", "3.png"):
        shutil.copyfile(SAMPLE / name, images / name)
    (images / "0_broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really an image")
    code = main(["sfm", str(images), "-o", str(tmp_path / "out"), "--calibration", str(SAMPLE / "calibration.txt"),
                 "--no-plot", "--no-report"])
    captured = capsys.readouterr()
    assert code == EXIT_OK
    assert "0_broken.png" in captured.out
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert any("0_broken.png" in path for path in report["failed_images"])
    assert report["models"][0]["registered_images"] == 3


def test_matches_mode_uses_the_seed_files(tmp_path, test_data):
    seed = test_data / "wpi_rbe549_p3data_unityhall"
    code = main(["sfm", str(SAMPLE), "-o", str(tmp_path), "--calibration", str(SAMPLE / "calibration.txt"),
                 "--matches", str(seed), "--no-plot", "--no-report", "--quiet"])
    assert code == EXIT_OK
    best = json.loads((tmp_path / "report.json").read_text())["models"][0]
    assert best["registered_images"] == 5 and best["points"] > 800


def test_no_initial_pair_fails_cleanly_and_keeps_the_workspace(tmp_path, capsys, test_data):
    images = tmp_path / "images"
    images.mkdir()
    shutil.copyfile(SAMPLE / "1.png", images / "a.png")
    leuven = sorted((test_data / "opencv_samples_leuven_pair").glob("*.jpg"))[0]
    shutil.copyfile(leuven, images / "b.jpg")
    code = main(["sfm", str(images), "-o", str(tmp_path / "out"), "--no-plot"])
    assert code == EXIT_FAILURE
    assert "no usable initial image pair" in capsys.readouterr().err
    assert len(list((tmp_path / "out" / "workspace" / "features").glob("*.npz"))) == 2
    assert not (tmp_path / "out" / "report.json").exists()


@pytest.mark.parametrize("case", ["missing folder", "one image", "bad calibration"])
def test_bad_input_exits_2_with_a_message(tmp_path, capsys, case):
    images = tmp_path / "images"
    args = ["sfm", str(images), "-o", str(tmp_path / "out")]
    if case != "missing folder":
        images.mkdir()
        shutil.copyfile(SAMPLE / "1.png", images / "1.png")
    if case == "bad calibration":
        shutil.copyfile(SAMPLE / "2.png", images / "2.png")
        bad = tmp_path / "K.txt"
        bad.write_text("531 0 407\n0 531 x\n0 0 1\n")
        args += ["--calibration", str(bad)]
    assert main(args) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert {"missing folder": "no such folder", "one image": "need at least two",
            "bad calibration": "K.txt:2"}[case] in err


# --- Options users reach for: presets, SIFT, image size, one camera ----------------------------------------------

def _parse(*extra):
    from raybundle.cli import build_parser

    return build_parser().parse_args(["sfm", str(SAMPLE), "-o", "out", *extra])


def test_presets_and_explicit_options_override_them():
    from raybundle.cli.sfm import PRESET_NAMES, sfm_options
    from raybundle.features.detect import FeatureOptions
    from raybundle.sfm.pipeline import PRESETS

    assert set(PRESET_NAMES) == set(PRESETS)
    default = sfm_options(_parse())
    assert default.feature_options() == FeatureOptions() and default.shared_camera is None
    fast = sfm_options(_parse("--preset", "fast"))
    assert fast.features.max_num_features == 4096 and fast.features.max_image_size == 1600
    assert fast.mapper.local_ba_max_iterations < default.mapper.local_ba_max_iterations
    accurate = sfm_options(_parse("--preset", "accurate"))
    assert accurate.features.max_num_features == 16384 and accurate.features.peak_threshold == 0.01
    assert accurate.mapper.global_ba_max_iterations > default.mapper.global_ba_max_iterations
    mixed = sfm_options(_parse("--preset", "fast", "--max-features", "5000", "--upright", "--single-camera",
                               "--sift-octave-layers", "4", "--sift-peak-threshold", "0.03",
                               "--sift-edge-threshold", "12", "--max-image-size", "0"))
    f = mixed.feature_options()
    assert (f.max_num_features, f.num_octave_layers, f.peak_threshold, f.edge_threshold) == (5000, 4, 0.03, 12.0)
    assert f.upright and f.max_image_size is None  # 0: no limit, over the preset's 1600
    assert mixed.shared_camera is True and mixed.mapper == fast.mapper
    assert sfm_options(_parse("--per-image-camera")).shared_camera is False


@pytest.mark.parametrize("flags, words", [
    (["--sift-edge-threshold", "0"], "--sift-edge-threshold"),
    (["--sift-octave-layers", "0"], "--sift-octave-layers"),
    (["--sift-peak-threshold", "-0.01"], "--sift-peak-threshold"),
    (["--max-image-size", "-5"], "--max-image-size"),
    (["--max-image-size", "big"], "--max-image-size"),
    (["--max-features", "0"], "--max-features"),
    (["--preset", "turbo"], "--preset"),
    (["--single-camera", "--per-image-camera"], "not allowed with"),
])
def test_bad_option_values_exit_2(flags, words, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sfm", str(SAMPLE), "-o", str(tmp_path / "out"), *flags])
    assert exc.value.code == EXIT_BAD_INPUT
    assert words in capsys.readouterr().err


def test_option_checks_after_parsing_exit_2(tmp_path, capsys):
    assert main(["sfm", str(SAMPLE), "-o", str(tmp_path / "a"), "--sift-peak-threshold", "inf"]) == EXIT_BAD_INPUT
    assert "peak_threshold must be finite" in capsys.readouterr().err
    assert main(["sfm", str(SAMPLE), "-o", str(tmp_path / "b"), "--camera-model", "FISHEYE9"]) == EXIT_BAD_INPUT
    assert "FISHEYE9" in capsys.readouterr().err


def test_fast_preset_with_small_detection_images_and_one_camera(tmp_path):
    """Detection at half size (400 px wide): keypoints come back in full-size pixels, so the model still fits the
    800 × 600 calibration to well under two pixels."""
    out = tmp_path / "out"
    code = main(["sfm", str(SAMPLE), "-o", str(out), "--calibration", str(SAMPLE / "calibration.txt"), "--quiet",
                 "--preset", "fast", "--max-image-size", "400", "--single-camera", "--upright", "--no-plot",
                 "--no-report"])
    assert code == EXIT_OK
    report = json.loads((out / "report.json").read_text())
    assert report["preset"] == "fast"
    assert report["feature_options"]["max_image_size"] == 400 and report["feature_options"]["upright"] is True
    best = report["models"][0]
    assert best["registered_images"] == 5 and len(best["cameras"]) == 1
    assert best["mean_reprojection_error_px"] < 1.5


def test_single_camera_needs_one_image_size(tmp_path, capsys):
    import cv2

    images = tmp_path / "images"
    images.mkdir()
    for name in ("1.png", "2.png"):
        shutil.copyfile(SAMPLE / name, images / name)
    small = cv2.resize(cv2.imread(str(SAMPLE / "3.png")), (400, 300), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(images / "3.png"), small)
    code = main(["sfm", str(images), "-o", str(tmp_path / "out"), "--single-camera", "--no-plot", "--quiet"])
    assert code == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "3.png" in err and "one shared camera needs one image size" in err
