"""The job store: job state, progress and per-item results in a SQL database.

One :class:`Store` wraps a SQLAlchemy 2 engine (SQLite or PostgreSQL via
psycopg 3, the same code for both). Every method opens its own short session,
so the store may be used from several threads. The records it returns are
plain frozen dataclasses, detached from any session.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

from sqlalchemy import Engine, and_, create_engine, delete, event, func, insert, or_, select, text, update
from sqlalchemy.engine import make_url
from sqlalchemy.orm import sessionmaker
from sqlalchemy.pool import StaticPool

from app.store.models import Base, JobCapabilityRow, JobItemRow, JobRow

__all__ = ["Store", "JobRecord", "ItemRecord", "JOB_STATUSES", "ACTIVE_JOB_STATUSES", "FINAL_JOB_STATUSES",
           "PENDING", "RUNNING", "CANCELLED", "FAILED", "make_engine"]

#: Every status a job can have.
JOB_STATUSES = ("queued", "running", "done", "cancelled", "interrupted", "failed")
#: Jobs that still have work to do (resumed on start-up).
ACTIVE_JOB_STATUSES = ("queued", "running", "interrupted")
FINAL_JOB_STATUSES = ("done", "cancelled", "failed")
# Item statuses: pending and running, then a terminal one: the run's own status
# (ok, diverged, domain_error, controller_error), failed or cancelled.
PENDING, RUNNING, CANCELLED, FAILED = "pending", "running", "cancelled", "failed"


@dataclass(frozen=True)
class JobRecord:
    """A snapshot of one job's row."""

    id: str
    kind: str
    task: str
    status: str
    spec: Any
    total: int
    done: int
    failed: int
    time_limit_s: Optional[float]
    created_at: float
    started_at: Optional[float]
    finished_at: Optional[float]
    updated_at: float
    elapsed_s: float
    segment_started_at: Optional[float]
    error: Optional[str]
    #: None or "local" (a server's process pool) or "celery" (Celery workers).
    backend: Optional[str] = None

    @property
    def elapsed(self) -> float:
        """Seconds spent running, the current segment included."""
        if self.segment_started_at is not None and self.status == "running":
            return self.elapsed_s + max(0.0, time.time() - self.segment_started_at)
        return self.elapsed_s

    @property
    def remaining(self) -> Optional[float]:
        """Estimated seconds to completion from the mean time per finished item; None if unknown."""
        if self.status in FINAL_JOB_STATUSES:
            return 0.0
        if self.done == 0:
            return None
        return self.elapsed / self.done * (self.total - self.done)


@dataclass(frozen=True)
class ItemRecord:
    """A snapshot of one item's row."""

    job_id: str
    idx: int
    params: Any
    payload: Any
    status: str
    message: str
    t_stop: Optional[float]
    metrics: Optional[Any]
    attempts: int
    started_at: Optional[float]
    finished_at: Optional[float]
    lease_owner: Optional[str] = None
    lease_expires: Optional[float] = None

    @property
    def finished(self) -> bool:
        return self.status not in (PENDING, RUNNING)


def _job(row: JobRow) -> JobRecord:
    return JobRecord(**{f: getattr(row, f) for f in JobRecord.__dataclass_fields__})


def _item(row: JobItemRow) -> ItemRecord:
    return ItemRecord(**{f: getattr(row, f) for f in ItemRecord.__dataclass_fields__})


def make_engine(url: str, schema: str | None = None) -> Engine:
    """A SQLAlchemy engine for ``url``, ready for several threads.

    SQLite: the file's directory is created, WAL journalling lets the request
    threads read while the job runner writes, and a busy timeout waits out the
    short write locks. PostgreSQL: ``schema`` (if given) is created and the
    tables are mapped into it.
    """
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        db = u.database or ""
        memory = db in ("", ":memory:") or db.startswith("file::memory:")
        if not memory and not db.startswith("file:"):
            f = Path(db).expanduser()
            f.parent.mkdir(parents=True, exist_ok=True)
            # The file holds every submission: 0600 (SQLite gives its -wal and -shm files the same mode).
            os.close(os.open(f, os.O_CREAT | os.O_RDWR, 0o600))
            if f.stat().st_uid == os.geteuid() and f.stat().st_mode & 0o077:
                os.chmod(f, 0o600)
        kwargs: dict[str, Any] = {"connect_args": {"check_same_thread": False, "timeout": 30}}
        if memory:
            kwargs["poolclass"] = StaticPool
        engine = create_engine(u, **kwargs)

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            if not memory:
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.close()
        return engine
    engine = create_engine(u, pool_pre_ping=True)
    if schema:
        from app.store.migrate import lock_key

        with engine.begin() as conn:
            # Under the migration lock: two processes creating the schema at once would otherwise race
            # (IF NOT EXISTS does not stop the second from failing on the catalog's unique index).
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": lock_key(schema)})
            conn.execute(text(f'CREATE SCHEMA IF NOT EXISTS "{schema}"'))
        engine = engine.execution_options(schema_translate_map={None: schema})
    return engine


def _backend_is(backend: str) -> Any:
    """The jobs of one executor; a job recorded without a backend is the local executor's."""
    if backend == "local":
        return or_(JobRow.backend.is_(None), JobRow.backend == "local")
    return JobRow.backend == backend


def _claimable(now: float) -> Any:
    """Items that may be claimed: pending, or running under an expired lease."""
    return or_(JobItemRow.status == PENDING,
               and_(JobItemRow.status == RUNNING, JobItemRow.lease_expires.is_not(None),
                    JobItemRow.lease_expires < now))


def _lease(owner: str | None, lease_s: float | None, now: float) -> dict[str, Any]:
    if owner is None or lease_s is None:
        return {"lease_owner": None, "lease_expires": None}
    return {"lease_owner": owner, "lease_expires": now + lease_s}


def _clean(x: Any) -> Any:
    """JSON-safe copy: non-finite floats (JSON has none) become None."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


class Store:
    """Job and item persistence.

    Parameters
    ----------
    url
        SQLAlchemy URL: ``sqlite:///path/lab.db`` or ``postgresql+psycopg://user@host/db``.
    schema
        PostgreSQL schema to hold the tables (created if missing); ignored for SQLite.
    """

    def __init__(self, url: str, schema: str | None = None):
        self.url = url
        self.schema = schema if make_url(url).get_backend_name() != "sqlite" else None
        self.engine = make_engine(url, schema)
        self._session = sessionmaker(self.engine, expire_on_commit=False)

    def create_all(self) -> None:
        """Bring the database's schema to this code's head revision, in place (:func:`app.store.migrate.upgrade`).

        A fresh database gets every table; one made before migrations is adopted (the missing tables and the
        columns of later releases added, every row kept); one at head costs a single query. A database at a
        revision this code does not know raises :class:`app.store.migrate.SchemaVersionError` (one line).
        """
        from app.store.migrate import upgrade

        upgrade(self)

    #: Columns added after the first release: (table, column, SQL type). The baseline migration
    #: (``migrations/versions/0001_baseline.py``, which has its own frozen copy) adds them to a database made
    #: before migrations; tests drop them to make such a database.
    ADDED_COLUMNS = (("jobs", "backend", "VARCHAR(16)"), ("job_items", "lease_owner", "VARCHAR(128)"),
                     ("job_items", "lease_expires", "FLOAT"))

    def drop_all(self) -> None:
        """Drop every table, ``alembic_version`` included (a later :meth:`create_all` starts from nothing)."""
        from app.store.migrate import VERSION_TABLE

        Base.metadata.drop_all(self.engine)
        with self.engine.begin() as conn:
            name = f'"{self.schema}"."{VERSION_TABLE}"' if self.schema else f'"{VERSION_TABLE}"'
            conn.execute(text(f"DROP TABLE IF EXISTS {name}"))

    def close(self) -> None:
        self.engine.dispose()

    # -- jobs --------------------------------------------------------------
    def create_job(self, kind: str, task: str, items: Sequence[tuple[Any, Any]], spec: Any = None,
                   time_limit_s: float | None = None, job_id: str | None = None, backend: str | None = None) -> str:
        """Insert a queued job with its items, each ``(params, payload)``; returns the job id.

        ``backend`` names the executor that runs it (None: the local one), so that a server resumes only
        its own jobs."""
        job_id = job_id or uuid.uuid4().hex
        now = time.time()
        with self._session.begin() as s:
            s.add(JobRow(id=job_id, kind=kind, task=task, status="queued", spec=_clean(spec), total=len(items),
                         done=0, failed=0, time_limit_s=time_limit_s, created_at=now, updated_at=now,
                         elapsed_s=0.0, backend=backend))
            s.flush()
            rows = [{"job_id": job_id, "idx": i, "params": _clean(p), "payload": _clean(pl), "status": PENDING,
                     "message": "", "attempts": 0} for i, (p, pl) in enumerate(items)]
            for start in range(0, len(rows), 2000):
                s.execute(insert(JobItemRow), rows[start:start + 2000])
        return job_id

    def get_job(self, job_id: str) -> JobRecord | None:
        with self._session() as s:
            row = s.get(JobRow, job_id)
            return _job(row) if row is not None else None

    def list_jobs(self, limit: int = 100, statuses: Iterable[str] | None = None) -> list[JobRecord]:
        """Newest first."""
        with self._session() as s:
            q = select(JobRow).order_by(JobRow.created_at.desc()).limit(limit)
            if statuses is not None:
                q = q.where(JobRow.status.in_(list(statuses)))
            return [_job(r) for r in s.scalars(q)]

    def set_capability(self, job_id: str, digest: str) -> None:
        """Remember the digest of the token that owns ``job_id`` (see :class:`JobCapabilityRow`)."""
        with self._session.begin() as s:
            s.merge(JobCapabilityRow(job_id=job_id, digest=digest))

    def jobs_with_capabilities(self, digests: Iterable[str], limit: int = 100) -> list[JobRecord]:
        """The jobs owned by any of ``digests``, newest first."""
        digests = list(digests)
        if not digests:
            return []
        with self._session() as s:
            q = (select(JobRow).join(JobCapabilityRow, JobCapabilityRow.job_id == JobRow.id)
                 .where(JobCapabilityRow.digest.in_(digests)).order_by(JobRow.created_at.desc()).limit(limit))
            return [_job(r) for r in s.scalars(q)]

    def capability_digest(self, job_id: str) -> str | None:
        """The owner's token digest, or None for a job without one (a course job: the instructor's)."""
        with self._session() as s:
            row = s.get(JobCapabilityRow, job_id)
            return row.digest if row is not None else None

    def active_jobs(self, backend: str | None = None) -> list[JobRecord]:
        """Jobs with work left (queued, running, interrupted), oldest first; only ``backend``'s if given
        (``"local"`` includes the jobs recorded without a backend)."""
        with self._session() as s:
            q = select(JobRow).where(JobRow.status.in_(ACTIVE_JOB_STATUSES)).order_by(JobRow.created_at)
            if backend is not None:
                q = q.where(_backend_is(backend))
            return [_job(r) for r in s.scalars(q)]

    def set_status(self, job_id: str, status: str, error: str | None = None) -> bool:
        """Change a job's status, opening or closing its running segment.

        A job that has ended (done, cancelled, failed) keeps its status: returns
        False then (e.g. a runner that lost a race with a cancellation), else True.
        """
        if status not in JOB_STATUSES:
            raise ValueError(f"status must be one of {JOB_STATUSES}, got {status!r}")
        now = time.time()
        with self._session.begin() as s:
            row = s.get(JobRow, job_id, with_for_update=True)
            if row is None or row.status in FINAL_JOB_STATUSES:
                return False
            if row.segment_started_at is not None and status != "running":
                row.elapsed_s += max(0.0, now - row.segment_started_at)
                row.segment_started_at = None
            if status == "running" and row.segment_started_at is None:
                row.segment_started_at = now
                if row.started_at is None:
                    row.started_at = now
            if status in FINAL_JOB_STATUSES:
                row.finished_at = now
            if error is not None:
                row.error = error
            row.status = status
            row.updated_at = now
            return True

    def cancel_job(self, job_id: str) -> bool:
        """Cancel an unfinished job and its unfinished items; False if it had already ended."""
        with self._session.begin() as s:
            row = s.get(JobRow, job_id, with_for_update=True)
            if row is None or row.status in FINAL_JOB_STATUSES:
                return False
            now = time.time()
            s.execute(update(JobItemRow)
                      .where(JobItemRow.job_id == job_id, JobItemRow.status.in_((PENDING, RUNNING)))
                      .values(status=CANCELLED, message="cancelled", finished_at=now))
            if row.segment_started_at is not None:
                row.elapsed_s += max(0.0, now - row.segment_started_at)
                row.segment_started_at = None
            row.status, row.finished_at, row.updated_at = "cancelled", now, now
            return True

    def delete_job(self, job_id: str) -> None:
        with self._session.begin() as s:
            s.execute(delete(JobItemRow).where(JobItemRow.job_id == job_id))
            s.execute(delete(JobRow).where(JobRow.id == job_id))

    def requeue_unfinished(self, job_id: str) -> int:
        """After an interruption: running items back to pending, counters recounted.

        The time of a segment cut short by a crash is counted up to the last
        recorded progress. Returns the number of items still to run.
        """
        with self._session.begin() as s:
            row = s.get(JobRow, job_id, with_for_update=True)
            if row is None:
                return 0
            s.execute(update(JobItemRow).where(JobItemRow.job_id == job_id, JobItemRow.status == RUNNING)
                      .values(status=PENDING, started_at=None, lease_owner=None, lease_expires=None))
            counts = dict(s.execute(select(JobItemRow.status, func.count()).where(JobItemRow.job_id == job_id)
                                    .group_by(JobItemRow.status)).all())
            row.done = sum(v for k, v in counts.items() if k not in (PENDING, RUNNING))
            row.failed = counts.get(FAILED, 0)
            if row.segment_started_at is not None:
                row.elapsed_s += max(0.0, row.updated_at - row.segment_started_at)
                row.segment_started_at = None
            if row.status == "running":
                row.status = "interrupted"
            row.updated_at = time.time()
            return counts.get(PENDING, 0) + counts.get(RUNNING, 0)

    # -- items -------------------------------------------------------------
    def claim_items(self, job_id: str, limit: int, owner: str | None = None,
                    lease_s: float | None = None) -> list[ItemRecord]:
        """Mark up to ``limit`` claimable items of a job running (lowest index first) and return them.

        Claimable: pending, or running under a lease that has expired (its owner died). With ``owner`` and
        ``lease_s`` the items get a lease (``lease_owner``, ``lease_expires = now + lease_s``) that the owner
        must renew (:meth:`renew_leases`); without, no lease (nothing re-queues them but :meth:`requeue_unfinished`).
        """
        if limit <= 0:
            return []
        now = time.time()
        with self._session.begin() as s:
            ids = list(s.scalars(select(JobItemRow.idx)
                                 .where(JobItemRow.job_id == job_id, _claimable(now))
                                 .order_by(JobItemRow.idx).limit(limit).with_for_update()))
            if not ids:
                return []
            # The update repeats "still claimable": SQLite has no row locks, so a cancel_job committed between
            # the select and here has already marked these items cancelled and must not be overwritten.
            rows = s.scalars(update(JobItemRow)
                             .where(JobItemRow.job_id == job_id, JobItemRow.idx.in_(ids), _claimable(now))
                             .values(status=RUNNING, started_at=now, attempts=JobItemRow.attempts + 1,
                                     **_lease(owner, lease_s, now))
                             .returning(JobItemRow), execution_options={"synchronize_session": False}).all()
            return sorted((_item(r) for r in rows), key=lambda it: it.idx)

    def claim_item(self, job_id: str, idx: int, owner: str | None = None,
                   lease_s: float | None = None) -> ItemRecord | None:
        """Claim one item (as :meth:`claim_items`: pending, or running under an expired lease) atomically;
        the item, or None if it is not claimable (done, cancelled, or held by a live owner)."""
        now = time.time()
        with self._session.begin() as s:
            row = s.scalars(update(JobItemRow)
                            .where(JobItemRow.job_id == job_id, JobItemRow.idx == idx, _claimable(now))
                            .values(status=RUNNING, started_at=now, attempts=JobItemRow.attempts + 1,
                                    **_lease(owner, lease_s, now))
                            .returning(JobItemRow), execution_options={"synchronize_session": False}).first()
            return _item(row) if row is not None else None

    def renew_leases(self, owner: str, keys: Iterable[tuple[str, int]], lease_s: float) -> int:
        """Extend the leases ``owner`` holds on these (job id, index) items to now + ``lease_s``; how many
        it still held (an item re-queued after its lease expired is not taken back)."""
        keys = list(keys)
        if not keys:
            return 0
        n = 0
        with self._session.begin() as s:
            for job_id in {j for j, _ in keys}:
                idxs = [i for j, i in keys if j == job_id]
                n += s.execute(update(JobItemRow)
                               .where(JobItemRow.job_id == job_id, JobItemRow.idx.in_(idxs),
                                      JobItemRow.status == RUNNING, JobItemRow.lease_owner == owner)
                               .values(lease_expires=time.time() + lease_s)).rowcount
        return n

    def release_item(self, job_id: str, idx: int, owner: str) -> bool:
        """Hand back an item ``owner`` holds, to be claimed again, e.g. after its worker process died.

        The item goes from running to pending with its lease cleared; its attempts are kept, so the next
        claim counts one more (so LAB_LEASE_MAX_ATTEMPTS still bounds an item that keeps losing its worker).

        Parameters
        ----------
        job_id, idx
            The item.
        owner
            Its lease owner; another owner's item is never touched.

        Returns
        -------
        bool
            True if handed back; False if ``owner`` no longer holds it (finished, cancelled, or swept after
            its lease expired and perhaps claimed by someone else).
        """
        with self._session.begin() as s:
            res = s.execute(update(JobItemRow)
                            .where(JobItemRow.job_id == job_id, JobItemRow.idx == idx, JobItemRow.status == RUNNING,
                                   JobItemRow.lease_owner == owner)
                            .values(status=PENDING, started_at=None, lease_owner=None, lease_expires=None))
            return res.rowcount == 1

    def sweep_expired(self, backend: str | None = None, max_attempts: int = 3,
                      now: float | None = None) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
        """Put the running items whose lease expired back to pending; (re-queued, failed) as (job id, index).

        An item that has already been claimed ``max_attempts`` times is failed instead ("its worker was lost
        N times": e.g. a submission that gets its worker killed every time). Idempotent and safe with several
        sweepers at once: each item is taken by one conditional UPDATE, so it is re-queued (and re-sent) once.
        ``backend`` limits the sweep to that executor's jobs (``"local"``: also those without a backend).
        """
        now = time.time() if now is None else now
        expired = and_(JobItemRow.status == RUNNING, JobItemRow.lease_expires.is_not(None),
                       JobItemRow.lease_expires < now)
        with self._session() as s:
            q = select(JobItemRow.job_id, JobItemRow.idx, JobItemRow.attempts).where(expired)
            if backend is not None:
                q = q.join(JobRow, JobRow.id == JobItemRow.job_id).where(_backend_is(backend))
            candidates = s.execute(q.order_by(JobItemRow.job_id, JobItemRow.idx)).all()
        requeued, failed = [], []
        for job_id, idx, attempts in candidates:
            with self._session.begin() as s:
                where = (JobItemRow.job_id == job_id, JobItemRow.idx == idx, expired)
                if attempts >= max_attempts:
                    msg = f"its worker was lost {attempts} times (lease expired); not tried again"
                    res = s.execute(update(JobItemRow).where(*where)
                                    .values(status=FAILED, message=msg, finished_at=now, lease_owner=None,
                                            lease_expires=None))
                    if res.rowcount == 1:
                        row = s.get(JobRow, job_id, with_for_update=True)
                        row.done += 1
                        row.failed += 1
                        row.updated_at = now
                        failed.append((job_id, idx))
                else:
                    res = s.execute(update(JobItemRow).where(*where)
                                    .values(status=PENDING, started_at=None, lease_owner=None, lease_expires=None))
                    if res.rowcount == 1:
                        requeued.append((job_id, idx))
        return requeued, failed

    def finish_item(self, job_id: str, idx: int, status: str, message: str = "",
                    t_stop: float | None = None, metrics: Any = None) -> JobRecord | None:
        """Record an item's result and count it, once: ignored if the item already has a result.

        The first result of an item that was claimed wins, whoever sends it: the worker holding the lease, or
        one whose lease expired meanwhile (the item then re-queued or claimed again), so an item graded twice
        is still stored and counted once. Returns the job's updated record (None if the result was ignored:
        the item was already finished, or cancelled with its job).
        """
        if status in (PENDING, RUNNING):
            raise ValueError(f"a finished item needs a terminal status, got {status!r}")
        now = time.time()
        with self._session.begin() as s:
            res = s.execute(update(JobItemRow)
                            .where(JobItemRow.job_id == job_id, JobItemRow.idx == idx,
                                   JobItemRow.status.in_((PENDING, RUNNING)), JobItemRow.attempts > 0)
                            .values(status=status, message=message or "", finished_at=now,
                                    lease_owner=None, lease_expires=None,
                                    t_stop=t_stop if t_stop is None or math.isfinite(t_stop) else None,
                                    metrics=_clean(metrics)))
            if res.rowcount != 1:
                return None
            row = s.get(JobRow, job_id, with_for_update=True)
            row.done += 1
            if status == FAILED:
                row.failed += 1
            row.updated_at = now
            s.flush()
            return _job(row)

    def items(self, job_id: str, offset: int = 0, limit: int | None = None) -> list[ItemRecord]:
        """A job's items in index order."""
        with self._session() as s:
            q = select(JobItemRow).where(JobItemRow.job_id == job_id).order_by(JobItemRow.idx).offset(offset)
            if limit is not None:
                q = q.limit(limit)
            return [_item(r) for r in s.scalars(q)]

    def item(self, job_id: str, idx: int) -> ItemRecord | None:
        with self._session() as s:
            row = s.get(JobItemRow, (job_id, idx))
            return _item(row) if row is not None else None

    def count_items(self, job_id: str) -> dict[str, int]:
        """Number of items per status."""
        with self._session() as s:
            return dict(s.execute(select(JobItemRow.status, func.count()).where(JobItemRow.job_id == job_id)
                                  .group_by(JobItemRow.status)).all())

    # -- retry and inspection ------------------------------------------------
    def retry_items(self, job_id: str, indices: Iterable[int] | None = None) -> list[int] | None:
        """Put a job's failed items (all, or those of ``indices`` that failed) back to pending; their indices.

        Only ``failed`` items are touched (a graded, ``ok`` ... or cancelled item never is): their message,
        result, lease and attempts are cleared (a retried item gets a fresh LAB_LEASE_MAX_ATTEMPTS budget),
        the job's counters are recounted, and a job that had ended (``done`` or ``failed``) is reopened as
        ``queued`` so that an executor runs the items again (:meth:`app.jobs.LocalJobExecutor.retry`,
        :meth:`app.jobs.CeleryJobExecutor.retry`) and a restarted server resumes it. Returns None for an
        unknown job, ``[]`` when there is nothing to retry.

        Raises
        ------
        ValueError
            The job was cancelled (its failed items stay as they are).
        """
        now = time.time()
        with self._session.begin() as s:
            row = s.get(JobRow, job_id, with_for_update=True)
            if row is None:
                return None
            if row.status == "cancelled":
                raise ValueError(f"job {job_id} was cancelled; its items are not retried")
            where = [JobItemRow.job_id == job_id, JobItemRow.status == FAILED]
            if indices is not None:
                wanted = sorted({int(i) for i in indices})
                if not wanted:
                    return []
                where.append(JobItemRow.idx.in_(wanted))
            idxs = sorted(s.scalars(update(JobItemRow).where(*where)
                                    .values(status=PENDING, message="", t_stop=None, metrics=None, attempts=0,
                                            started_at=None, finished_at=None, lease_owner=None,
                                            lease_expires=None)
                                    .returning(JobItemRow.idx), execution_options={"synchronize_session": False}))
            if not idxs:
                return []
            counts = dict(s.execute(select(JobItemRow.status, func.count()).where(JobItemRow.job_id == job_id)
                                    .group_by(JobItemRow.status)).all())
            row.done = sum(v for k, v in counts.items() if k not in (PENDING, RUNNING))
            row.failed = counts.get(FAILED, 0)
            if row.status in ("done", "failed"):
                row.status, row.finished_at, row.error = "queued", None, None
            row.updated_at = now
            return idxs

    def stalled_items(self, job_id: str, stall_s: float | None = None, now: float | None = None) -> list[ItemRecord]:
        """A job's running items that look stuck, in index order, for the instructor's job view.

        Parameters
        ----------
        job_id
            The job.
        stall_s
            Also list the items claimed more than this many seconds ago (LAB_STALL_S: a worker that is alive,
            renewing its lease, but makes no progress); None: only expired leases.
        now
            POSIX time to judge by (default: now).

        Returns
        -------
        list of ItemRecord
            The running items whose lease has expired (their worker is gone; a sweep re-queues them soon)
            or, with ``stall_s``, that were claimed too long ago; ``lease_owner`` says who holds each.
        """
        now = time.time() if now is None else now
        stuck = and_(JobItemRow.lease_expires.is_not(None), JobItemRow.lease_expires < now)
        if stall_s is not None:
            stuck = or_(stuck, and_(JobItemRow.started_at.is_not(None), JobItemRow.started_at < now - stall_s))
        with self._session() as s:
            q = (select(JobItemRow).where(JobItemRow.job_id == job_id, JobItemRow.status == RUNNING, stuck)
                 .order_by(JobItemRow.idx))
            return [_item(r) for r in s.scalars(q)]

    def job_summary(self, job_id: str, now: float | None = None) -> dict[str, int]:
        """Items per status of a job plus ``stalled``: running items whose lease has expired (their worker is
        gone; a sweep or ``python -m app jobs resume`` re-queues them)."""
        now = time.time() if now is None else now
        counts = self.count_items(job_id)
        with self._session() as s:
            stalled = s.scalar(select(func.count()).select_from(JobItemRow).where(
                JobItemRow.job_id == job_id, JobItemRow.status == RUNNING, JobItemRow.lease_expires.is_not(None),
                JobItemRow.lease_expires < now)) or 0
        return {**counts, "stalled": int(stalled)}
