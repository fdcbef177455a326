"""Tests for the ``raybundle ba`` command line: exit codes, the iteration table, reports, outputs, bad input.

Most tests call ``raybundle.cli.main`` in-process; one runs the installed console script to check the real exit
code. Data: the real BAL files shipped in tests/data/bal (see its SOURCE.md); every output goes under tmp_path.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raybundle import read_bal
from raybundle.cli import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, main
from raybundle.geometry.rotation import rotvec_to_matrix

DATA = Path(__file__).resolve().parent / "data" / "bal"
DUBROVNIK = DATA / "dubrovnik-3-7-pre.txt"  # 3 cameras, 7 points, 19 observations
LADYBUG_SHRINK = DATA / "ladybug-problem-49-7776-pre-shrink-1800.txt"  # 49 cameras, 1800 points, 10863 obs

REPORT_KEYS = (
    "num_cameras", "num_points", "num_observations", "initial_cost", "final_cost", "initial_rms_px",
    "final_rms_px", "iterations", "termination", "solve_seconds", "history",
)
TERMINATIONS = {"CONVERGENCE", "NO_CONVERGENCE"}


def _run(argv: list[str]) -> tuple[int, str, str]:
    """main(argv) in-process with stdout and stderr captured (usable from module-scoped fixtures)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _load(path: Path) -> dict:
    with open(path) as f:
        return json.load(f)


def _check_report(rep: dict, cameras: int, points: int, observations: int) -> None:
    """The report holds every documented key, and its values agree with each other."""
    missing = [k for k in REPORT_KEYS if k not in rep]
    assert not missing, f"report lacks {missing}"
    assert (rep["num_cameras"], rep["num_points"], rep["num_observations"]) == (cameras, points, observations)
    assert rep["termination"] in TERMINATIONS
    hist = rep["history"]
    assert isinstance(hist, list) and hist
    for k, rec in enumerate(hist):
        assert {"iteration", "cost", "elapsed_seconds"} <= rec.keys()
        assert rec["iteration"] == k
        assert math.isfinite(rec["cost"]) and rec["cost"] >= 0
    assert rep["iterations"] == len(hist) - 1
    assert hist[0]["cost"] == rep["initial_cost"]
    assert hist[-1]["cost"] == rep["final_cost"]
    elapsed = [rec["elapsed_seconds"] for rec in hist]
    assert all(b >= a for a, b in itertools.pairwise(elapsed)), elapsed
    assert 0 <= elapsed[-1] <= rep["solve_seconds"]
    for key in ("initial_cost", "final_cost", "initial_rms_px", "final_rms_px", "solve_seconds"):
        assert math.isfinite(rep[key]) and rep[key] >= 0, key
    # cost = 0.5·Σ‖r‖² with the trivial loss, so RMS = sqrt(2·cost / M)
    if rep.get("loss", "trivial") == "trivial":
        for which in ("initial", "final"):
            rms = math.sqrt(2 * rep[f"{which}_cost"] / observations)
            assert rep[f"{which}_rms_px"] == pytest.approx(rms, rel=1e-9)


# ---------------------------------------------------------------- a full default run on Dubrovnik


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """One default `raybundle ba dubrovnik -o out.txt --report report.json` run."""
    tmp = tmp_path_factory.mktemp("solved")
    out, report = tmp / "out.txt", tmp / "report.json"
    code, stdout, stderr = _run(["ba", DUBROVNIK, "-o", out, "--report", report])
    return {"code": code, "stdout": stdout, "stderr": stderr, "out": out, "report": report, "tmp": tmp}


def test_success_exit_code_and_table(solved):
    assert solved["code"] == EXIT_OK, solved["stderr"]
    lines = solved["stdout"].splitlines()
    headers = [i for i, line in enumerate(lines) if "iter" in line and "cost" in line]
    assert headers, solved["stdout"]
    rep = _load(solved["report"])
    # one table row per history record, right after the header, each starting with its iteration number
    rows = lines[headers[0] + 1 : headers[0] + 1 + len(rep["history"])]
    assert [int(row.split()[0]) for row in rows] == list(range(len(rep["history"])))
    assert [float(row.split()[1]) for row in rows] == pytest.approx([r["cost"] for r in rep["history"]], rel=1e-6)
    assert f"wrote {solved['out']}" in solved["stdout"]
    assert f"wrote {solved['report']}" in solved["stdout"]


def test_success_report(solved):
    assert solved["code"] == EXIT_OK, solved["stderr"]
    rep = _load(solved["report"])
    _check_report(rep, 3, 7, 19)
    assert rep["final_cost"] < rep["initial_cost"]
    assert rep["final_rms_px"] < rep["initial_rms_px"]
    assert rep["iterations"] >= 1


def test_table_has_no_nan_gradient(solved):
    lines = solved["stdout"].splitlines()
    start = next(i for i, line in enumerate(lines) if "iter" in line and "cost" in line) + 1
    rows = [line for line in lines[start:] if line.split() and line.split()[0].isdigit()]
    assert rows
    assert not any("nan" in row for row in rows), rows[:3]


def test_output_round_trip_cost(solved):
    """-o writes a BAL file with the same counts whose cost, re-evaluated with 0 iterations, is the final cost."""
    assert solved["code"] == EXIT_OK, solved["stderr"]
    first = _load(solved["report"])
    problem = read_bal(solved["out"])
    assert (problem.num_cameras, problem.num_points, problem.num_observations) == (3, 7, 19)
    assert open(solved["out"], "rb").read(3) != b"BZh"

    report0 = solved["tmp"] / "r0.json"
    code, _, stderr = _run(["ba", solved["out"], "--max-iterations", "0", "--report", report0, "--quiet"])
    assert code == EXIT_OK, stderr
    rep0 = _load(report0)
    _check_report(rep0, 3, 7, 19)
    assert rep0["iterations"] == 0 and len(rep0["history"]) == 1
    assert rep0["initial_cost"] == rep0["final_cost"]
    assert rep0["final_cost"] == pytest.approx(first["final_cost"], rel=1e-9)


# ---------------------------------------------------------------- bz2, new folders, the larger problem


def test_bz2_output_into_new_folder_ladybug(tmp_path):
    """The shrunk Ladybug problem; -o .bz2 and --report into folders that do not exist yet; .bz2 reads back."""
    out = tmp_path / "new" / "deeper" / "out.bz2"
    report = tmp_path / "other" / "r.json"
    code, stdout, stderr = _run(["ba", LADYBUG_SHRINK, "--max-iterations", "3", "-o", out, "--report", report])
    assert code == EXIT_OK, stderr
    assert "iter" in stdout
    assert out.read_bytes()[:3] == b"BZh"
    problem = read_bal(out)
    assert (problem.num_cameras, problem.num_points, problem.num_observations) == (49, 1800, 10863)
    rep = _load(report)
    _check_report(rep, 49, 1800, 10863)
    assert rep["final_cost"] < rep["initial_cost"]
    assert rep["iterations"] <= 3
    # no temporary files are left beside the outputs
    assert sorted(os.listdir(out.parent)) == ["out.bz2"]
    assert sorted(os.listdir(report.parent)) == ["r.json"]

    # a .bz2 input is read, and its cost is the first run's final cost
    report0 = tmp_path / "r0.json"
    code, _, stderr = _run(["ba", out, "--max-iterations", "0", "--report", report0, "--quiet"])
    assert code == EXIT_OK, stderr
    assert _load(report0)["final_cost"] == pytest.approx(rep["final_cost"], rel=1e-9)


# ---------------------------------------------------------------- solver choices


@pytest.mark.parametrize("solver", ["auto", "dense_schur", "sparse_schur", "iterative_schur"])
def test_each_linear_solver(tmp_path, solver):
    report = tmp_path / "r.json"
    code, out, err = _run(["ba", DUBROVNIK, "--linear-solver", solver, "--max-iterations", "10",
                           "--report", report, "--quiet"])
    assert code == EXIT_OK, err
    assert out == ""
    rep = _load(report)
    _check_report(rep, 3, 7, 19)
    assert rep["final_cost"] < 0.01 * rep["initial_cost"]
    if solver != "auto":
        assert rep["linear_solver"] == solver
    else:
        assert rep["linear_solver"] in {"dense_schur", "sparse_schur"}


@pytest.mark.parametrize(
    "extra",
    [["--loss", "huber:1.0"], ["--minimizer", "gauss_newton_line_search"]],
    ids=["huber", "line_search"],
)
def test_robust_loss_and_minimizer(tmp_path, extra):
    report = tmp_path / "r.json"
    code, _, err = _run(["ba", DUBROVNIK, *extra, "--max-iterations", "10", "--threads", "1",
                         "--report", report, "--quiet"])
    assert code == EXIT_OK, err
    rep = _load(report)
    _check_report(rep, 3, 7, 19)
    assert rep["final_cost"] < rep["initial_cost"]
    if extra[0] == "--loss":
        assert rep["loss"] == "huber:1.0"


# ---------------------------------------------------------------- --quiet and --json


def test_quiet_prints_nothing(tmp_path, capsys):
    out = tmp_path / "out.txt"
    code = main(["ba", str(DUBROVNIK), "--max-iterations", "3", "--quiet", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == EXIT_OK, captured.err
    assert captured.out == ""
    assert "error" not in captured.err
    assert read_bal(out).num_observations == 19


def test_json_prints_only_json(tmp_path, capsys):
    report = tmp_path / "r.json"
    out = tmp_path / "out.txt"
    code = main(["ba", str(DUBROVNIK), "--max-iterations", "5", "--json", "--report", str(report), "-o", str(out)])
    captured = capsys.readouterr()
    assert code == EXIT_OK, captured.err
    doc = json.loads(captured.out)  # the whole of stdout is one JSON document
    _check_report(doc, 3, 7, 19)
    assert doc == _load(report)
    assert out.is_file()


# ---------------------------------------------------------------- bad input: exit 2, file:line on stderr


def _dubrovnik_lines() -> list[str]:
    return DUBROVNIK.read_text().splitlines(keepends=True)


def _truncated(path: Path) -> int:
    path.write_text("".join(_dubrovnik_lines()[:59]))
    return 59  # the last line that holds a value


def _non_numeric(path: Path) -> int:
    lines = _dubrovnik_lines()
    lines[25] = "abc\n"  # line 26: camera 0 t1
    path.write_text("".join(lines))
    return 26


def _camera_index_out_of_range(path: Path) -> int:
    lines = _dubrovnik_lines()
    assert lines[3].startswith("1 0 ")
    lines[3] = "3" + lines[3][1:]  # line 4: observation 1 names camera 3 of 3
    path.write_text("".join(lines))
    return 4


def _point_index_out_of_range(path: Path) -> int:
    lines = _dubrovnik_lines()
    lines[3] = "1 7" + lines[3][3:]  # line 4: observation 1 names point 7 of 7
    path.write_text("".join(lines))
    return 4


@pytest.mark.parametrize(
    ("make", "what"),
    [
        (_truncated, "truncated"),
        (_non_numeric, "'abc'"),
        (_camera_index_out_of_range, "camera index 3 is out of range"),
        (_point_index_out_of_range, "point index 7 is out of range"),
    ],
    ids=["truncated", "non_numeric", "camera_index", "point_index"],
)
def test_malformed_bal(tmp_path, capsys, make, what):
    bad = tmp_path / "bad.txt"
    line = make(bad)
    out, report = tmp_path / "out.txt", tmp_path / "r.json"
    code = main(["ba", str(bad), "-o", str(out), "--report", str(report)])
    captured = capsys.readouterr()
    assert code == EXIT_BAD_INPUT
    assert captured.err.startswith("raybundle: error: ")
    assert f"{bad}:{line}: " in captured.err
    assert what in captured.err
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert not out.exists() and not report.exists()
    assert sorted(os.listdir(tmp_path)) == ["bad.txt"]


def test_a_problem_larger_than_the_memory_is_refused_before_solving(tmp_path, capsys, monkeypatch):
    from raybundle.optim import estimate_memory_mb

    need = estimate_memory_mb(read_bal(DUBROVNIK))
    monkeypatch.setenv("RAYBUNDLE_MEMORY_MB", str(need / 2))
    out = tmp_path / "out.txt"
    code = main(["ba", str(DUBROVNIK), "-o", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert code == EXIT_BAD_INPUT
    assert f"{DUBROVNIK}: solving needs about" in captured.err and "MB is available" in captured.err
    assert not out.exists()
    monkeypatch.setenv("RAYBUNDLE_MEMORY_MB", str(need * 2))
    assert main(["ba", str(DUBROVNIK), "-o", str(out), "--quiet", "--max-iterations", "2"]) == EXIT_OK


def test_missing_file(tmp_path, capsys):
    missing = tmp_path / "nope.txt"
    out = tmp_path / "out.txt"
    code = main(["ba", str(missing), "-o", str(out)])
    captured = capsys.readouterr()
    assert code == EXIT_BAD_INPUT
    assert f"raybundle: error: {missing}: no such file" in captured.err
    assert not out.exists()


@pytest.mark.parametrize("loss", ["huber", "huber:x", "nope:1", "cauchy:-1", "tukey:0"])
def test_bad_loss(tmp_path, capsys, loss):
    out = tmp_path / "out.txt"
    code = main(["ba", str(DUBROVNIK), "--loss", loss, "-o", str(out)])
    captured = capsys.readouterr()
    assert code == EXIT_BAD_INPUT
    assert captured.err.startswith("raybundle: error: --loss: ")
    assert captured.out == ""
    assert not out.exists()


def test_negative_max_iterations(tmp_path, capsys):
    out = tmp_path / "out.txt"
    code = main(["ba", str(DUBROVNIK), "--max-iterations", "-1", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == EXIT_BAD_INPUT
    assert "--max-iterations" in captured.err
    assert not out.exists()


@pytest.mark.parametrize(
    "extra",
    [
        ["--linear-solver", "cholmod"],
        ["--threads", "0"],
        ["--threads", "-2"],
        ["--max-iterations", "1.5"],
        ["--function-tolerance", "-1"],
        ["--function-tolerance", "nan"],
        ["--minimizer", "dogleg"],
    ],
    ids=lambda e: " ".join(e),
)
def test_argparse_errors_exit_2(tmp_path, capsys, extra):
    out = tmp_path / "out.txt"
    with pytest.raises(SystemExit) as exc:
        main(["ba", str(DUBROVNIK), *extra, "-o", str(out)])
    assert exc.value.code == EXIT_BAD_INPUT
    assert extra[0] in capsys.readouterr().err
    assert not out.exists()


def test_no_subcommand_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == EXIT_BAD_INPUT


# ---------------------------------------------------------------- solver failure: exit 1, no outputs


def test_solver_failure_leaves_no_output(tmp_path, capsys):
    """A point at a camera centre makes the initial cost non-finite: exit 1 and neither -o nor --report written."""
    lines = _dubrovnik_lines()
    cam = np.array([float(s) for s in lines[22:31]])  # camera 0 on lines 23–31
    centre = -rotvec_to_matrix(cam[:3]).T @ cam[3:6]  # BAL: P = R·X + t = 0 at X = −Rᵀt
    assert all(s.strip() for s in lines[52:55])  # point 0 on lines 53–55
    lines[52:55] = [f"{float(v)!r}\n" for v in centre]
    bad = tmp_path / "degenerate.txt"
    bad.write_text("".join(lines))
    out, report = tmp_path / "sub" / "out.txt", tmp_path / "r.json"
    code = main(["ba", str(bad), "-o", str(out), "--report", str(report)])
    captured = capsys.readouterr()
    assert code == EXIT_FAILURE
    assert "raybundle: error: bundle adjustment failed" in captured.err
    assert not out.exists() and not report.exists()
    files = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert files == ["degenerate.txt"]  # the output folder may exist, but holds nothing


# ---------------------------------------------------------------- unwritable outputs


def test_unwritable_output_is_bad_input(tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("")
    code = main(["ba", str(DUBROVNIK), "--max-iterations", "1", "--quiet", "-o", str(blocker / "out.txt")])
    assert code == EXIT_BAD_INPUT
    assert "raybundle: error:" in capsys.readouterr().err


def test_unwritable_report_leaves_no_output(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("")
    out = tmp_path / "out.txt"
    code = main(["ba", str(DUBROVNIK), "--max-iterations", "1", "--quiet", "-o", str(out),
                 "--report", str(blocker / "r.json")])
    assert code == EXIT_BAD_INPUT
    assert not out.exists()


def test_output_naming_a_folder_is_bad_input(tmp_path, capsys):
    code = main(["ba", str(DUBROVNIK), "--quiet", "-o", str(tmp_path)])
    assert code == EXIT_BAD_INPUT
    assert "is a folder" in capsys.readouterr().err


# ---------------------------------------------------------------- the installed console script


def test_console_script_exit_code(tmp_path):
    """The real process exit status of the installed `raybundle` script (sys.exit(main()))."""
    script = Path(sys.executable).with_name("raybundle")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "raybundle.cli"]
    missing = tmp_path / "missing.txt"
    out = tmp_path / "out.txt"
    proc = subprocess.run([*cmd, "ba", str(missing), "-o", str(out)], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert f"raybundle: error: {missing}: no such file" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
    assert not out.exists()
