"""Package namespaces whose names load on first use (PEP 562 module ``__getattr__``).

A package ``__init__`` that imports all of its modules makes every user pay for all of them: ``raybundle ba``
needs one BAL reader and the bundle adjuster, yet ``import raybundle.io.bal`` ran the whole of ``raybundle.io``
(COLMAP, PLY, images, ...) and ``raybundle.geometry.rotation`` the whole of ``raybundle.geometry`` (every minimal
solver and its numba kernels' dispatchers). With ``lazy_namespace`` the package only records where each public
name lives; the defining module is imported when the name is first looked up, by attribute or ``from`` import.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_namespace"]


def lazy_namespace(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], object], Callable[[], list]]:
    """The ``__getattr__`` and ``__dir__`` of package ``package`` (its ``__name__``), where ``exports`` maps each
    public name to the module that defines it. A submodule's name also resolves (``package.submodule``)."""

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            try:  # a submodule not imported yet
                return importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as exc:
                if exc.name != f"{package}.{name}":
                    raise
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # later look-ups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
