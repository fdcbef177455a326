"""raybundle._warmup: the kernel table matches what the callers pass, the sharing, and the CLI.

The table test runs the sample reconstruction and adjustments in a child process, then compares the argument
types each kernel was compiled (or loaded) for with the table: a kernel called with types the table lacks would
be compiled on its first call even after ``raybundle warmup``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

from raybundle import _warmup
from raybundle.cli import main

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data"


def test_every_kernel_resolves_to_a_dispatcher_with_parsable_types():
    for name in _warmup.GROUPS:
        for dispatcher, types in _warmup.kernels(name):
            assert isinstance(dispatcher, CPUDispatcher), name
            assert isinstance(types, tuple) and types, name
    for name, groups in _warmup.SETS.items():
        assert set(groups) <= set(_warmup.GROUPS), name


def test_set_kernels_are_the_kernels_of_its_groups_in_order():
    got = _warmup.set_kernels("sfm")
    # The table's own entries, (module, function name): a flavour "k.serial" compiles a function named k_serial.
    want = [(m, a.replace(".", "_")) for g in _warmup.SETS["sfm"] for m, a, _ in _warmup.GROUPS[g].kernels]
    assert [(d.py_func.__module__, d.py_func.__name__) for d, _ in got] == want
    assert all(isinstance(t, tuple) and t for _, t in got)
    with pytest.raises(KeyError):
        _warmup.set_kernels("no-such-set")


def test_background_loading_leaves_the_kernels_in_memory():
    """What the pipeline starts before its features: afterwards every cached kernel has its machine code."""
    pairs = _warmup.set_kernels("sfm")
    cached = [_warmup.is_cached(d, t) for d, t in pairs]
    _warmup.load_in_background(pairs).join()
    for (d, t), was_cached in zip(pairs, cached, strict=True):
        assert (t in d.overloads) or not was_cached, d.py_func.__name__


def test_share_starts_with_shared_and_uses_every_group_once():
    groups = list(_warmup.SETS["all"])
    for jobs in (1, 2, 3, 8):
        shares = _warmup.share(groups, jobs)
        assert len(shares) <= jobs
        assert shares[0][0] == "shared"
        assert sorted(g for s in shares for g in s) == sorted(groups)
        for s in shares[1:]:  # the groups that need ``shared`` come last in a child
            flags = [_warmup.GROUPS[g].after_shared for g in s]
            assert flags == sorted(flags)


def test_unknown_group_is_an_error():
    with pytest.raises(ValueError, match="unknown kernel group"):
        _warmup.compile_kernels(["no-such-group"])


_CHILD = r"""
import json, sys, threading
from numba.core.dispatcher import Dispatcher
# Record the kernels that Python code calls: the outermost compile (or cache load) of each thread.
called, depth, original = {}, threading.local(), Dispatcher.compile
def compile(disp, sig):
    outermost = not getattr(depth, "n", 0)
    depth.n = getattr(depth, "n", 0) + 1
    try:
        return original(disp, sig)
    finally:
        depth.n -= 1
        if outermost and disp.py_func.__module__.startswith("raybundle."):
            called[id(disp)] = f"{disp.py_func.__module__}.{disp.py_func.__qualname__}"
Dispatcher.compile = compile
from raybundle.cli import main
out = sys.argv[1]
assert main(["sfm", sys.argv[2] + "/unityhall", "-o", out + "/sfm", "--calibration",
             sys.argv[2] + "/unityhall/calibration.txt", "--quiet", "--no-plot", "--no-report"]) == 0
assert main(["mvs", out + "/sfm/sparse/0", "--images", sys.argv[2] + "/unityhall", "-o", out + "/dense",
             "--max-image-size", "96", "--threads", "2", "--quiet", "--no-pictures"]) == 0
for extra in (["--threads", "1"], ["--threads", "2"], ["--threads", "2", "--linear-solver", "sparse_schur"]):
    assert main(["ba", sys.argv[2] + "/ladybug-49.txt.bz2", "--quiet", "--max-iterations", "2", *extra]) == 0
from raybundle import _warmup
used = {}
for name in _warmup.GROUPS:
    for (module, attribute, _), (dispatcher, _) in zip(_warmup.GROUPS[name].kernels, _warmup.kernels(name)):
        used[f"{module}:{attribute}"] = [str(s) for s in dispatcher.signatures]
tabled = {id(d) for name in _warmup.GROUPS for d, _ in _warmup.kernels(name)}
print(json.dumps({"used": used, "untabled": sorted(n for k, n in called.items() if k not in tabled)}))
"""


@pytest.mark.skipif(not (DATA / "unityhall").is_dir(), reason="the sample images are not in data/")
def test_table_holds_the_types_the_callers_pass(tmp_path):
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path), str(DATA)], capture_output=True, text=True,
                          env=env, timeout=1800, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    used = report["used"]
    # A kernel that Python calls but the table lacks compiles during the first run, even after ``raybundle warmup``.
    assert report["untabled"] == []
    table = {f"{m}:{a}": str(_warmup._argument_types(s)) for g in _warmup.GROUPS.values() for m, a, s in g.kernels}
    for kernel, signatures in used.items():
        for sig in signatures:
            assert sig == table[kernel], f"{kernel} was called with {sig}, the table has {table[kernel]}"
    # These runs call every kernel of the table from Python, but for the callees in ``shared``.
    callees = {f"{m}:{a}" for m, a, _ in _warmup.GROUPS["shared"].kernels}
    assert [k for k, v in used.items() if not v and k not in callees] == []


def test_cli_reports_a_warm_cache(capsys):
    # The suite has compiled (or loaded) every kernel by now, or compiles what is missing.
    assert main(["warmup", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["errors"] == []
    assert main(["warmup", "--quiet"]) == 0
    assert main(["warmup", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["compiled"] == []
