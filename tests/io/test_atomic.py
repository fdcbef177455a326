"""Tests for raybundle.io.atomic.atomic_write."""

from __future__ import annotations

import bz2
import os
import stat

import pytest

from raybundle.io.atomic import atomic_write


def _leftovers(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_text_write_creates_file(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_write(target) as f:
        f.write("héllo\n")
    assert target.read_text(encoding="utf-8") == "héllo\n"
    assert _leftovers(tmp_path) == []


def test_binary_write(tmp_path):
    target = tmp_path / "out.bin"
    with atomic_write(str(target), "wb") as f:
        f.write(b"\x00\x01\xff")
    assert target.read_bytes() == b"\x00\x01\xff"


@pytest.mark.parametrize("mode", ["w", "wt", "wb"])
def test_bz2_suffix_compresses(tmp_path, mode):
    target = tmp_path / "out.txt.bz2"
    data = "line 1\nline 2\n" * 100
    with atomic_write(target, mode) as f:
        f.write(data.encode() if mode == "wb" else data)
    raw = target.read_bytes()
    assert raw.startswith(b"BZh")
    assert bz2.decompress(raw).decode() == data
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("name", ["out.txt", "out.txt.bz2"])
def test_failure_keeps_old_target_and_removes_temp(tmp_path, name):
    target = tmp_path / name
    target.write_bytes(b"old contents")
    with pytest.raises(RuntimeError, match="disk on fire"), atomic_write(target) as f:
        f.write("new contents, half written")
        raise RuntimeError("disk on fire")
    assert target.read_bytes() == b"old contents"
    assert _leftovers(tmp_path) == []


def test_failure_without_old_target_leaves_nothing(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(KeyError), atomic_write(target) as f:
        f.write("partial")
        raise KeyError("x")
    assert list(tmp_path.iterdir()) == []


def test_replaces_existing_target_and_keeps_its_permissions(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    os.chmod(target, 0o640)
    with atomic_write(target) as f:
        f.write("new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o640


def test_new_file_permissions_follow_umask(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_write(target) as f:
        f.write("x")
    old = os.umask(0)
    os.umask(old)
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o666 & ~old


def test_rejects_bad_mode(tmp_path):
    with pytest.raises(ValueError, match="mode must be one of"), atomic_write(tmp_path / "x", "a"):
        pass
    assert list(tmp_path.iterdir()) == []
