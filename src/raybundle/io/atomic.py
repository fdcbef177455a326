"""Atomic file writes: write a temporary file beside the target, fsync it, then ``os.replace`` it.

Readers never see a half-written file, and a failed write leaves any existing target as it was. A target that is a
symlink is resolved and its target written; one that is a folder, a FIFO or a device is refused (``InputError``), so
that ``-o /dev/null`` or ``-o some_pipe`` never replaces the node with a regular file.
"""

from __future__ import annotations

import bz2
import contextlib
import io
import os
import stat
from collections.abc import Iterator
from typing import IO

from raybundle.errors import InputError

_MODES = {"w": "t", "wt": "t", "wb": "b"}


_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def check_write_target(path: str | os.PathLike, create_folder: bool = True) -> str:
    """The file an atomic write of ``path`` replaces: symlinks resolved. Creates its folder (if ``create_folder``).

    Raises InputError (naming ``path``) when the target exists and is not a regular file (a folder, FIFO, device or
    socket), or its folder cannot be created or written.
    """
    given = os.fspath(path)
    real = os.path.realpath(given)
    try:
        mode = os.stat(real).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise InputError(given, f"cannot inspect it ({exc.strerror or exc})") from None
    if mode is not None and not stat.S_ISREG(mode):
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        raise InputError(given, f"is {kind}; an output must be a regular file or a new name")
    folder = os.path.dirname(real)
    if not create_folder:
        return real
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise InputError(given, f"cannot create its folder ({exc.strerror or exc})") from None
    if not os.access(folder, os.W_OK):
        raise InputError(given, "its folder is not writable")
    return real


def _open_temp(target: str) -> tuple[str, int]:
    """Create a fresh temporary file in the target's folder; return its name and descriptor.

    ``os.open`` with mode 0o666 lets the umask set the permissions, as ``open(target, "w")`` would.
    """
    folder, name = os.path.split(target)
    for _ in range(100):
        tmp = os.path.join(folder, f".{name}.{os.urandom(6).hex()}.tmp")
        try:
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        except FileExistsError:
            continue
    raise FileExistsError(f"could not create a temporary file beside {target}")


def _fsync_folder(folder: str) -> None:
    """Make the rename durable where the platform allows opening a folder (POSIX)."""
    try:
        fd = os.open(folder or ".", os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", encoding: str = "utf-8") -> Iterator[IO]:
    """Open ``path`` for writing so that it appears complete or not at all.

    mode: "w"/"wt" (text, ``encoding``) or "wb" (binary). A path ending in ``.bz2`` is bz2-compressed.
    Yields the file object. On success the data are flushed and fsynced and the temporary file replaces
    the target; if the block raises, the temporary file is removed and the exception propagates.
    An existing target's permission bits are kept. InputError when the target is not a regular file (see
    ``check_write_target``).
    """
    if mode not in _MODES:
        raise ValueError(f"atomic_write mode must be one of {sorted(_MODES)}, got {mode!r}")
    target = check_write_target(path, create_folder=False)
    compress = target.endswith(".bz2")
    tmp, fd = _open_temp(target)
    raw = None
    try:
        raw = os.fdopen(fd, "wb")
        text = _MODES[mode] == "t"
        if compress:
            # bz2 wrappers given a file object leave it open when they close.
            stream: IO = bz2.open(raw, "wt" if text else "wb", encoding=encoding if text else None)
        elif text:
            stream = io.TextIOWrapper(raw, encoding=encoding)
        else:
            stream = raw
        try:
            yield stream
        finally:
            if isinstance(stream, io.TextIOWrapper) and not compress:
                stream.flush()
                stream.detach()  # keep raw open
            elif stream is not raw:
                stream.close()  # finishes the bz2 stream
        raw.flush()
        os.fsync(raw.fileno())
        raw.close()
        with contextlib.suppress(FileNotFoundError):
            os.chmod(tmp, os.stat(target).st_mode & 0o7777)
        os.replace(tmp, target)
        _fsync_folder(os.path.dirname(target))
    except BaseException:
        if raw is not None:
            raw.close()
        else:
            os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise
