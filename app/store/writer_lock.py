"""One server process per SQLite file: an OS advisory lock on ``<database>.lock``, held for the server's life.

Two servers on one SQLite file would each resume the other's in-flight job items and run them twice;
SQLite has no notion of "the other server". So the server takes ``flock(LOCK_EX | LOCK_NB)`` on a lock
file next to the database (``lab.db`` -> ``lab.db.lock``, created 0600) when it starts and keeps the
descriptor open until it stops. The kernel drops the lock when the process ends, however it ends
(SIGKILL, a crash, a power cut), so a dead server never leaves a stale lock behind: there is nothing
to clean up by hand. ``flock`` locks belong to an open file description, not to a path: closing some
other descriptor of the same file does not release them (unlike ``fcntl``/``lockf`` record locks).

* :func:`acquire` takes the lock (the app's lifespan, ``app/main.py``); in one process it is
  re-entrant and counted (tests run two apps on one file in one process: they are one writer process);
* :func:`check_free` only looks (the ``python -m app`` storage preflight, before uvicorn prints
  anything), so a second server is refused with one line and exit status 3.

PostgreSQL URLs, in-memory SQLite and ``file:`` URIs take no lock: several servers may share one
PostgreSQL database (docs/course-operations.md). Commands that never start the app (``settings``,
``grade``, ``grade-batch`` and ``sweep`` with their own temporary database) never touch the lock.
"""

from __future__ import annotations

import fcntl
import os
import threading
from pathlib import Path

from sqlalchemy.engine import make_url

from app.store.preflight import StorageError, _cause

__all__ = ["WriterLockBusy", "WriterLock", "acquire", "check_free", "lock_path", "LOCK_SUFFIX"]

#: Appended to the SQLite file's name to make the lock file's (a module constant, not a LAB_ setting).
LOCK_SUFFIX = ".lock"

#: What the refusal recommends for several servers on one database.
_ADVICE = ("one SQLite file serves one server process: stop the other server, or use PostgreSQL "
           "(LAB_DATABASE_URL=postgresql+psycopg://...) to run several servers or uvicorn --workers N")


class WriterLockBusy(StorageError):
    """Another process holds the SQLite file's lock; ``str(exc)`` is one line naming the file."""


def lock_path(url: str) -> Path | None:
    """``<database>.lock`` for a SQLite file URL, None for PostgreSQL, in-memory SQLite and ``file:`` URIs."""
    u = make_url(url)
    db = u.database or ""
    if u.get_backend_name() != "sqlite" or db in ("", ":memory:") or db.startswith("file:"):
        return None
    return Path(os.path.realpath(Path(db).expanduser())).with_name(Path(db).name + LOCK_SUFFIX)


def _open(path: Path, db: Path) -> int:
    try:
        if not path.parent.exists():  # made private, as Store and check_folder would make it
            path.parent.mkdir(parents=True, exist_ok=True)
            os.chmod(path.parent, 0o700)
        return os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        raise StorageError(f"cannot use the SQLite database {db}: cannot open its lock file {path}: "
                           f"{_cause(exc)}") from None


def _try_lock(fd: int, path: Path, db: Path) -> None:
    """``flock`` without waiting; :class:`WriterLockBusy` (the holder's pid if it wrote one) if held."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        except OSError:
            holder = ""
        by = f"another server (pid {holder})" if holder.isdigit() else "another server"
        raise WriterLockBusy(f"the SQLite database {db} is in use by {by}, which holds {path}; "
                             f"{_ADVICE}") from None
    except OSError as exc:
        raise StorageError(f"cannot use the SQLite database {db}: cannot lock {path}: {_cause(exc)}") from None


class WriterLock:
    """The held lock of one SQLite file (see :func:`acquire`); :meth:`release` once per :func:`acquire`."""

    def __init__(self, path: Path):
        self.path = path
        self._released = False

    def release(self) -> None:
        if self._released:
            return
        self._released = True
        with _mutex:
            entry = _held.get(self.path)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] == 0:
                del _held[self.path]
                os.close(entry[0])  # closing the only descriptor of this open file description unlocks

    def __repr__(self) -> str:
        return f"WriterLock({str(self.path)!r}{', released' if self._released else ''})"


_mutex = threading.Lock()
#: lock file -> [descriptor, holders in this process]
_held: dict[Path, list[int]] = {}


def acquire(url: str) -> WriterLock | None:
    """Take the SQLite file's lock for this process (None: nothing to lock, e.g. PostgreSQL).

    Raises
    ------
    WriterLockBusy
        Another process holds it: one line naming the database, the lock file and the holder's pid.
    StorageError
        The lock file cannot be created or opened (one line with the cause).
    """
    path = lock_path(url)
    if path is None:
        return None
    db = Path(make_url(url).database or "").expanduser()
    with _mutex:
        entry = _held.get(path)
        if entry is not None:
            entry[1] += 1
            return WriterLock(path)
        fd = _open(path, db)
        try:
            _try_lock(fd, path, db)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        _held[path] = [fd, 1]
        return WriterLock(path)


def check_free(url: str) -> None:
    """Raise :class:`WriterLockBusy` if another process holds the SQLite file's lock; take nothing.

    Free, or held by this process: returns. (A look only: the lifespan's :func:`acquire` decides.)
    """
    path = lock_path(url)
    if path is None:
        return
    db = Path(make_url(url).database or "").expanduser()
    with _mutex:
        if path in _held:
            return
        fd = _open(path, db)
        try:
            _try_lock(fd, path, db)
        finally:
            os.close(fd)  # also releases the probe's lock, and only the probe's
