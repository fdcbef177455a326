"""Compile raybundle's numba kernels ahead of their first use, in several processes at once.

numba compiles a kernel the first time it is called and keeps the machine code in its cache, ``__pycache__``
beside each source file, from which later processes load it in milliseconds. On a fresh install the first
``raybundle sfm`` therefore spent most of its time compiling, one kernel after another on one core. Compilation is
single-threaded, so ``compile_kernels`` shares the kernels out between ``jobs`` processes (the calling process
and ``jobs − 1`` children of ``python -m raybundle._warmup``) and compiles them side by side.

``GROUPS`` lists every kernel that Python code calls, with the exact argument types its callers pass (numba
compiles one machine code per argument types and keys its cache by them, so a kernel compiled for other types
would be compiled again when called); the kernels they call compile with them. A group is compiled by one
process. The small linear algebra that several groups call is the ``shared`` group, compiled first, so that the
other processes load it instead of compiling it again. Two processes must never compile one function for
*different* argument types at once: numba's cache index is not safe against that (both add an entry and one
overwrites the other's data file), so a callee called with several argument types (a contiguous and a strided
vector, say) stays inside one group. ``tests/test_warmup.py`` checks that the table matches what the
callers pass. (The module paths of ``raybundle.geometry._kernels`` change when that file is split.)

Only stale groups are compiled: a group whose every kernel has an entry in numba's cache index for these argument
types (and for this source file, machine and numba version) is skipped, at the cost of reading the index files.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numba

_LINALG = "raybundle.geometry._linalg_kernels"
_DLT = "raybundle.geometry._dlt_kernels"
_SAMPSON = "raybundle.geometry._sampson_kernels"
_SEVEN = "raybundle.geometry._sevenpoint_kernels"
_FIVE = "raybundle.geometry._fivepoint_kernels"
_POSE = "raybundle.geometry._pose_kernels"
_ESS = "raybundle.geometry._essential_kernels"
_HOM = "raybundle.geometry._homography_kernels"
_TRI = "raybundle.geometry._triangulation_kernels"
_CAM = "raybundle.camera._kernels"
_RES = "raybundle.optim._kernels"
_LIN = "raybundle.optim.linear._kernels"
_CHOL = "raybundle.optim.linear.cholesky._kernels"
_PM = "raybundle.dense._patch_match_kernels"
_BATCH = "raybundle.robust._batch_kernels"
_MATCH = "raybundle.features._match_kernels"
_FUSE = "raybundle.dense._fusion_kernels"

# Argument types, in numba's notation: f8[:, ::1] is a C-contiguous 2-D float64 array, b1 a boolean.
_RESIDUALS = ("(f8[:, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], i8[::1], i8[::1], i8[::1], f8[:, ::1], f8[::1], "
              "i8, f8, f8[:, ::1])")
_JACOBIANS = ("(f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], i8[::1], i8[::1], i8[::1], "
              "f8[:, ::1], f8[::1], i8, f8, f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1])")
_DIAGONALS = ("(f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], i8, i8[::1], "
              "i8[::1], b1[::1])")
_REDUCE = ("(f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], i8[::1], i8[::1], b1[::1], f8[:, ::1], f8[:, :, ::1], "
           "f8[:, ::1], f8[:, ::1], " + ", ".join(["i8[::1]"] * 12)
           + ", i4[::1], i4[::1], i1[::1], i8[::1], i4[::1], i1[::1], f8[::1], f8[::1], f8[::1])")
_BACK = ("(f8[::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], i8[:, ::1], i8[::1], i8[::1], b1[::1], i8[::1], "
         "i8[::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], i8[::1])")


def _threaded(flavour: str) -> tuple:
    """The prange kernels of one bundle-adjustment iteration, in one flavour of ``raybundle._jit``."""
    return (
        (_RES, f"residuals.{flavour}", _RESIDUALS),
        (_RES, f"jacobians.{flavour}", _JACOBIANS),
        (_LIN, f"diagonals_and_gradients.{flavour}", _DIAGONALS),
        (_LIN, f"eliminate_and_reduce.{flavour}", _REDUCE),
        (_LIN, f"back_substitute.{flavour}", _BACK),
    )


@dataclass(frozen=True)
class Group:
    """Kernels (module, attribute, argument types) that one process compiles; the CPU seconds they took in a
    fresh process with only ``shared`` in the cache (2-core machine under load; for sharing the groups out); and
    whether they call the ``shared`` kernels, which are compiled first so that every process loads them instead
    of compiling them again."""

    seconds: float
    kernels: tuple
    after_shared: bool = True


GROUPS: dict[str, Group] = {
    # Small dense linear algebra that the minimal solvers, the pose solvers and the refinements all call.
    "shared": Group(8.0, (
        (_LINALG, "solve_in_place", "(f8[:, ::1], f8[:, ::1])"),
        (_LINALG, "polynomial_real_roots", "(f8[::1], f8[::1])"),
        (_LINALG, "jacobi_svd", "(f8[:, ::1],)"),
        (_SAMPSON, "sampson_signed", "(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[::1])"),
        # Block RANSAC, which every robust estimator calls.
        (_BATCH, "smallest_keys", "(f8[:, ::1], i8, i8[:, ::1])"),
        (_BATCH, "rows_with_repeats", "(i8[:, ::1],)"),
        (_BATCH, "stack_solutions", "(f8[:, :, :, ::1], i8[::1])"),
        (_BATCH, "lowest_msac_cost", "(f8[:, ::1], f8)"),
    ), after_shared=False),
    # Descriptor matching (the distance blocks' statistics and the exact search of the rows they leave open).
    "match": Group(4.0, (
        (_MATCH, "scan_block", "(f4[:, ::1], f4[::1], f4[::1], f4[:, ::1], i8[:, ::1], f4[::1], f4[::1], b1)"),
        (_MATCH, "rerank", "(f4[:, ::1], f4[:, ::1], f8[::1], f8[::1], i8[:, :], f4[:], f8, b1, f8, i8[::1], "
                           "i8[::1], f8[::1], f8[::1], i1[::1])"),
        (_MATCH, "pairs_within", "(f4[:, ::1], f4[::1], f4[::1], f4[::1], i8)"),
        (_MATCH, "pair_d2", "(f4[:, ::1], f4[:, ::1], f8[::1], f8[::1], i8[::1], i8[::1], f8[::1])"),
        (_MATCH, "nearest_two", "(i8[::1], i8[::1], f8[::1], i8[::1], f8[::1], f8[::1], b1[::1])"),
    ), after_shared=False),
    # Two-view verification.
    "fundamental": Group(10.0, (
        (_SEVEN, "fundamental_7point_batch",
         "(f8[:, ::1], f8[:, ::1], i8[:, ::1], f8, f8, f8, f8[:, :, :, ::1], i8[::1])"),
        (_SAMPSON, "sampson_sq_batch", "(f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8, f8[:, ::1])"),
        (_DLT, "eight_point", "(f8[:, ::1], f8[:, ::1], f8, f8, f8, f8[:, ::1])"),
    )),
    "essential": Group(17.0, (
        (_FIVE, "essential_5point_samples", "(f8[:, ::1], f8[:, ::1], i8[:, ::1], f8, f8, i8[:, ::1], i8[:, ::1], "
                                         "i8[::1], f8[:, :, :, ::1], i8[::1])"),
        (_FIVE, "essential_5point", "(f8[:, ::1], f8[:, ::1], f8, i8[:, ::1], i8[:, ::1], i8[::1], f8[:, :, ::1], "
                                 "b1)"),
    )),
    "homography": Group(6.0, (
        (_HOM, "homography_4point_batch", "(f8[:, ::1], f8[:, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8, "
                                          "f8[:, :, ::1], b1[::1])"),
        (_HOM, "transfer_errors_batch", "(f8[:, :, ::1], f8[:, ::1], f8[:, ::1], b1, f8[:, ::1])"),
        (_HOM, "transfer_errors", "(f8[:, ::1], f8[:, ::1], f8[:, ::1], b1, f8[::1])"),
        (_DLT, "homography_dlt", "(f8[:, ::1], f8[:, ::1], f8, f8, f8[:, ::1])"),
    )),
    # Non-linear refinement of two-view and absolute poses.
    "refine": Group(11.0, (
        (_ESS, "refine_essential", "(f8[:, ::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], i8, f8, f8[:, ::1])"),
        (_POSE, "refine_pose_lm", "(f8[::1], f8[::1], b1, f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], "
                                  "f8[::1])"),
        (_TRI, "refine_points_lm", "(f8[:, :, ::1], f8[:, ::1], i8[::1], i8[::1], f8[:, ::1], f8[:, ::1], i8, f8, f8, "
                                   "f8, f8, f8, f8, f8, f8[::1], f8[::1], b1[::1])"),
        (_TRI, "widest_ray_angles", "(f8[:, ::1], i8[::1], f8[::1])"),
    )),
    # Absolute pose (registration of new images).
    "p3p": Group(21.0, (
        (_POSE, "p3p_fourth_batch", "(f8[:, ::1], f8[:, ::1], f8[:, ::1], b1[::1], i8[:, ::1], f8[::1], "
                                    "f8[:, :, ::1], f8[:, ::1], b1[::1])"),
        (_POSE, "pose_squared_errors_batch", "(f8[::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], "
                                             "f8[:, ::1])"),
        (_POSE, "pose_squared_errors", "(f8[::1], f8[:, ::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1])"),
    )),
    # Bundle adjustment on one thread (the mapper's adjustments), with the dense solver, and projection.
    "bundle": Group(19.0, (
        (_LIN, "observation_pairs", "(i8[:, ::1], i8[::1], i8[::1], b1[::1], i8)"),
        *_threaded("serial"),
        (_LIN, "scatter_dense_upper", "(i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], f8[::1], f8[:, ::1])"),
        (_CAM, "project_points", "(f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1])"),
        (_CAM, "project_batch", "(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1])"),
    ), after_shared=False),
    # Bundle adjustment on several threads (``raybundle ba``, large global adjustments).
    "bundle-parallel": Group(33.3, _threaded("parallel"), after_shared=False),
    # The sparse solver (reduced camera systems of more than 1000 unknowns).
    "cholesky": Group(19.1, (
        (_CHOL, "minimum_degree", "(i8[::1], i8[::1], i8[::1])"),
        (_CHOL, "elimination_tree", "(i8[::1], i8[::1], i8[::1])"),
        (_CHOL, "postorder", "(i8[::1],)"),
        (_CHOL, "column_structure", "(i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], f8)"),
        (_CHOL, "workspace_size", "(i8[::1], i8[::1], i8[::1], i8[::1])"),
        (_CHOL, "amalgamate", "(i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], f8[::1])"),
        (_CHOL, "supernode_layout", "(i8[::1], i8[::1], i8[::1], i8[::1], i8[::1])"),
        (_CHOL, "assembly_map", "(" + ", ".join(["i8[::1]"] * 10) + ")"),
        (_CHOL, "scatter", "(f8[::1], i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], b1[::1], f8[::1])"),
        (_CHOL, "factorize", "(f8[::1], i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], f8[::1])"),
        (_CHOL, "solve", "(f8[::1], i8[::1], i8[::1], i8[::1], i8[::1], f8[::1])"),
    ), after_shared=False),
    # Dense multi-view stereo on several threads (``raybundle mvs``, ``sfm --dense``): the PatchMatch sweeps, the
    # consistency filter and the fusion of one reference image.
    "dense": Group(25.0, (
        (_PM, "patch_match_sweeps.parallel",
         "(f4[:, ::1], b1[:, ::1], f4[:, :, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], "
         "f8[:, :, ::1], f8[:, ::1], f8[:, :, ::1], f4[:, :, ::1], b1, f4[:, ::1], f4[:, :, ::1], f4[:, ::1], "
         "i8[:, ::1], i8[:, ::1], f8[::1], i8[::1])"),
        (_PM, "consistent_sources.parallel",
         "(f4[:, ::1], b1[:, ::1], f4[:, :, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], "
         "f8[:, :, ::1], f8[:, ::1], f8[:, :, ::1], f4[:, :, ::1], b1, f4[:, ::1], f4[:, :, ::1], i8[:, ::1], "
         "f8[:, ::1], f8[::1], i4[:, ::1])"),
        (_FUSE, "fuse_reference",
         "(i8, f4[:, :, ::1], f4[:, :, :, ::1], u1[:, :, :, ::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, :, ::1], "
         "f8[:, ::1], i8[:, ::1], b1[:, :, ::1], f8[::1], i8, f8[:, ::1], f8[:, ::1], f8[:, ::1], b1[:, ::1])"),
    ), after_shared=False),
}

# What each command needs on its usual inputs: the sample reconstruction (two-view verification, registration,
# one-thread adjustments with the dense solver) and a BAL problem adjusted on every core.
SETS: dict[str, tuple[str, ...]] = {
    "all": tuple(GROUPS),
    "sfm": ("shared", "match", "fundamental", "essential", "homography", "refine", "p3p", "bundle"),
    "ba": ("bundle", "bundle-parallel", "cholesky"),
    "mvs": ("dense",),
}


def _resolve(module: str, attribute: str):
    obj = importlib.import_module(module)
    for part in attribute.split("."):
        obj = getattr(obj, part)
    return obj


def _argument_types(signature: str) -> tuple:
    """The tuple of numba types that a call with such arguments compiles for (and that keys numba's cache)."""
    from numba.core import sigutils

    args, _ = sigutils.normalize_signature(signature)
    return tuple(args)


def kernels(group: str) -> list[tuple[object, tuple]]:
    """(dispatcher, argument types) of each kernel in ``group``."""
    return [(_resolve(m, a), _argument_types(s)) for m, a, s in GROUPS[group].kernels]


def is_cached(dispatcher, types: tuple) -> bool:
    """Whether numba's cache holds ``dispatcher`` compiled for ``types`` (already in memory counts too).

    Reads the cache index the way numba does before loading (same key: argument types, machine, bytecode; the
    index is void when its source file changed). Any surprise in numba's internals answers False.
    """
    if types in dispatcher.overloads:
        return True
    try:
        cache = dispatcher._cache
        key = cache._index_key(types, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # private numba API: when it changes, compile rather than guess
        return False


def stale_groups(groups: Iterable[str]) -> list[str]:
    """The groups with a kernel that numba's cache does not hold."""
    return [g for g in groups if not all(is_cached(d, t) for d, t in kernels(g))]


def compile_groups(groups: Iterable[str], done: Callable[[str, float], None] | None = None) -> dict[str, float]:
    """Compile (or load) every kernel of ``groups`` in this process; CPU seconds per group."""
    seconds = {}
    for g in groups:
        start = _cpu_seconds()
        for dispatcher, types in kernels(g):
            dispatcher.compile(types)
        seconds[g] = _cpu_seconds() - start
        if done is not None:
            done(g, seconds[g])
    return seconds


def share(groups: list[str], jobs: int) -> list[list[str]]:
    """Deal ``groups`` to at most ``jobs`` processes so that the last one finishes early (greedy, longest first).

    ``shared`` goes first to the first process. The others start with the groups that do not need it and take the
    rest once it is in the cache, so a group that needs it cannot start anywhere before it is done.
    """
    rest = sorted((g for g in groups if g != "shared"), key=lambda g: -GROUPS[g].seconds)
    shares: list[list[str]] = [[] for _ in range(max(1, min(jobs, len(rest))))]
    if "shared" in groups:
        shares[0].append("shared")
    ready = GROUPS["shared"].seconds if "shared" in groups else 0.0

    def order(s: list[str]) -> list[str]:
        return s if s is shares[0] else sorted(s, key=lambda g: GROUPS[g].after_shared)

    def finish(s: list[str]) -> float:
        t = 0.0
        for g in order(s):
            if GROUPS[g].after_shared and g != "shared":
                t = max(t, ready)
            t += GROUPS[g].seconds
        return t

    for g in rest:
        k = min(range(len(shares)), key=lambda k: (finish([*shares[k], g]), k))
        shares[k].append(g)
    return [order(s) for s in shares if s]


def bundle_adjustment_kernels(parallel: bool) -> list[tuple[object, tuple]]:
    """(dispatcher, argument types) of what a bundle adjustment with the dense solver calls, in the parallel or
    the serial flavour."""
    flavour = "parallel" if parallel else "serial"
    names = {a for _, a, _ in _threaded(flavour)} | {"observation_pairs", "scatter_dense_upper"}
    return [pair for g in ("bundle", "bundle-parallel")
            for (_, a, _), pair in zip(GROUPS[g].kernels, kernels(g), strict=True) if a in names]


def set_kernels(name: str) -> list[tuple[object, tuple]]:
    """(dispatcher, argument types) of every kernel of the ``SETS`` entry ``name``, in table order."""
    return [pair for group in SETS[name] for pair in kernels(group)]


def load_in_background(pairs: list[tuple[object, tuple]], parallel: bool = False) -> threading.Thread:
    """Load the kernels of ``pairs`` that numba's cache holds, in a daemon thread; join it before they run.

    A fresh process pays ~0.2 s for numba's first cache load (it builds its typing and target registries) and
    ~10 ms per further kernel; loaded while the caller reads its input, that cost overlaps the reading where the
    reading leaves the interpreter lock free (decompression, file reads) and the loading does (LLVM's linking).
    With ``parallel`` the thread also starts numba's thread pool. Kernels that are not cached are left to compile
    when they are first called.
    """

    def run() -> None:
        if numba.config.DISABLE_JIT:  # plain Python functions: nothing to load
            return
        if parallel:
            numba.get_num_threads()  # starts the threading layer
        for dispatcher, types in pairs:
            if is_cached(dispatcher, types):
                dispatcher.compile(types)

    thread = threading.Thread(target=run, name="raybundle-kernel-loading", daemon=True)
    thread.start()
    return thread


@dataclass
class WarmupReport:
    """What ``compile_kernels`` did: the groups compiled, CPU seconds per group, wall seconds, and failures."""

    compiled: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    wall_seconds: float = 0.0
    errors: list[str] = field(default_factory=list)


def compile_kernels(which: Iterable[str] = ("all",), jobs: int | None = None, force: bool = False,
                    say: Callable[[str], None] | None = None) -> WarmupReport:
    """Compile the stale kernel groups of ``which`` (names in ``SETS`` or ``GROUPS``) in up to ``jobs``
    processes (default: the CPU count): this process takes the first share, children the rest.

    ``force`` compiles even the groups the cache holds (it then loads them). Failures are reported, not raised:
    a kernel that did not compile here compiles on its first call.
    """
    start = time.perf_counter()
    say = say or (lambda line: None)
    wanted = list(dict.fromkeys(g for name in which for g in SETS.get(name, (name,))))
    unknown = [g for g in wanted if g not in GROUPS]
    if unknown:
        raise ValueError(f"unknown kernel group(s) {', '.join(unknown)}; choose from "
                         f"{', '.join([*SETS, *GROUPS])}")
    report = WarmupReport()
    if numba.config.DISABLE_JIT:  # plain Python: nothing to compile
        return report
    todo = wanted if force else stale_groups(wanted)
    if not todo:
        report.wall_seconds = time.perf_counter() - start
        return report
    shares = share(todo, jobs or os.cpu_count() or 1)
    say(f"compiling numba kernels ({', '.join(todo)}) in {len(shares)} process(es); later runs load them from "
        f"the cache")
    children = [_start_worker(s) for s in shares[1:]]
    if "shared" not in shares[0]:
        _release(children)

    def done(group: str, seconds: float) -> None:
        report.compiled.append(group)
        report.seconds[group] = seconds
        say(f"  compiled {group} in {seconds:.1f} s (CPU)")

    def done_here(group: str, seconds: float) -> None:
        done(group, seconds)
        if group == "shared":
            _release(children)

    try:
        compile_groups(shares[0], done_here)
    except Exception as exc:  # a kernel that fails here fails again, with context, when called
        report.errors.append(f"{', '.join(shares[0])}: {exc}")
    except BaseException:  # interrupted: take the children down too
        for proc, _ in children:
            proc.kill()
        raise
    _release(children)
    for proc, groups in children:
        try:
            out, err = proc.communicate()
        except BaseException:
            for p, _ in children:
                p.kill()
            raise
        for line in out.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[0] == "compiled":
                done(parts[1], float(parts[2]))
        if proc.returncode != 0:
            tail = " / ".join(err.strip().splitlines()[-3:])
            report.errors.append(f"{', '.join(groups)}: worker exited with status {proc.returncode}: {tail}")
    for line in report.errors:
        say(f"  warning: {line}")
    report.wall_seconds = time.perf_counter() - start
    return report


def _start_worker(groups: list[str]) -> tuple[subprocess.Popen, list[str]]:
    """A child ``python -m raybundle._warmup --worker`` compiling ``groups``, with this process's raybundle.

    It compiles the groups that do not call the ``shared`` kernels at once, the others once ``_release`` tells it
    that ``shared`` is in the cache (a line on its standard input, or its end).
    """
    env = dict(os.environ)
    package_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([package_root, *filter(None, [env.get("PYTHONPATH")])])
    cmd = [sys.executable, "-m", "raybundle._warmup", "--worker", ",".join(groups)]
    proc = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return proc, groups


def _release(children: list[tuple[subprocess.Popen, list[str]]]) -> None:
    """Let the children go on to the groups that need ``shared`` (once; closing stdin is the signal)."""
    for proc, _ in children:
        if proc.stdin is not None:
            with contextlib.suppress(OSError):
                proc.stdin.close()
            proc.stdin = None  # so that communicate() does not flush it


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m raybundle._warmup", description=__doc__.splitlines()[0])
    parser.add_argument("--worker", required=True, help="comma-separated groups to compile in this process")
    args = parser.parse_args(argv)
    waiting = [True]

    def done(group: str, seconds: float) -> None:
        print(f"compiled {group} {seconds:.3f}", flush=True)

    for group in args.worker.split(","):
        if GROUPS[group].after_shared and waiting[0]:
            sys.stdin.read()  # until the parent closes it: ``shared`` is in the cache
            waiting[0] = False
        compile_groups([group], done)
    return 0


if __name__ == "__main__":
    sys.exit(main())
