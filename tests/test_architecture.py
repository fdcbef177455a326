"""The package structure: every module imports, and the packages form layers without import cycles.

The import graph is read from the source with ``ast`` (every ``import`` / ``from ... import`` anywhere in a module,
the lazy ones inside functions included) and reduced to top-level units: the subpackages of ``raybundle``
(``scene``, ``geometry``, ...) and its top-level modules (``errors``, ``_validation``, ...). ``raybundle/__init__``
itself is the public façade: it loads names lazily and nothing inside the package may import from it.
"""

from __future__ import annotations

import ast
import importlib
import itertools
from pathlib import Path

import pytest

import raybundle

SRC = Path(raybundle.__file__).resolve().parent

# Each unit may import only units of lower layers (and itself). Read top to bottom: what a newcomer meets first sits
# at the bottom of the stack.
LAYERS = [
    # checks, errors, threads, version, lazy namespaces, resource use; the kernel table (_warmup: it names the
    # kernels of every layer and imports them by string, so that any layer may preload them) and the cache check
    {"errors", "_validation", "_threads", "_version", "_lazy", "_resources", "_warmup", "_kernel_cache"},
    {"_jit"},  # the serial and parallel flavours of a kernel: a call asks _threads for numba's thread count
    {"camera", "robust"},  # camera models and the Camera; RANSAC and robust losses
    {"geometry"},  # rotations, Rigid3 / Sim3 and the minimal / robust estimators
    {"scene"},  # the plain data: Keypoints, Tracks, Observations, BundleProblem, Reconstruction
    {"optim", "io", "registration", "factorization", "progress", "cluster"},  # cluster: the Dask engine
    {"features", "calibration", "synthetic"},
    {"sfm"},
    {"dense", "mesh", "nerf"},  # the stages that stand on a sparse model: MVS, surfaces, radiance fields
    {"report"},  # reads what every stage wrote (report.run) and draws it
    {"viewer"},  # the live viewer: reads a run folder through report.run
    {"cli"},
]
LAYER_OF = {unit: k for k, layer in enumerate(LAYERS) for unit in layer}
# What the scene layer may use besides itself.
SCENE_MAY_IMPORT = {"camera", "geometry", "errors", "_validation"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[str, int]]:
    """(absolute module name, line) of every import in the source of ``module``, relative imports resolved."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            # ``from raybundle.x import y`` may name a submodule y: count it as raybundle.x.y.
            found += [(name, node.lineno)] + [(f"{name}.{alias.name}", node.lineno) for alias in node.names]
    return found


def _unit(module: str) -> str | None:
    """The top-level unit of a raybundle module name ('' for the package itself), None outside raybundle."""
    parts = module.split(".")
    if parts[0] != "raybundle":
        return None
    if len(parts) == 1:
        return ""
    top = parts[1]
    return top if (SRC / top).is_dir() or (SRC / f"{top}.py").is_file() else ""


MODULES = sorted(SRC.rglob("*.py"))


def _graph() -> dict[tuple[str, str], list[str]]:
    """{(unit, imported unit): ['module:line', ...]} over the whole source tree."""
    edges: dict[tuple[str, str], list[str]] = {}
    for path in MODULES:
        name = _module_name(path)
        src = _unit(name)
        for module, line in _imported_modules(path.read_text(encoding="utf-8"), name, path.name == "__init__.py"):
            dst = _unit(module)
            if dst is not None and dst != src:
                where = edges.setdefault((src, dst), [])
                if (loc := f"{path.relative_to(SRC.parent)}:{line}") not in where:
                    where.append(loc)
    return edges


GRAPH = _graph()
UNITS = sorted({u for edge in GRAPH for u in edge} | {_unit(_module_name(p)) for p in MODULES})


@pytest.mark.parametrize("module", [_module_name(p) for p in MODULES if p.stem != "__main__"])
def test_every_module_imports(module):
    importlib.import_module(module)


def test_every_unit_has_a_layer():
    assert set(UNITS) - {""} <= set(LAYER_OF), f"add {sorted(set(UNITS) - {''} - set(LAYER_OF))} to LAYERS"


def test_nothing_imports_the_top_level_facade():
    users = {src: where for (src, dst), where in GRAPH.items() if dst == ""}
    assert not users, f"import from the defining subpackage, not from raybundle itself: {users}"


def _cycle(edges: set[tuple[str, str]]) -> list[str] | None:
    """One cycle of the directed graph as [a, b, ..., a], or None."""
    succ: dict[str, list[str]] = {}
    for a, b in edges:
        succ.setdefault(a, []).append(b)
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(succ.get(node, [])):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(succ):
        if start not in state and (found := visit(start)):
            return found
    return None


def test_no_import_cycle_between_packages():
    cycle = _cycle(set(GRAPH))
    if cycle:
        detail = "; ".join(f"{a} -> {b} at {', '.join(GRAPH[a, b][:3])}" for a, b in itertools.pairwise(cycle))
        pytest.fail(f"import cycle {' -> '.join(cycle)}: {detail}")


def test_units_import_only_lower_layers():
    upward = {f"{a} -> {b}": where[:3] for (a, b), where in GRAPH.items()
              if a and b and LAYER_OF.get(a, -1) <= LAYER_OF.get(b, -1)}
    assert not upward, f"imports that do not go down the layers {LAYERS}: {upward}"


def test_scene_imports_nothing_above_geometry_and_camera():
    used = {b: where for (a, b), where in GRAPH.items() if a == "scene"}
    assert set(used) <= SCENE_MAY_IMPORT, {b: w for b, w in used.items() if b not in SCENE_MAY_IMPORT}


def test_the_checks_see_lazy_and_relative_imports():
    """An import inside a function counts, a relative one is resolved, and a cycle through them is found."""
    source = "def f():\n    from raybundle.sfm.pipeline import reconstruct_images\n\nfrom ..scene import tracks\n"
    found = _imported_modules(source, "raybundle.io.lazy")
    assert ("raybundle.sfm.pipeline", 2) in found and ("raybundle.scene.tracks", 4) in found
    assert {_unit(m) for m, _ in found} == {"sfm", "scene"}
    assert _cycle({("io", "sfm"), ("sfm", "io")}) == ["io", "sfm", "io"]
    assert _cycle({("a", "b"), ("b", "c")}) is None
