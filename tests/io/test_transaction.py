"""Tests for raybundle.io.transaction: staging, lock, swap, crash recovery, and grouped single-file outputs."""

from __future__ import annotations

import json
import os

import pytest

from raybundle.errors import InputError
from raybundle.io import transaction
from raybundle.io.atomic import atomic_write
from raybundle.io.transaction import OutputFiles, OutputLockedError, RunTransaction, check_output_paths


def _tree(folder) -> dict[str, str]:
    """Relative path -> contents of every regular file, the transaction's own hidden files left out."""
    out = {}
    for root, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        for name in files:
            if not name.startswith("."):
                path = os.path.join(root, name)
                out[os.path.relpath(path, folder)] = open(path).read()
    return out


def _run(out, files: dict[str, str], keep=("workspace",)) -> None:
    with RunTransaction(out, keep=keep) as txn:
        for rel, text in files.items():
            with atomic_write(txn.path(*rel.split("/"))) as fh:
                fh.write(text)
        txn.commit()


RUN_A = {"sparse/0/cameras.txt": "a0", "sparse/1/cameras.txt": "a1", "sparse/2/cameras.txt": "a2",
         "report.json": "A", "reconstruction.png": "pngA"}  # fmt: skip
RUN_B = {"sparse/0/cameras.txt": "b0", "report.json": "B", "points.ply": "plyB"}


def test_commit_replaces_the_previous_run_and_keeps_other_files(tmp_path):
    out = tmp_path / "out"
    (out / "workspace").mkdir(parents=True)
    (out / "workspace" / "features.bin").write_text("cache")
    (out / "notes.txt").write_text("mine")  # written by no run: never touched
    _run(out, RUN_A)
    assert _tree(out) == {**RUN_A, "workspace/features.bin": "cache", "notes.txt": "mine"}
    _run(out, RUN_B)
    # Stale sparse/1, sparse/2 and reconstruction.png of run A are gone; the cache and the user's file stay.
    assert _tree(out) == {**RUN_B, "workspace/features.bin": "cache", "notes.txt": "mine"}
    assert sorted(n for n in os.listdir(out) if n.startswith(".")) == [".lock", ".outputs.json"]


def test_entries_written_in_place_after_the_commit_go_with_their_run(tmp_path):
    """sfm --dense writes OUT/dense and OUT/mesh.ply after its sparse outputs' swap and records them: a later run
    that keeps dense (another --dense run) leaves it, one without it removes both, and a user's folder of the
    same kind that no run recorded is left alone."""
    out = tmp_path / "out"
    with RunTransaction(out, keep=("workspace", "dense")) as txn:
        with atomic_write(txn.path("report.json")) as fh:
            fh.write("A")
        txn.commit()
        (out / "dense").mkdir()
        (out / "dense" / "fused.ply").write_text("cloudA")
        (out / "mesh.ply").write_text("meshA")
        txn.record("dense", "mesh.ply")
        with pytest.raises(ValueError, match="not top-level"):
            txn.record("dense/fused.ply")
    # --dense again, whose dense stage then fails (nothing recorded): the workspace stays for it, the mesh goes.
    _run(out, {"report.json": "B"}, keep=("workspace", "dense"))
    assert _tree(out) == {"report.json": "B", "dense/fused.ply": "cloudA"}
    _run(out, {"report.json": "C"})  # no --dense: the dense workspace is still listed, and goes
    assert _tree(out) == {"report.json": "C"}
    with RunTransaction(out, keep=("workspace", "dense")) as txn:
        with atomic_write(txn.path("report.json")) as fh:
            fh.write("D")
        txn.commit()
        (out / "mesh.ply").write_text("meshD")
        txn.record("mesh.ply")
    _run(out, {"report.json": "D"})
    assert _tree(out) == {"report.json": "D"}
    (out / "dense").mkdir()
    (out / "dense" / "mine.txt").write_text("user")
    _run(out, {"report.json": "E"})
    assert _tree(out) == {"report.json": "E", "dense/mine.txt": "user"}
    with RunTransaction(out) as txn, pytest.raises(RuntimeError, match="after commit"):
        txn.record("dense")


def test_leaving_without_commit_keeps_the_old_outputs(tmp_path):
    out = tmp_path / "out"
    _run(out, RUN_A)
    with pytest.raises(KeyboardInterrupt), RunTransaction(out) as txn:
        with atomic_write(txn.path("report.json")) as fh:
            fh.write("half")
        raise KeyboardInterrupt
    assert _tree(out) == RUN_A
    assert not any(n.startswith(".staging") for n in os.listdir(out))


def test_second_run_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "out"
    with RunTransaction(out):
        with pytest.raises(OutputLockedError, match=f"pid {os.getpid()}") as err, RunTransaction(out):
            pass
        assert err.value.pid == os.getpid() and isinstance(err.value, InputError)
    with RunTransaction(out):  # released on exit
        pass


def test_stale_lock_file_is_taken_over(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".lock").write_text("999999999\n")  # a pid no process has; nobody holds the flock
    with RunTransaction(out):
        assert (out / ".lock").read_text().split() == [str(os.getpid())]


def test_output_that_is_a_file_is_input_error(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="not a folder"), RunTransaction(tmp_path / "f"):
        pass


@pytest.mark.parametrize("crash_after", range(6))
def test_crash_during_the_swap_is_rolled_forward(tmp_path, monkeypatch, crash_after):
    """A process killed after ``crash_after`` renames of the swap: the next transaction finishes it first."""
    out = tmp_path / "out"
    _run(out, RUN_A)
    real_rename = os.rename
    calls = [0]

    def dying_rename(a, b):
        if calls[0] == crash_after:
            raise SystemExit("killed")
        calls[0] += 1
        real_rename(a, b)

    monkeypatch.setattr(transaction.os, "rename", dying_rename)
    with pytest.raises(SystemExit):
        _run(out, RUN_B)
    monkeypatch.setattr(transaction.os, "rename", real_rename)
    with RunTransaction(out):  # recovers under the lock
        pass
    assert _tree(out) == RUN_B
    assert not any(n.startswith((".staging", ".trash", ".commit")) for n in os.listdir(out))


def test_output_files_commit_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "sub" / "b.json"
    a.write_text("old a")
    with pytest.raises(RuntimeError), OutputFiles({"-o": a, "--report": b}) as out:
        with atomic_write(out.path("-o")) as fh:
            fh.write("new a")
        raise RuntimeError("solver died between the two writes")
    assert a.read_text() == "old a" and not b.exists()
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "sub"] and os.listdir(tmp_path / "sub") == []
    with OutputFiles({"-o": a, "--report": b, "--other": None}) as out:
        for flag in ("-o", "--report"):
            with atomic_write(out.path(flag)) as fh:
                fh.write(json.dumps(flag))
        assert out.commit() == [str(a), str(b)]
    assert a.read_text() == '"-o"' and b.read_text() == '"--report"'


def test_two_outputs_with_one_path_are_an_error(tmp_path):
    target = tmp_path / "x.json"
    os.symlink(target, tmp_path / "link.json")
    with pytest.raises(InputError, match="--report and -o name the same file"):
        check_output_paths({"-o": str(target), "--report": str(tmp_path / "link.json")})


def test_fifo_target_is_refused_and_symlink_is_followed(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="FIFO"):
        check_output_paths({"-o": fifo})
    with pytest.raises(InputError, match="FIFO"), atomic_write(fifo) as fh:
        fh.write("x")
    assert (tmp_path / "pipe").is_fifo()
    real = tmp_path / "real.txt"
    real.write_text("old")
    os.symlink(real, tmp_path / "link.txt")
    with atomic_write(tmp_path / "link.txt") as fh:
        fh.write("new")
    assert os.path.islink(tmp_path / "link.txt") and real.read_text() == "new"
    with pytest.raises(InputError, match="character device"):
        check_output_paths({"-o": "/dev/null"})
