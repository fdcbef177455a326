"""Peak memory of raybundle on small inputs that describe much: issue 16's "memory under 2 GB for any single input
of under 10 MB", each case a fresh ``raybundle`` process as a user starts it.

Cases, each written by this script (seeded) before it is measured:
- a bz2 bomb: a few kB that inflate to 256 MiB of BAL-looking text (``raybundle ba``);
- a 12000 × 12000 PNG (a few hundred kB) beside the Unity Hall images (``raybundle sfm``);
- a bz2 BAL file just under 10 MB holding 77 MB of one-character tokens (``0 b x y`` lines with conflicting
  repeats), for the reader (``raybundle ba``, which refuses it);
- a valid bz2 BAL problem just under 10 MB: one camera and 2.25M points seen once each, with two-digit pixel values
  (``raybundle ba --max-iterations 3``): the work such a file describes, solved.

Peak memory is ``ru_maxrss`` of the raybundle process, read by a small stdlib-only parent started for each case
(Linux carries a parent's high-water mark into its child, so the parent must stay small). Wall time and the exit
code are beside it.

    python benchmarks/memory.py [--render-only]
"""

from __future__ import annotations

import argparse
import bz2
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common

NAME = "memory"
RESULTS = _common.REPO / "benchmarks" / "results"
UNITY = _common.REPO / "data" / "unityhall"
LIMIT_MB = 2000.0  # the 2 GB, in decimal megabytes
INPUT_MB = 10.0

# Run by a fresh interpreter: runs the command and prints its exit code, wall time, peak RSS (KiB) and what it
# said: its output lines with an error, a skip or a warning (not the progress bars), or else its last line.
_WRAPPER = (
    "import json, resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "p = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)\n"
    "lines = [s for s in p.stdout.splitlines() if s.strip()]\n"
    "told = [s for s in lines if any(w in s.lower() for w in ('error', 'skip', 'warning'))]\n"
    "print(json.dumps({'rc': p.returncode, 'seconds': time.perf_counter() - t,\n"
    "                  'maxrss_kib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,\n"
    "                  'said': (told or lines[-1:])[:5]}))\n"
)


def _bomb(path: Path) -> None:
    header = b"1 1 1\n"
    path.write_bytes(bz2.compress(header + b"0 " * (128 << 20), 9))


def _big_png(folder: Path) -> None:
    import cv2
    import numpy as np

    folder.mkdir()
    for image in sorted(UNITY.glob("*.png")):
        shutil.copy(image, folder / image.name)
    assert cv2.imwrite(str(folder / "huge.png"), np.zeros((12000, 12000), np.uint8))


def _tiny_tokens(path: Path, lines: int) -> None:
    import numpy as np

    rng = np.random.default_rng(0)
    body = np.full((lines, 8), ord(" "), np.uint8)
    body[:, 0] = ord("0")
    body[:, 2] = rng.integers(0, 2, lines) + ord("0")
    body[:, 4] = rng.integers(0, 10, lines) + ord("0")
    body[:, 6] = rng.integers(0, 10, lines) + ord("0")
    body[:, 7] = ord("\n")
    text = f"1 2 {lines}\n".encode() + body.tobytes() + b"500 0 0 0 0 0 0 0 0\n0 0 1\n0 0 1\n"
    path.write_bytes(bz2.compress(text, 9))


def _valid_problem(path: Path, points: int) -> None:
    import numpy as np

    rng = np.random.default_rng(1)
    xy = rng.integers(0, 100, (points, 2))
    obs = "".join(f"0 {k} {x} {y}\n" for k, (x, y) in enumerate(xy.tolist()))
    text = f"1 {points} {points}\n{obs}500 0 0 0 0 0 0 0 0\n" + "0 0 1\n" * points
    path.write_bytes(bz2.compress(text.encode(), 9))


def _measure(cmd: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(_common.REPO / "src"), os.environ.get("PYTHONPATH", "")])}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # a user's interpreter writes its bytecode cache
    out = subprocess.run([sys.executable, "-c", _WRAPPER, *cmd], capture_output=True, text=True, env=env,
                         check=True)
    row = json.loads(out.stdout)
    row["peak_mb"] = row.pop("maxrss_kib") * 1024 / 1e6
    return row


def measure() -> dict:
    work = Path(tempfile.mkdtemp(prefix="rb_memory_bench_"))
    py = [sys.executable, "-m", "raybundle.cli"]
    rows = []
    try:
        cases = []
        _bomb(work / "bomb.bal.bz2")
        cases.append(("bz2 bomb: 256 MiB of text", work / "bomb.bal.bz2",
                      [*py, "ba", str(work / "bomb.bal.bz2"), "-o", str(work / "bomb_out.txt")], True))
        _big_png(work / "images")
        cases.append(("12000 × 12000 PNG beside the Unity Hall images", work / "images" / "huge.png",
                      [*py, "sfm", str(work / "images"), "-o", str(work / "sfm"), "--no-plot", "--no-report"],
                      True))
        _tiny_tokens(work / "tiny.bal.bz2", 9_600_000)
        cases.append(("BAL of 38M one-character tokens", work / "tiny.bal.bz2",
                      [*py, "ba", str(work / "tiny.bal.bz2"), "-o", str(work / "tiny_out.txt")], True))
        _valid_problem(work / "valid.bal.bz2", 2_250_000)
        cases.append(("BAL problem of 1 camera and 2.25M points seen once", work / "valid.bal.bz2",
                      [*py, "ba", str(work / "valid.bal.bz2"), "--max-iterations", "3", "--quiet"], False))
        for label, path, cmd, hostile in cases:
            load = os.getloadavg()[0]
            row = {"case": label, "input_mb": path.stat().st_size / 1e6, "hostile": hostile, "load": load,
                   **_measure(cmd)}
            rows.append(row)
            print(f"{label}: {row['input_mb']:.2f} MB in, exit {row['rc']}, {row['peak_mb']:.0f} MB peak, "
                  f"{row['seconds']:.1f} s", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"environment": _common.base_environment(["numpy", "opencv-python-headless"]), "rows": rows}


def render(report: dict) -> str:
    env = report["environment"]
    lines = ["# Peak memory on small inputs", "", _common.machine_line(env),
             f"- **Commit**: {env['git_commit']}{' (dirty)' if env['git_dirty'] else ''}; {env['date']}", "",
             "Each case is one fresh raybundle process; peak = its `ru_maxrss`, in decimal MB.", "",
             "| case | input (MB) | exit | peak memory (MB) | seconds | load | what it said |",
             "|---|---|---|---|---|---|---|"]
    for r in report["rows"]:
        said = _common.md_cell(r["said"][0] if r["said"] else "", 160)
        lines.append(f"| {r['case']} | {r['input_mb']:.2f} | {r['rc']} | {r['peak_mb']:.0f} | {r['seconds']:.1f} | "
                     f"{r['load']:.1f} | {said} |")
    targets = _common.Targets()
    for r in report["rows"]:
        if r["input_mb"] < INPUT_MB:
            kind = "hostile" if r["hostile"] else "valid"
            targets.add(f"{kind}: {r['case']}: peak < {LIMIT_MB / 1000:g} GB", r["peak_mb"] < LIMIT_MB,
                        f"{r['peak_mb']:.0f} MB from {r['input_mb']:.2f} MB of input, exit {r['rc']}")
    lines += ["", *_common.targets_table(targets, 300), ""]
    lines += _common.notes_list([
        "A valid problem's memory grows with its observations (about 660 bytes each at the peak of the solve). "
        "A 10 MB file at the 12× decompression ceiling could describe about 5.7M observations, about 4 GB of "
        "work; `raybundle ba` refuses a problem before solving when its estimate exceeds the free memory.",
        "The bomb and the token file end in exit 2; sfm skips the 12000 × 12000 image by name (sized from its "
        "header) and reconstructs the others.",
    ], 400)
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--render-only", action="store_true", help="rewrite the .md from the .json")
    args = parser.parse_args()
    if args.render_only:
        return _common.render_only(RESULTS, NAME, render)
    start = time.perf_counter()
    report = measure()
    report["seconds"] = time.perf_counter() - start
    _, md = _common.write_report(RESULTS, NAME, report, render)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
