"""``raybundle sfm --mapper global`` on the Unity Hall seed matches: a model of every image, written like the
incremental mapper's."""

import json
from pathlib import Path

from raybundle.cli import EXIT_BAD_INPUT, EXIT_OK, main
from raybundle.io.colmap import read_model

SAMPLE = Path(__file__).resolve().parents[2] / "data" / "unityhall"


def test_global_mapper_from_the_command_line(tmp_path, test_data):
    seed = test_data / "wpi_rbe549_p3data_unityhall"
    code = main(["sfm", str(SAMPLE), "-o", str(tmp_path), "--calibration", str(SAMPLE / "calibration.txt"),
                 "--matches", str(seed), "--mapper", "global", "--no-plot", "--quiet"])
    assert code == EXIT_OK
    report = json.loads((tmp_path / "report.json").read_text())
    best = report["models"][0]
    assert best["registered_images"] == 5 and best["points"] > 800
    assert best["mean_reprojection_error_px"] < 1.0
    assert "mapping/global positioning" in report["seconds"]
    assert read_model(str(tmp_path / "sparse" / "0")).num_registered_images == 5


def test_unknown_mapper_exits_2(tmp_path, capsys):
    try:
        main(["sfm", str(SAMPLE), "-o", str(tmp_path), "--mapper", "hierarchical"])
    except SystemExit as exc:  # argparse's choices
        assert exc.code == EXIT_BAD_INPUT
    else:
        raise AssertionError("an unknown --mapper was accepted")
    assert "--mapper" in capsys.readouterr().err
