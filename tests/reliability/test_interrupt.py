"""Ctrl-C at several points of a run, and two runs into one folder: the folder then holds one whole run.

The interruptions are real SIGINTs sent by the process to itself from inside the run (in-process, so each point is
hit exactly and costs no interpreter start-up); one more is sent from outside to a separate process. The two-process
tests start Python children that import only what they need.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _hostile import leftovers, run_cli, snapshot

import raybundle.cli.factorize as cli_factorize
import raybundle.factorization
import raybundle.io.ply
from raybundle.io import transaction

SRC = Path(raybundle.factorization.__file__).resolve().parents[1]


def _tracks(path: Path, seed: int) -> Path:
    """A complete measurement matrix (2F, P) of a random rigid shape under 8 orthographic views."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    x = rng.uniform(-50, 50, (30, 3))
    rot = Rotation.random(8, random_state=seed).as_matrix()
    np.save(path, np.vstack([rot[:, 0] @ x.T + 200, rot[:, 1] @ x.T + 150]) + rng.normal(0, 0.2, (16, 30)))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An old run in a folder, and the snapshot of a complete new run (made elsewhere) to compare with."""
    tmp = tmp_path_factory.mktemp("runs")
    old_in, new_in = _tracks(tmp / "old.npy", 1), _tracks(tmp / "new.npy", 2)
    assert run_cli("factorize", old_in, "-o", tmp / "old", "--quiet")[0] == 0
    assert run_cli("factorize", new_in, "-o", tmp / "new", "--quiet")[0] == 0
    return tmp, old_in, new_in


def _old_folder(runs, tmp_path) -> Path:
    import shutil

    tmp, _, _ = runs
    shutil.copytree(tmp / "old", tmp_path / "OUT")
    return tmp_path / "OUT"


def _expected(runs, which: str) -> dict:
    tmp, _, _ = runs
    snap = snapshot(tmp / which)
    return {k: v for k, v in snap.items() if k != "motion.json"}  # motion.json names the input path


def _sigint_after(module, name: str, monkeypatch, nth: int = 0) -> None:
    """Make ``module.name`` send SIGINT to this process after its ``nth`` call returns."""
    real = getattr(module, name)
    calls = [0]

    def wrapped(*args, **kwargs):
        result = real(*args, **kwargs)
        if calls[0] == nth:
            os.kill(os.getpid(), signal.SIGINT)
        calls[0] += 1
        return result

    monkeypatch.setattr(module, name, wrapped)


# (where the SIGINT arrives, module, function, nth call, which run the folder must then hold)
POINTS = [
    ("after solving", raybundle.factorization, "factorize", 0, "old"),
    ("after writing shape.ply", raybundle.io.ply, "write_ply", 0, "old"),
    ("after writing motion.json", cli_factorize, "write_json", 0, "old"),
    ("during the swap: after rename 1", transaction.os, "rename", 0, "new"),
    ("during the swap: after rename 4", transaction.os, "rename", 3, "new"),
    ("after the journal", transaction, "atomic_write", 0, "new"),
]


@pytest.mark.parametrize("point", POINTS, ids=[p[0] for p in POINTS])
def test_sigint_leaves_one_whole_run(runs, tmp_path, monkeypatch, point):
    _, module, name, nth, holds = point
    _, _, new_in = runs
    out = _old_folder(runs, tmp_path)
    _sigint_after(module, name, monkeypatch, nth)
    code, _, err = run_cli("factorize", new_in, "-o", out, "--quiet")
    monkeypatch.undo()
    assert code == 130 and "interrupted" in err and "Traceback" not in err
    got = {k: v for k, v in snapshot(out).items() if k != "motion.json"}
    assert got == _expected(runs, holds)
    assert leftovers(out) == []


def _child(code: str, *args, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def test_sigint_from_outside_to_a_running_command(runs, tmp_path):
    """A separate ``raybundle factorize`` gets SIGINT as soon as its staging folder exists: exit 130 (or 0 if it
    had finished), no traceback, and the folder holds the old run or the new one."""
    _, _, new_in = runs
    out = _old_folder(runs, tmp_path)
    child = _child(
        "import sys; from raybundle.cli import main; sys.exit(main(sys.argv[1:]))",
        "factorize",
        new_in,
        "-o",
        out,
        "--quiet",
    )
    deadline = time.monotonic() + 60
    while not any(n.startswith(".staging-") for n in os.listdir(out)) and child.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode in (0, 130), err
    assert "Traceback" not in err
    got = {k: v for k, v in snapshot(out).items() if k != "motion.json"}
    assert got in (_expected(runs, "old"), _expected(runs, "new"))
    assert leftovers(out) == []


HOLD_LOCK = """
import sys, time
from raybundle.io.transaction import RunTransaction
txn = RunTransaction(sys.argv[1]).__enter__()
print("locked", flush=True)
time.sleep(120)
"""


def test_second_run_is_refused_with_the_holders_pid_and_a_dead_holder_is_taken_over(runs, tmp_path):
    _, _, new_in = runs
    out = _old_folder(runs, tmp_path)
    holder = _child(HOLD_LOCK, out)
    try:
        assert holder.stdout.readline().strip() == "locked"
        code, _, err = run_cli("factorize", new_in, "-o", out, "--quiet")
        assert code == 2 and f"pid {holder.pid}" in err and str(out) in err
        assert {k: v for k, v in snapshot(out).items() if k != "motion.json"} == _expected(runs, "old")
    finally:
        holder.kill()  # SIGKILL: no clean-up; the kernel drops its lock
        holder.communicate()
    # The killed holder left its (empty) staging folder behind; the next run takes the lock over and clears it.
    code, _, err = run_cli("factorize", new_in, "-o", out, "--quiet")
    assert code == 0, err
    assert {k: v for k, v in snapshot(out).items() if k != "motion.json"} == _expected(runs, "new")
    assert leftovers(out) == []
    assert (out / ".lock").read_text().split() == [str(os.getpid())]


def test_two_commands_into_one_folder(runs, tmp_path):
    """Two ``raybundle factorize`` processes started together into one folder: each exits 0 or is refused (2,
    naming the folder); the folder holds one whole run, never a mix."""
    _, old_in, new_in = runs
    out = tmp_path / "OUT"
    code = "import sys; from raybundle.cli import main; sys.exit(main(sys.argv[1:]))"
    children = [_child(code, "factorize", src, "-o", out, "--quiet") for src in (old_in, new_in)]
    results = [(c.wait(timeout=120), c.communicate()[1]) for c in children]
    for rc, err in results:
        assert rc in (0, 2), err
        assert "Traceback" not in err
        if rc == 2:
            assert "in use by another raybundle run" in err and str(out) in err
    assert any(rc == 0 for rc, _ in results)
    got = {k: v for k, v in snapshot(out).items() if k != "motion.json"}
    assert got in (_expected(runs, "old"), _expected(runs, "new"))
    assert leftovers(out) == []
