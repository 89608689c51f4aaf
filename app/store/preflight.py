"""Storage checks with one-line answers: the data folder and the database, at start-up and for ``/api/health``.

A server that cannot write its data folder or its database must say so in
one line that names the path and the cause, and stop; a running one whose
disk fills up must say so in its health answer rather than claim "ok".
"""

from __future__ import annotations

import errno
import os
import socket
import tempfile
import time
from pathlib import Path

from sqlalchemy import update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError, SQLAlchemyError

from app.store.models import StoreProbeRow

__all__ = ["StorageError", "check_folder", "check_database", "check_writable", "describe_db_error"]

_CAUSES = {
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EROFS: "the file system is read-only",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is used up",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.ENOENT: "it does not exist",
}


class StorageError(RuntimeError):
    """The data folder or the database cannot be used; ``str(exc)`` is one line naming the path and the cause."""


def _cause(exc: OSError) -> str:
    return _CAUSES.get(exc.errno or 0, exc.strerror or str(exc))


def check_folder(path: str | os.PathLike[str], what: str = "data folder") -> Path:
    """Create ``path`` if missing (mode 0700) and prove it takes a file (write, flush to disk, remove).

    Raises
    ------
    StorageError
        One line: ``cannot use the data folder /x: the file system is read-only``.
    """
    p = Path(path).expanduser()
    try:
        if not p.exists():
            # Submissions, reports and secrets live here: no other local user may read them. (An existing
            # folder is the operator's choice and is left alone: it may be /tmp or a shared mount.)
            p.mkdir(parents=True, exist_ok=True)
            os.chmod(p, 0o700)
    except OSError as exc:
        raise StorageError(f"cannot create the {what} {p}: {_cause(exc)}") from None
    try:
        fd, name = tempfile.mkstemp(prefix=".write-test-", dir=p)
        try:
            os.write(fd, b"\0" * 4096)  # a real block, so a full disk shows up here
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(name)
    except OSError as exc:
        raise StorageError(f"cannot write to the {what} {p}: {_cause(exc)}") from None
    return p


def describe_db_error(url: str, exc: BaseException) -> str:
    """One line naming the database (file path or host) and the cause of ``exc``."""
    u = make_url(url)
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip().splitlines()[0] if str(orig).strip() else type(orig).__name__
    if u.get_backend_name() == "sqlite":
        where = f"the SQLite database {Path(u.database or ':memory:').expanduser()}"
        low = text.lower()
        if "unable to open" in low:
            folder = Path(u.database or ".").expanduser().resolve().parent
            if not os.access(folder, os.W_OK | os.X_OK):
                text = f"its folder {folder} is not writable"
            elif Path(u.database or "").exists() and not os.access(u.database or "", os.R_OK | os.W_OK):
                text = "the file is not readable and writable by this user"
        elif "readonly" in low or "read-only" in low:
            text = "the file or its folder is read-only"
        elif "disk is full" in low or "disk i/o error" in low:
            text = f"{text} (is the disk full?)"
    else:
        where = f"the database at {u.host or 'localhost'}:{u.port or ''}/{u.database or ''}".replace(":/", "/")
    return f"cannot use {where}: {text}"


#: Below this much free space on the SQLite file's disk the database counts as full [bytes]: SQLite
#: reuses its journal's pages, so a one-row write can still succeed on a disk that takes nothing else.
MIN_FREE_BYTES = 1 << 20


def _sqlite_free_space(url: str) -> str | None:
    u = make_url(url)
    db = u.database or ""
    if u.get_backend_name() != "sqlite" or db in ("", ":memory:") or db.startswith("file:"):
        return None
    folder = Path(db).expanduser().resolve().parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    free = st.f_bavail * st.f_frsize
    if free < MIN_FREE_BYTES:
        return (f"cannot use the SQLite database {Path(db).expanduser()}: the disk holding {folder} is full "
                f"({free // 1024} KiB free)")
    return None


def check_writable(engine, url: str) -> None:
    """Write one row (an upsert of the probe row) and, for SQLite, check the disk has room;
    :class:`StorageError` with the reason if either fails."""
    full = _sqlite_free_space(url)
    if full:
        raise StorageError(full)
    now = time.time()
    values = {"key": "health", "written_at": now, "writer": f"{socket.gethostname()[:40]}:{os.getpid()}"}
    try:
        with engine.begin() as conn:
            dialect = engine.dialect.name
            table = StoreProbeRow.__table__
            if dialect == "sqlite":
                stmt = sqlite.insert(table).values(**values)
                stmt = stmt.on_conflict_do_update(index_elements=["key"], set_=values)
            elif dialect == "postgresql":
                stmt = postgresql.insert(table).values(**values)
                stmt = stmt.on_conflict_do_update(index_elements=["key"], set_=values)
            else:  # pragma: no cover - only SQLite and PostgreSQL are supported
                stmt = update(table).where(table.c.key == "health").values(**values)
            conn.execute(stmt)
    except (SQLAlchemyError, DBAPIError, OSError) as exc:
        raise StorageError(describe_db_error(url, exc)) from None


def check_database(store) -> None:
    """Create the tables and prove a write works; :class:`StorageError` (one line) if either fails.

    (That no other server writes the same SQLite file is :func:`app.store.writer_lock.check_free`'s
    question; the callers ask it first.)"""
    try:
        store.create_all()
    except (SQLAlchemyError, OSError) as exc:
        raise StorageError(describe_db_error(store.url, exc)) from None
    check_writable(store.engine, store.url)
