"""Helpers shared by the benchmark scripts.

Atomic writes, where the datasets are, a description of the machine, JSON output without machine paths, the CPU
time of other processes during a measurement, and the number and markdown formatting of the reports.

This module imports only the standard library (raybundle's atomic writer is imported when a file is written):
bundle_adjustment.py's parent process must stay small until its children have run, since on Linux a child's
``ru_maxrss`` starts at the high-water mark of the process it was forked from.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# A user's Python writes bytecode (``__pycache__/*.pyc``) on the first run and loads it afterwards. Some sandboxes
# and CI images set PYTHONDONTWRITEBYTECODE, which makes every fresh process compile raybundle's sources again
# (~0.25 s of start-up that no user pays, while pycolmap, compiled C++, is untouched): the child processes that
# the benchmarks time run without it.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
DATASETS_VAR = "RAYBUNDLE_DATASETS"
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
               "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")


# ---------------------------------------------------------------------------
# Files and folders
# ---------------------------------------------------------------------------


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    from raybundle.io.atomic import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def _atomic_write_text(path: Path, text: str) -> None:
    _atomic_write_bytes(path, text.encode("utf-8"))


def save_figure(fig, path: Path) -> None:
    """Write a matplotlib figure as PNG, atomically."""
    from raybundle.io.atomic import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png")


def datasets_dir(*parts: str) -> Path:
    """The benchmark data folder ``$RAYBUNDLE_DATASETS/<parts>``; exits with a message when it is not there."""
    root = os.environ.get(DATASETS_VAR)
    if not root:
        raise SystemExit(f"{DATASETS_VAR} is not set: point it at the folder that holds the benchmark datasets "
                         "(bal/, cmu_hotel_tracked_points/, opencv_samples_chessboard_stereo/, ...)")
    path = Path(root).joinpath(*parts)
    if not path.exists():
        raise SystemExit(f"{path} not found (from {DATASETS_VAR}={root})")
    return path


def thread_env(threads: int) -> dict[str, str]:
    """The environment variables that size the BLAS, OpenMP and numba thread pools, all set to ``threads``."""
    return dict.fromkeys(THREAD_VARS, str(threads))


# ---------------------------------------------------------------------------
# The machine
# ---------------------------------------------------------------------------


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 1024**2
    return None


def _git(*args: str) -> str | None:
    git = shutil.which("git")
    if git is None:
        return None
    proc = subprocess.run([git, "-C", str(REPO), *args], capture_output=True, text=True, check=False)
    return proc.stdout.strip() if proc.returncode == 0 else None


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def base_environment(packages: list[str], extra_versions: dict | None = None) -> dict:
    """What every benchmark report states about the run: date, machine, Python, package versions and git state."""
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "date": _dt.datetime.now(_dt.UTC).astimezone().isoformat(timespec="seconds"),
        "cpu": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "memory_gib": _memory_gib(),
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "versions": {**{p: _version(p) for p in packages}, **(extra_versions or {})},
        "git_commit": _git("rev-parse", "--short", "HEAD"),
        "git_dirty": bool(dirty) if dirty is not None else None,
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }


# ---------------------------------------------------------------------------
# CPU time of other processes
# ---------------------------------------------------------------------------


def cpu_busy_seconds() -> float | None:
    """CPU seconds spent by the whole machine (all cores, all processes) since boot, from /proc/stat."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")
    return None


def own_cpu_seconds() -> float:
    """CPU seconds of this process."""
    t = os.times()
    return t.user + t.system


def children_cpu_seconds() -> float:
    """CPU seconds of this process's finished children."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


class OtherLoad:
    """The share of all cores that other processes used during a measurement.

    Start it right before the measured work; ``fraction(wall)`` right after it (``wall`` = the work's wall time)
    returns the machine's busy CPU time minus ``own()``'s (this process, or its children), divided by wall time ×
    cores: 0 on an idle machine, a sign of disturbed timings when large; None where /proc/stat is missing.
    """

    def __init__(self, own=own_cpu_seconds) -> None:
        self._own = own
        self._busy0, self._own0 = cpu_busy_seconds(), own()

    def fraction(self, wall: float) -> float | None:
        busy1, own1 = cpu_busy_seconds(), self._own()
        if self._busy0 is None or busy1 is None or not wall > 0:
            return None
        return max(0.0, (busy1 - self._busy0) - (own1 - self._own0)) / (wall * (os.cpu_count() or 1))


# ---------------------------------------------------------------------------
# JSON without machine paths
# ---------------------------------------------------------------------------


def _path_roots() -> list[tuple[str, str]]:
    """(folder, placeholder) pairs for the folders of this machine that reports may mention, longest first."""
    roots = []
    data = os.environ.get(DATASETS_VAR)
    if data:
        roots += [(data, f"${DATASETS_VAR}"), (str(Path(data).resolve()), f"${DATASETS_VAR}")]
    roots += [(str(REPO), "<repo>"), (sys.prefix, "<sys.prefix>"), (tempfile.gettempdir(), "<tmp>"),
              (str(Path.home()), "~")]
    roots = [(r.rstrip("/"), p) for r, p in roots if len(r.rstrip("/")) > 1]
    return sorted(dict(roots).items(), key=lambda rp: -len(rp[0]))


def portable(obj, _roots=None):
    """Copy of a report with this machine's folders in its strings replaced by placeholders.

    ``$RAYBUNDLE_DATASETS`` for the data folder, ``<repo>`` for the checkout, ``<sys.prefix>`` for the Python
    environment, ``<tmp>`` for the temporary folder and ``~`` for the home folder, so that a committed report names
    no path of the machine it ran on.
    """
    roots = _path_roots() if _roots is None else _roots
    if isinstance(obj, str):
        for root, placeholder in roots:
            obj = obj.replace(root, placeholder)
        return obj
    if isinstance(obj, dict):
        return {portable(k, roots): portable(v, roots) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [portable(v, roots) for v in obj]
    return obj


def clean_json(obj):
    """JSON-safe copy: numpy scalars and arrays to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    np = sys.modules.get("numpy")  # only a process that imported numpy holds numpy objects
    if np is not None and isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    if np is not None and isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


_NUMBER_LIST = re.compile(r"\[\s*\n\s*((?:[-+0-9.eEnul]+,\s*\n\s*)*[-+0-9.eEnul]+)\s*\n\s*\]")


def dump_json(report: dict) -> str:
    """The report as indented JSON with lists of numbers on one line."""
    text = json.dumps(clean_json(report), indent=1)
    return _NUMBER_LIST.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text) + "\n"


def write_report(out_dir: Path, name: str, report: dict, render, dump=dump_json) -> tuple[dict, str]:
    """Write ``<name>.json`` (``dump(report)``) and ``<name>.md`` (``render(report)``) into ``out_dir``, machine
    paths stripped (``portable``); returns the stripped report and the markdown. The JSON is written first, so
    that a fault in ``render`` never loses a run (``--render-only`` renders it again once fixed)."""
    report = portable(report)
    _atomic_write_text(out_dir / f"{name}.json", dump(report))
    md = render(report)
    _atomic_write_text(out_dir / f"{name}.md", md)
    return report, md


def render_only(out_dir: Path, name: str, render) -> int:
    """``--render-only``: rewrite ``<name>.md`` in ``out_dir`` from the ``<name>.json`` there."""
    report = portable(json.loads((out_dir / f"{name}.json").read_text()))
    _atomic_write_text(out_dir / f"{name}.md", render(report))
    print(f"wrote {out_dir / f'{name}.md'} from {out_dir / f'{name}.json'}")
    return 0


# ---------------------------------------------------------------------------
# Numbers and markdown
# ---------------------------------------------------------------------------


def fmt(x, spec: str = ".3f", none: str = "—") -> str:
    """``format(x, spec)``; ``none`` for None, NaN and ±inf."""
    return none if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _pct(x) -> str:
    return "—" if x is None else f"{100 * x:.0f}%"


def _ratio(a, b):
    return a / b if a is not None and b not in (None, 0) else None


def ratio_text(x, fine_below: float = 0.0) -> str:
    """A ratio as ``1.23×``; three decimals below ``fine_below``; — for None."""
    if x is None:
        return "—"
    return f"{x:.3f}×" if x < fine_below else f"{x:.2f}×"


def md_cell(text, limit: int) -> str:
    """Text for one markdown table cell or list item: one line, at most ``limit`` characters, ``|`` escaped."""
    text = " ".join(str(text).split())
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return text.replace("|", "\\|")


def load_text(env: dict) -> str:
    """The load average at the start of the run, as ``1.42, 1.34, 1.02``."""
    return ", ".join(f"{x:.2f}" for x in env["load_average"] or [])


def machine_line(env: dict) -> str:
    return (f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores, {fmt(env['memory_gib'], '.0f')} GiB "
            f"RAM, {env['os']}; load average at start {load_text(env)}")


class Targets(list):
    """The performance targets of a report: dicts with the target, its status and the numbers behind it."""

    def add(self, target: str, met: bool | None, detail: str) -> None:
        """Status "met", "not met", or "not evaluated" where ``met`` is None."""
        self.append({"target": target, "status": {True: "met", False: "not met", None: "not evaluated"}[met],
                     "detail": detail})


def targets_table(targets: list[dict], limit: int) -> list[str]:
    """The "## Targets" section: one row a target, the numbers cut at ``limit`` characters."""
    lines = ["## Targets", "", "| target | status | numbers |", "|---|---|---|"]
    for t in targets:
        status = {"met": "**met**", "not met": "**not met**"}.get(t["status"], t["status"])
        lines.append(f"| {t['target']} | {status} | {md_cell(t['detail'], limit)} |")
    return lines


def notes_list(notes: list[str], limit: int) -> list[str]:
    """The "## Notes" section: one item a note, or "None."."""
    return ["## Notes", "", *([f"- {md_cell(n, limit)}" for n in notes] or ["- None."])]
