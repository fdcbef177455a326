"""Helpers of the reliability tests: run the CLI in-process, snapshot an output folder, build tiny hostile inputs.

Every hostile input is made here from the small real files of tests/data (a BAL problem, the hotel tracks) or is
a few bytes long, so that the battery costs seconds, not minutes.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np

from raybundle.cli import main

DATA = Path(__file__).resolve().parents[1] / "data"
DUBROVNIK = DATA / "bal" / "dubrovnik-3-7-pre.txt"  # 3 cameras, 7 points, 19 observations


def run_cli(*argv) -> tuple[int, str, str]:
    """``raybundle ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> sha1 of every file under ``folder`` (the transactions' own hidden files included), or {}."""
    out = {}
    if not folder.exists():
        return out
    for root, _, files in os.walk(folder):
        for name in files:
            path = Path(root) / name
            if name == ".lock":  # holds the last holder's pid: rewritten by every run, by design
                continue
            out[str(path.relative_to(folder))] = hashlib.sha1(path.read_bytes()).hexdigest()
    return out


def leftovers(folder: Path) -> list[str]:
    """Partial files a failed run could leave: temporaries, staged files, staging and trash folders, journals."""
    marks = (".tmp", ".staged", ".staging-", ".trash-", ".commit.json")
    found = []
    for root, dirs, files in os.walk(folder):
        for name in [*dirs, *files]:
            if any(m in name for m in marks):
                found.append(os.path.join(root, name))
    return found


def png_header_only(path: Path, width: int, height: int) -> Path:
    """A PNG whose header declares width × height grey pixels, with one tiny IDAT: what a decoder would have to
    allocate before noticing the data are short (a "pixel bomb" of a few hundred bytes)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")
    )
    return path


def noise_images(folder: Path, count: int, size: tuple[int, int], seed: int = 0) -> Path:
    """``count`` PNG images of random grey noise, ``size`` = (width, height)."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for k in range(count):
        cv2.imwrite(str(folder / f"{k}.png"), rng.integers(0, 256, (size[1], size[0]), dtype=np.uint8))
    return folder
