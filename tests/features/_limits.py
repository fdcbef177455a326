"""Functions that the spawned pool workers of test_parallel.py run (importable by name, unlike a test module's
nested functions)."""

from __future__ import annotations


def data_limit() -> int:
    import resource

    return resource.getrlimit(resource.RLIMIT_DATA)[0]
