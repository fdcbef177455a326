"""Keep numba's on-disk cache true to the sources: drop the cached kernels whose callees have changed.

numba keys a cached kernel by the content of its own source file only. A kernel compiles the kernels it calls
from other modules into its own machine code, so after an edit (or a ``git pull`` into an editable install)
that changes ``_linalg_kernels.py`` alone, every solver that calls it would go on running the old code from the
cache, silently. ``refresh`` runs when ``raybundle`` is imported: it compares each kernel module (the
``*_kernels.py`` files and ``_jit.py``) with the fingerprints stored by the last run, and deletes the cache files
of the changed modules and of every kernel module that imports one of them, directly or not, so that they compile
afresh on their next call. An unchanged tree costs a walk of the package and a stat per module (~1.5 ms).

Fingerprints are (size, mtime_ns, SHA-1 of the content); a file whose size and time are unchanged is not read.
Without a stored fingerprint (a first run, or a cache from before this check) every cached kernel is dropped,
since nothing says it is current. Housekeeping never fails an import: an unwritable cache is left alone.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable
from pathlib import Path

__all__ = ["cache_folders", "kernel_sources", "refresh"]

_PACKAGE = Path(__file__).resolve().parent
_STAMP_NAME = "raybundle-kernel-sources.json"
# The raybundle modules a kernel module imports (``from raybundle.x.y import ...``, ``import raybundle.x``).
_IMPORT = re.compile(r"^\s*(?:from|import)\s+raybundle\.([\w.]+)", re.MULTILINE)


def kernel_sources(root: Path = _PACKAGE) -> list[Path]:
    """The modules that hold numba kernels, sorted: every ``*_kernels.py`` under root, and ``_jit.py``."""
    found = [root / "_jit.py"] if (root / "_jit.py").exists() else []
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d != "__pycache__"]  # (full of cache files: half the walk's time)
        found += [Path(folder) / f for f in files if f.endswith("_kernels.py")]
    return sorted(found)


def _user_cache_root() -> Path:
    """The user's cache folder (XDG_CACHE_HOME, else ~/.cache), where numba and this module go when the package's
    own ``__pycache__`` cannot be written."""
    return Path(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"))


def cache_folders(source: Path) -> list[Path]:
    """Where numba may keep the cache of the kernels in ``source``: NUMBA_CACHE_DIR's folder for it, the
    ``__pycache__`` beside it, and the user-wide folder (numba's locators, in its order of preference)."""
    folder = source.resolve().parent
    # numba's name for a source folder inside a cache root (its get_suitable_cache_subpath).
    sub = f"{folder.name}_{hashlib.sha1(str(folder).encode()).hexdigest()}"
    out = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        out.append(Path(os.environ["NUMBA_CACHE_DIR"]) / sub)
    out.append(folder / "__pycache__")
    out.append(_user_cache_root() / "numba" / sub)
    return out


def _fingerprint(path: Path, known: list | None) -> list:
    st = path.stat()
    if known is not None and known[0] == st.st_size and known[1] == st.st_mtime_ns:
        return known
    return [st.st_size, st.st_mtime_ns, hashlib.sha1(path.read_bytes()).hexdigest()]


def _dependents(changed: set[str], sources: dict[str, Path], root: Path) -> set[str]:
    """The modules of ``sources`` (relative paths) that import a changed one, directly or through others."""
    def module_path(name: str) -> str:
        return str(Path(*name.split(".")).with_suffix(".py"))

    imports = {rel: {module_path(m) for m in _IMPORT.findall(path.read_text(encoding="utf-8", errors="replace"))}
               for rel, path in sources.items()}
    out = set(changed)
    grew = True
    while grew:
        grew = False
        for rel, deps in imports.items():
            if rel not in out and deps & out:
                out.add(rel)
                grew = True
    return out


def _delete_caches(paths: Iterable[Path], folders_of=cache_folders) -> None:
    for path in paths:
        for folder in folders_of(path):
            if not folder.is_dir():
                continue
            for f in [*folder.glob(f"{path.stem}.*.nbi"), *folder.glob(f"{path.stem}.*.nbc")]:
                try:
                    f.unlink()
                except OSError:  # gone already (another process), or not ours to delete
                    pass


def _stamp_path(root: Path) -> Path | None:
    """Where the fingerprints live: beside the package's own caches, else (a read-only install) in the user's
    cache folder; None when neither can be written."""
    key = hashlib.sha1(str(root.resolve()).encode()).hexdigest()
    for path in (root / "__pycache__" / _STAMP_NAME, _user_cache_root() / "raybundle" / f"kernel-sources-{key}.json"):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path.parent, os.W_OK):
            return path
    return None


def _read_stamp(stamp: Path) -> dict | None:
    try:
        stored = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return None
    ok = isinstance(stored, dict) and all(isinstance(v, list) and len(v) == 3 for v in stored.values())
    return stored if ok else None


def refresh(root: Path = _PACKAGE, stamp: Path | None = None, folders_of=cache_folders) -> list[str]:
    """Drop the numba caches that the kernel sources under ``root`` have made stale; returns the modules
    (paths relative to root) whose caches were dropped. ``stamp``: the fingerprint file (default: see
    ``_stamp_path``; nothing is done when none can be written); ``folders_of(source)``: where its caches may
    be (default ``cache_folders``)."""
    stamp = stamp or _stamp_path(root)
    if stamp is None:
        return []
    stored = _read_stamp(stamp)
    sources = {str(p.relative_to(root)): p for p in kernel_sources(root)}
    now = {rel: _fingerprint(p, (stored or {}).get(rel)) for rel, p in sources.items()}
    if stored is not None and now == stored:
        return []
    if stored is None:
        stale = set(sources)
    else:
        changed = {rel for rel in sources if rel not in stored or stored[rel][2] != now[rel][2]}
        changed |= {rel for rel in stored if rel not in sources}
        stale = _dependents(changed, sources, root) & set(sources) if changed else set()
    try:
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(now, indent=0, sort_keys=True))
        os.replace(tmp, stamp)  # whole or not at all, also with several processes starting at once
    except OSError:
        return []  # fingerprints that cannot be kept would drop the caches on every run
    _delete_caches((sources[rel] for rel in sorted(stale)), folders_of)
    return sorted(stale)
