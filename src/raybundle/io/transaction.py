"""Run transactions: a command's outputs appear all at once, or not at all.

Every command that writes into an output folder does it through one :class:`RunTransaction`::

    with RunTransaction(out_dir) as txn:          # locks OUT/.lock, creates OUT/.staging-PID-XXXX/
        write_model(rec, txn.path("sparse", "0"))  # paths inside the staging folder
        write_json(txn.path("report.json"), report)
        txn.commit()                               # swap into place; without it the old outputs stay

* **Lock.** ``fcntl.flock`` on ``OUT/.lock``, which holds the holder's pid. A second run into the same folder gets
  :class:`OutputLockedError` (an ``InputError``: the command line exits 2) naming that pid. The kernel drops the
  lock of a process that dies, so a stale lock file is simply taken over.
* **Swap.** ``commit`` writes a journal (``OUT/.commit.json``, atomically) naming the top-level entries to put in
  place and those of the previous run to remove, then renames: old entries into a trash folder, staged entries
  into ``OUT``. SIGINT and SIGTERM wait until the renames are done (``deferred_signals``). A crash (SIGKILL,
  power) between the journal and its removal is rolled forward by the next transaction on the folder, before it
  does anything else; a crash before the journal leaves the old outputs and a staging folder, which the next
  transaction discards.
* **What the previous run left.** ``OUT/.outputs.json`` lists the top-level entries the last run wrote; those this
  run does not write are removed (old ``sparse/``, old pictures). Entries no run wrote (a user's own files) and the
  ``keep`` entries (the feature cache ``workspace``, which must survive an interrupted run) are never touched.
  Entries a run writes in place after its commit (``sfm --dense``'s workspace and mesh) are listed by
  :meth:`RunTransaction.record`, so that a later run without them removes them rather than leave them beside a
  model they were not made from.

For commands whose outputs are single files named by flags (``ba -o X --report Y``) :class:`OutputFiles` stages
each file beside its target and renames them together, with the same signal deferral (not journaled: a crash in
the microseconds between two renames can leave one new and one old file).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import stat
import threading
from collections.abc import Iterable, Iterator, Mapping

from raybundle.errors import InputError
from raybundle.io.atomic import _fsync_folder, atomic_write, check_write_target

__all__ = ["OutputFiles", "OutputLockedError", "RunTransaction", "check_output_paths", "deferred_signals"]

LOCK_NAME = ".lock"
JOURNAL_NAME = ".commit.json"
MANIFEST_NAME = ".outputs.json"
_STAGING_PREFIX = ".staging-"
_TRASH_PREFIX = ".trash-"


class OutputLockedError(InputError):
    """Another process holds the output folder's lock. ``pid``: its process id as written in the lock file (None
    when unreadable)."""

    def __init__(
        self, path: str | os.PathLike, what: str | None = None, line: int | None = None, pid: int | None = None
    ) -> None:
        self.pid = pid
        who = f"pid {pid}" if pid is not None else "a process whose pid is not recorded"
        super().__init__(
            path,
            what or f"in use by another raybundle run ({who}); wait for it to finish or choose another output folder",
            line,
        )

    def __reduce__(self):
        return (type(self), (self.path, self.what, self.line, self.pid))


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for the duration of the block (main thread only): their handlers are replaced
    by ones that note the signal, and the original handlers run, Ctrl-C raising KeyboardInterrupt, as soon as the
    block ends. (Masking the signals would not do: another thread, numba's or BLAS's, would take them.) Outside
    the main thread the block runs unprotected."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []

    def hold(signum, frame) -> None:
        received.append(signum)

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in dict.fromkeys(received):
            handler = previous[s]
            if callable(handler):
                handler(s, None)  # default_int_handler raises KeyboardInterrupt
            elif handler in (signal.SIG_DFL, None):
                os.kill(os.getpid(), s)  # the default action (termination), now that the block is done


def check_output_paths(paths: Mapping[str, str | os.PathLike | None]) -> dict[str, str]:
    """Check the output files named by flags before any work: each must be writable (see
    ``raybundle.io.atomic.check_write_target``) and no two may be the same file (after resolving symlinks).

    paths: flag -> path (None entries are ignored). Returns flag -> resolved path. Raises InputError naming the
    path (and both flags for a clash).
    """
    seen: dict[str, str] = {}
    resolved = {}
    for flag, path in paths.items():
        if path is None:
            continue
        real = check_write_target(path)
        if real in seen:
            raise InputError(path, f"{flag} and {seen[real]} name the same file; give each output its own path")
        seen[real] = flag
        resolved[flag] = real
    return resolved


def _read_json(path: str):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _remove(path: str) -> None:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)


class RunTransaction:
    """The outputs of one run into the folder ``out_dir``, written into a staging folder and swapped in by
    :meth:`commit`. Use as a context manager; leaving it without ``commit`` (an error, a method failure, Ctrl-C)
    discards the staging folder and leaves the previous outputs as they were.

    out_dir: the output folder (created if needed; InputError when it is a file or cannot be created).
    keep: top-level names the swap never touches; they may be written in place during the run (the feature cache).
    """

    def __init__(self, out_dir: str | os.PathLike, keep: Iterable[str] = ("workspace",)) -> None:
        self.out_dir = os.path.abspath(os.fspath(out_dir))
        self.keep = frozenset(keep)
        self.staging: str | None = None
        self.committed = False
        self._journal: dict | None = None  # set once the swap's journal is on disk
        self._lock_fd: int | None = None

    # -- lock ---------------------------------------------------------------------------------------------------
    def _acquire(self) -> None:
        import fcntl

        if os.path.lexists(self.out_dir) and not os.path.isdir(self.out_dir):
            raise InputError(self.out_dir, "exists and is not a folder; the output must be a folder")
        try:
            os.makedirs(self.out_dir, exist_ok=True)
            fd = os.open(os.path.join(self.out_dir, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise InputError(self.out_dir, f"cannot create or write it ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise InputError(self.out_dir, f"cannot lock it ({exc.strerror or exc})") from None
            try:
                with open(os.path.join(self.out_dir, LOCK_NAME), encoding="ascii") as fh:
                    pid = int(fh.read().split()[0])
            except (OSError, ValueError, IndexError):
                pid = None
            raise OutputLockedError(self.out_dir, pid=pid) from None
        # The lock is ours; whatever pid the file held belonged to a process that has died.
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing drops the flock; the file stays for the next run
            self._lock_fd = None

    # -- context ------------------------------------------------------------------------------------------------
    def __enter__(self) -> RunTransaction:
        self._acquire()
        try:
            self._recover()
            self.staging = os.path.join(self.out_dir, f"{_STAGING_PREFIX}{os.getpid()}-{os.urandom(4).hex()}")
            os.mkdir(self.staging)
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(self, *exc_info) -> None:
        try:
            if self._journal is not None and not self.committed:
                # The swap began and failed part-way (a full disk, a vanished folder): finish it now if possible,
                # else leave the journal, staging and trash folders for the next transaction to roll forward.
                with contextlib.suppress(OSError), deferred_signals():
                    self._roll_forward(self._journal)
                    self.committed = True
            elif self.staging is not None and not self.committed:
                _remove(self.staging)
        finally:
            self._release()

    def path(self, *parts: str) -> str:
        """The staging path of an output ``OUT/parts...``; its parent folders are created."""
        if self.staging is None or self.committed:
            raise RuntimeError("RunTransaction.path outside an open transaction")
        if not parts or parts[0] in self.keep or parts[0] in (LOCK_NAME, JOURNAL_NAME, MANIFEST_NAME):
            raise ValueError(f"{parts!r} is not a name a transaction may write")
        target = os.path.join(self.staging, *parts)
        os.makedirs(os.path.dirname(target), exist_ok=True)
        return target

    def final_path(self, *parts: str) -> str:
        """Where ``path(*parts)`` will be once committed (for messages and reports)."""
        return os.path.join(self.out_dir, *parts)

    # -- swap ---------------------------------------------------------------------------------------------------
    def commit(self) -> list[str]:
        """Move everything written under the staging folder into ``out_dir`` and remove the previous run's other
        entries. Returns the final paths of the top-level entries written. SIGINT/SIGTERM are held until done."""
        if self.staging is None or self.committed:
            raise RuntimeError("RunTransaction.commit outside an open transaction")
        new = sorted(os.listdir(self.staging))
        previous = _read_json(os.path.join(self.out_dir, MANIFEST_NAME)) or []
        remove = sorted(
            {
                n
                for n in previous
                if isinstance(n, str) and os.sep not in n and n not in self.keep and not n.startswith(".")
            }
            - set(new)
        )
        journal = {
            "staging": os.path.basename(self.staging),
            "trash": f"{_TRASH_PREFIX}{os.path.basename(self.staging)[len(_STAGING_PREFIX) :]}",
            "new": new,
            "remove": remove,
            # Recorded entries that this run keeps (a dense workspace it works on in place) stay listed, so that a
            # later run that neither writes nor keeps them still removes them.
            "carried": sorted({n for n in previous if isinstance(n, str) and n in self.keep} - set(new)),
        }
        with deferred_signals():
            with atomic_write(os.path.join(self.out_dir, JOURNAL_NAME)) as fh:
                json.dump(journal, fh)
            self._journal = journal
            self._roll_forward(journal)
            self.committed = True
        return [os.path.join(self.out_dir, n) for n in new]

    def record(self, *names: str) -> None:
        """After :meth:`commit`, while the lock is held: list top-level entries this run wrote in place after the
        swap (``sfm --dense``'s dense workspace, its mesh) among the run's outputs, so that the next run removes
        them unless it writes (or keeps) them too."""
        if not self.committed or self._lock_fd is None:
            raise RuntimeError("RunTransaction.record after commit, inside the transaction")
        bad = [n for n in names if not n or os.sep in n or n.startswith(".")]
        if bad:
            raise ValueError(f"{bad!r}: not top-level entries of the output folder")
        path = os.path.join(self.out_dir, MANIFEST_NAME)
        listed = _read_json(path) or []
        with atomic_write(path) as fh:
            json.dump(sorted({*listed, *names}), fh)

    def _roll_forward(self, journal: dict) -> None:
        """Carry out a journal's renames; safe to repeat after a crash at any point of an earlier attempt."""
        out = self.out_dir
        staging = os.path.join(out, journal["staging"])
        trash = os.path.join(out, journal["trash"])
        os.makedirs(trash, exist_ok=True)
        for name in journal["new"]:
            if os.path.lexists(os.path.join(staging, name)):
                if os.path.lexists(os.path.join(out, name)):
                    os.rename(os.path.join(out, name), os.path.join(trash, name))
                os.rename(os.path.join(staging, name), os.path.join(out, name))
        for name in journal["remove"]:
            if os.path.lexists(os.path.join(out, name)):
                os.rename(os.path.join(out, name), os.path.join(trash, name))
        _fsync_folder(out)
        with atomic_write(os.path.join(out, MANIFEST_NAME)) as fh:
            json.dump(sorted({*journal["new"], *journal.get("carried", [])}), fh)
        os.remove(os.path.join(out, JOURNAL_NAME))
        _fsync_folder(out)
        _remove(trash)
        _remove(staging)

    def _recover(self) -> None:
        """Under the lock: finish a journaled swap a crash interrupted, then drop leftover staging/trash folders."""
        journal = _read_json(os.path.join(self.out_dir, JOURNAL_NAME))
        if isinstance(journal, dict) and {"staging", "trash", "new", "remove"} <= set(journal):
            with deferred_signals():
                self._roll_forward(journal)
        for name in os.listdir(self.out_dir):
            if name.startswith((_STAGING_PREFIX, _TRASH_PREFIX)):
                _remove(os.path.join(self.out_dir, name))


class OutputFiles:
    """Single-file outputs named by flags, staged beside their targets and renamed together on :meth:`commit`.

    paths: flag -> target path (None entries ignored); checked with :func:`check_output_paths` (InputError).
    ``path(flag)`` is the staged file to write (a hidden name in the target's folder, same suffix, so that
    writers choosing a format by suffix, such as ``.bz2``, still do). Leaving without ``commit`` removes them.
    """

    def __init__(self, paths: Mapping[str, str | os.PathLike | None]) -> None:
        self.targets = check_output_paths(paths)
        self.staged = {}
        for flag, target in self.targets.items():
            folder, name = os.path.split(target)
            self.staged[flag] = os.path.join(
                folder, f".{name}.{os.getpid()}-{os.urandom(4).hex()}.staged{_suffix(name)}"
            )
        self.committed = False

    def __enter__(self) -> OutputFiles:
        return self

    def __exit__(self, *exc_info) -> None:
        if not self.committed:
            for tmp in self.staged.values():
                with contextlib.suppress(FileNotFoundError):
                    os.remove(tmp)

    def path(self, flag: str) -> str:
        return self.staged[flag]

    def commit(self) -> list[str]:
        """Rename every staged file that was written onto its target; returns the targets written."""
        written = []
        with deferred_signals():
            for flag, tmp in self.staged.items():
                if os.path.exists(tmp):
                    target = self.targets[flag]
                    with contextlib.suppress(FileNotFoundError):
                        os.chmod(tmp, stat.S_IMODE(os.stat(target).st_mode))
                    os.replace(tmp, target)
                    written.append(target)
            for folder in {os.path.dirname(t) for t in written}:
                _fsync_folder(folder)
            self.committed = True
        return written


def _suffix(name: str) -> str:
    """The suffixes that select a format: ``.txt.bz2``, ``.json``, ``.ply``..."""
    base, ext = os.path.splitext(name)
    if ext.lower() in (".bz2", ".gz"):
        return os.path.splitext(base)[1] + ext
    return ext
