"""``raybundle nerf train|eval|render|mesh`` on the lego subset, the bad-input exits, and torch staying out of
``import raybundle.cli``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from raybundle.cli import EXIT_BAD_INPUT, EXIT_OK, main

REPO = Path(__file__).resolve().parents[2]


def test_the_cli_does_not_import_torch():
    code = "import sys, raybundle, raybundle.cli\nraybundle.cli.build_parser()\nprint('torch' in sys.modules)"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={"PYTHONPATH": str(REPO / "src")}, check=True
    )
    assert proc.stdout.strip() == "False"


@pytest.fixture(scope="module")
def run(test_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("nerf") / "run"
    code = main(
        [
            "nerf",
            "train",
            str(test_data / "lego_tiny"),
            "-o",
            str(out),
            "--downscale",
            "4",
            "--steps",
            "60",
            "--threads",
            "2",
            "--device",
            "cpu",
            "--holdout-every",
            "8",
            "--quiet",
        ]
    )
    return code, out


def test_train_writes_checkpoint_report_and_curve(run):
    code, out = run
    assert code == EXIT_OK
    report = json.loads((out / "report.json").read_text())
    assert report["steps"] == 60 and report["views"] == {"train": 14, "held_out": 2}
    assert report["psnr"] > 14.0 and 0 < report["ssim"] <= 1
    assert (out / "psnr.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "checkpoint.pt").stat().st_size > 100_000


def test_eval_renders_any_transforms_file(run, test_data, tmp_path, capsys):
    code, out = run
    assert code == EXIT_OK
    capsys.readouterr()
    code = main(
        [
            "nerf",
            "eval",
            str(out),
            "--transforms",
            str(test_data / "lego_tiny" / "transforms_train.json"),
            "-o",
            str(tmp_path / "ev"),
            "--json",
        ]
    )
    assert code == EXIT_OK
    metrics = json.loads(capsys.readouterr().out)
    assert len(metrics["views"]) == 16
    assert metrics["psnr"] == pytest.approx(np.mean([v["psnr"] for v in metrics["views"]]))
    assert metrics["psnr"] > 14.0
    assert (tmp_path / "ev" / "r_0.png").is_file() and (tmp_path / "ev" / "metrics.json").is_file()


def test_render_video_and_mesh(run, tmp_path):
    import imageio.v2 as imageio

    code, out = run
    assert code == EXIT_OK
    gif = tmp_path / "orbit.gif"
    assert (
        main(
            [
                "nerf",
                "render",
                str(out),
                "--path",
                "orbit",
                "-o",
                str(gif),
                "--frames",
                "3",
                "--what",
                "both",
                "--quiet",
            ]
        )
        == EXIT_OK
    )
    frames = imageio.mimread(gif)
    assert len(frames) == 3 and frames[0].shape[:2] == (25, 50)
    ply = tmp_path / "mesh.ply"
    assert main(["nerf", "mesh", str(out), "-o", str(ply), "--resolution", "32", "--level", "2", "--quiet"]) == 0
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(ply))
    assert len(mesh.triangles) > 10 and mesh.has_vertex_colors()
    # The lego sits at the origin of the world, well inside the cameras' 4.03 radius.
    assert np.abs(np.asarray(mesh.vertices)).max() < 2.0


def test_bad_inputs_exit_2_with_a_message(tmp_path, test_data, capsys):
    assert main(["nerf", "train", str(tmp_path / "nothing"), "-o", str(tmp_path / "r")]) == EXIT_BAD_INPUT
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "lego"
    bad.mkdir()
    doc = json.loads((test_data / "lego_tiny" / "transforms_train.json").read_text())
    (bad / "transforms.json").write_text(json.dumps(doc, indent=1))
    assert main(["nerf", "train", str(bad), "-o", str(tmp_path / "r"), "--steps", "1"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "transforms.json:" in err and "frames[0] (./train/r_0)" in err and "Traceback" not in err
    assert main(["nerf", "eval", str(tmp_path / "r2"), "--transforms", str(bad / "transforms.json")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    import torch

    if not torch.cuda.is_available():
        assert (
            main(["nerf", "train", str(test_data / "lego_tiny"), "-o", str(tmp_path / "r"), "--device", "cuda"])
            == EXIT_BAD_INPUT
        )
        assert "no CUDA GPU" in capsys.readouterr().err


def test_sfm_writes_transforms_json_that_nerf_reads_back(tmp_path):
    from raybundle.camera.camera import Camera
    from raybundle.cli.sfm import _write_transforms
    from raybundle.geometry.rigid import Rigid3
    from raybundle.io.nerf import read_transforms_json
    from raybundle.scene.reconstruction import Reconstruction

    images = tmp_path / "photos"
    images.mkdir()
    rec = Reconstruction()
    cid = rec.add_camera(Camera("SIMPLE_RADIAL", [30.0, 15.5, 11.5, 0.01], 32, 24))
    poses = {}
    for k in range(2):
        from PIL import Image

        Image.fromarray(np.zeros((24, 32, 3), np.uint8)).save(images / f"p{k}.png")
        poses[f"p{k}.png"] = Rigid3.from_rotvec([0.0, 0.2 * k, 0.0], [0.1 * k, 0.0, 2.0])
        rec.add_image(f"p{k}.png", cid, np.zeros((0, 2)), cam_from_world=poses[f"p{k}.png"])
    (tmp_path / "out").mkdir()  # raybundle sfm creates OUTPUT before writing into it
    path = _write_transforms(rec, str(images), str(tmp_path / "out" / "transforms.json"), str(tmp_path / "out"))
    doc = json.loads(Path(path).read_text())
    assert doc["frames"][0]["file_path"] == "../photos/p0.png"
    frames = read_transforms_json(path)
    for name, frame in frames.items():
        np.testing.assert_allclose(frame.cam_from_world.matrix(), poses[name].matrix(), atol=1e-12)
        assert (Path(path).parent / doc["frames"][0]["file_path"]).is_file()


def test_set_overrides_a_model_and_a_training_setting(test_data, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["nerf", "train", str(test_data / "lego_tiny"), "-o", str(out), "--downscale", "4", "--steps", "3"]
    args += ["--threads", "1", "--device", "cpu", "--quiet", "--set", "levels=4", "--set", "batch_samples=2048"]
    assert main(args) == EXIT_OK
    report = json.loads((out / "report.json").read_text())
    assert report["config"]["levels"] == 4 and report["settings"] == ["levels=4", "batch_samples=2048"]
    # Misspelt keys and bad values exit 2 before any image is read, naming the item.
    for item, words in (
        ("levles=4", "unknown setting 'levles'"),
        ("levels=4.5", "not a int"),
        ("lr=-1", "must be positive"),
        ("levels", "expected KEY=VALUE"),
    ):
        assert main(["nerf", "train", str(tmp_path / "nothing"), "-o", str(tmp_path / "r"), "--set", item]) == 2
        err = capsys.readouterr().err
        assert f"--set {item}" in err and words in err and "Traceback" not in err
