"""raybundle._kernel_cache: numba's cached kernels are dropped when a module they import has changed."""

from __future__ import annotations

import os
import re
from pathlib import Path

from raybundle import _kernel_cache

PACKAGE = Path(_kernel_cache.__file__).resolve().parent


def _tree(root: Path) -> None:
    (root / "sub").mkdir(parents=True)
    (root / "_jit.py").write_text("def threaded_kernel(f):\n    return f\n")
    (root / "b_kernels.py").write_text("def f():\n    return 1\n")
    (root / "a_kernels.py").write_text("from raybundle.b_kernels import f\n\ndef g():\n    return f()\n")
    (root / "sub" / "c_kernels.py").write_text("from raybundle._jit import threaded_kernel\n")
    (root / "plain.py").write_text("import raybundle.b_kernels\n")  # not a kernel module: not tracked


def _folders(source: Path) -> list[Path]:
    return [source.parent / "__pycache__"]


def _cache(root: Path) -> None:
    """Two cache files (index and data) per kernel module, named as numba names them."""
    for src in (root / "a_kernels.py", root / "b_kernels.py", root / "sub" / "c_kernels.py"):
        folder = src.parent / "__pycache__"
        folder.mkdir(exist_ok=True)
        for ext in ("nbi", "nbc"):
            (folder / f"{src.stem}.k-3.py311.{ext}").write_text("x")


def _cached(root: Path) -> set[str]:
    return {f.name.split(".")[0] for f in root.rglob("*.nb[ic]")}


def test_changed_module_drops_its_own_and_its_importers_caches(tmp_path):
    root, stamp = tmp_path / "pkg", tmp_path / "stamp.json"
    _tree(root)
    _cache(root)
    # No fingerprints yet: nothing says the caches are current, so all go.
    assert _kernel_cache.refresh(root, stamp, _folders) == ["_jit.py", "a_kernels.py", "b_kernels.py",
                                                            "sub/c_kernels.py"]
    assert _cached(root) == set() and stamp.exists()
    _cache(root)
    assert _kernel_cache.refresh(root, stamp, _folders) == []  # unchanged: kept
    assert _cached(root) == {"a_kernels", "b_kernels", "c_kernels"}
    st = (root / "b_kernels.py").stat()
    os.utime(root / "b_kernels.py", ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
    assert _kernel_cache.refresh(root, stamp, _folders) == []  # a new time, the same content: kept
    (root / "b_kernels.py").write_text("def f():\n    return 2\n")
    # a imports b: both recompile; c does not depend on b.
    assert _kernel_cache.refresh(root, stamp, _folders) == ["a_kernels.py", "b_kernels.py"]
    assert _cached(root) == {"c_kernels"}
    (root / "_jit.py").write_text("def threaded_kernel(f):\n    return f  # changed\n")
    assert _kernel_cache.refresh(root, stamp, _folders) == ["_jit.py", "sub/c_kernels.py"]
    assert _cached(root) == set()


def test_a_corrupt_stamp_drops_everything_and_an_unwritable_one_nothing(tmp_path):
    root, stamp = tmp_path / "pkg", tmp_path / "stamp.json"
    _tree(root)
    _cache(root)
    stamp.write_text('{"a_kernels.py": 3}')
    assert len(_kernel_cache.refresh(root, stamp, _folders)) == 4 and _cached(root) == set()
    _cache(root)
    unwritable = tmp_path / "no-such-folder" / "stamp.json"  # its folder is missing: the write fails
    assert _kernel_cache.refresh(root, unwritable, _folders) == []
    assert _cached(root) == {"a_kernels", "b_kernels", "c_kernels"}  # without fingerprints, nothing is dropped


def test_every_module_with_kernels_is_tracked():
    """The check covers a module only by its name (``*_kernels.py``): a kernel defined anywhere else would escape
    it."""
    tracked = set(_kernel_cache.kernel_sources(PACKAGE))
    jit = re.compile(r"@(?:nb\.|numba\.)?n?jit\b|@threaded_kernel|nb\.njit\(|numba\.njit\(")
    with_kernels = {p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts
                    and jit.search(p.read_text(encoding="utf-8"))}
    assert with_kernels <= tracked, sorted(str(p.relative_to(PACKAGE)) for p in with_kernels - tracked)
    assert len(tracked) >= 20


def test_cache_folders_follow_numbas_locators(monkeypatch, tmp_path):
    from numba.core.caching import UserProvidedCacheLocator

    source = PACKAGE / "geometry" / "_linalg_kernels.py"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    folders = _kernel_cache.cache_folders(source)
    assert folders[0] == tmp_path / UserProvidedCacheLocator.get_suitable_cache_subpath(str(source))
    assert folders[1] == source.parent / "__pycache__"
