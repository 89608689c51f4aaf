"""The job machinery: a :class:`JobExecutor` interface and its local process-pool implementation.

A *job* is a batch of independent *items* (the runs of a sweep, the test
cases of a grading batch); each item is one call of a named task function on
its payload, in a worker process. The job's state, progress and every item's
result live in the database (:class:`app.store.Store`), not in memory, so

* after a restart a finished job's results are still there;
* a job that was running when the server stopped is resumed on start-up
  (:meth:`JobExecutor.resume`): its finished items are kept, the others re-queued;
* a worker that crashes, or a run over its time limit, fails only that item
  (status ``failed`` with the reason) and the job goes on -- except that the
  item of a grading job whose worker died is first run again, as an item
  whose lease expired is (at most LAB_LEASE_MAX_ATTEMPTS claims in all);
* every item being run holds a lease (:mod:`app.jobs.leases`) that the
  runner renews every third of LAB_LEASE_S; an item whose lease expired (its
  runner died, or could not reach the database) goes back to pending at the
  runner's next sweep, and a result that could not be written is written
  again until it is, with an exponential backoff (the item is never left
  ``running`` for good, and its result is never dropped).

A task returns a mapping with ``status`` (the item's outcome, e.g. a run's
``ok``/``diverged``), and optionally ``message``, ``t_stop`` and ``metrics``
(any JSON). Another backend (Celery/Redis, a grading farm) implements the
same :class:`JobExecutor` protocol against the same store.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Protocol, Sequence, runtime_checkable

from app.jobs.leases import lease_settings, owner_id
from app.jobs.pool import LocalProcessPool, PoolClosed, TaskError, TimeLimitExceeded, WorkerCrashed
from app.store import FAILED, JobRecord, Store

__all__ = ["JobSpec", "JobProgress", "JobExecutor", "LocalJobExecutor"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JobSpec:
    """What to run.

    Attributes
    ----------
    kind
        A label: ``"sweep"``, ``"grading"`` ...
    task
        ``"module:function"`` called once per item, in a worker, with the item's payload.
    items
        ``(params, payload)`` per item: ``params`` is what identifies the item in
        the results (the swept values), ``payload`` the task's input (JSON-like).
    spec
        The request that made the job, stored for reference.
    time_limit_s
        Wall-clock limit per item; None uses the executor's default.
    """

    kind: str
    task: str
    items: Sequence[tuple[Any, Any]]
    spec: Any = None
    time_limit_s: Optional[float] = None


@dataclass(frozen=True)
class JobProgress:
    """Where a job stands: counts, timing and an estimate of the time left."""

    id: str
    kind: str
    status: str
    done: int
    failed: int
    total: int
    elapsed_s: float
    remaining_s: Optional[float]
    created_at: float
    started_at: Optional[float]
    finished_at: Optional[float]
    error: Optional[str]

    @classmethod
    def from_record(cls, r: JobRecord) -> "JobProgress":
        return cls(id=r.id, kind=r.kind, status=r.status, done=r.done, failed=r.failed, total=r.total,
                   elapsed_s=r.elapsed, remaining_s=r.remaining, created_at=r.created_at,
                   started_at=r.started_at, finished_at=r.finished_at, error=r.error)


@runtime_checkable
class JobExecutor(Protocol):
    """Runs jobs item by item and records everything in a store."""

    store: Store

    def submit(self, spec: JobSpec) -> str:
        """Record the job (status ``queued``) and schedule its items; returns the job id at once."""
        ...

    def progress(self, job_id: str) -> Optional[JobProgress]:
        """The job's progress, None for an unknown id."""
        ...

    def cancel(self, job_id: str) -> bool:
        """Cancel a job's unfinished items; False if it is unknown or already ended."""
        ...

    def resume(self) -> list[str]:
        """Re-queue the unfinished items of every job left queued, running or interrupted; their ids."""
        ...

    def shutdown(self) -> None:
        """Stop; running jobs are left ``interrupted`` with their unfinished items re-queued."""
        ...


class LocalJobExecutor:
    """:class:`JobExecutor` on a :class:`~app.jobs.pool.LocalProcessPool`.

    One runner thread claims pending items from the store (oldest job first,
    a few more than there are workers, so the pool never idles), submits
    them to the pool, and records each outcome as it arrives. The pool may be
    shared with interactive work, which gets a higher priority.

    Parameters
    ----------
    store
        Where jobs live.
    pool
        The worker processes.
    time_limit_s
        Default wall-clock limit per item.
    lease_s, max_attempts
        Lease of a running item and how many lost leases fail it (default LAB_LEASE_S, LAB_LEASE_MAX_ATTEMPTS).
    """

    #: The backend name of the jobs this executor runs (``jobs.backend``; None counts as local too).
    BACKEND = "local"
    #: First wait before writing again a result the database refused [s]; each refusal of that write doubles
    #: it, up to RECORD_RETRY_MAX_S, so that a database that is down for long is not hammered.
    RECORD_RETRY_S = 0.5
    RECORD_RETRY_MAX_S = 30.0
    #: Job kinds whose item is run again when its worker process dies, as when its lease expires (failed after
    #: ``max_attempts`` claims). A grading worker only drives the sandbox, so its death is the machine's fault
    #: (the OOM killer, an operator), not the submission's; a sweep run computes in the worker itself, so a
    #: crash is that run's own outcome and fails it at once.
    RETRY_LOST_WORKER_KINDS: tuple[str, ...] = ("grading",)

    def __init__(self, store: Store, pool: LocalProcessPool, time_limit_s: float | None = None,
                 lease_s: float | None = None, max_attempts: int | None = None):
        self.store = store
        self.pool = pool
        self.time_limit_s = time_limit_s
        if lease_s is None or max_attempts is None:
            d_lease, d_attempts = lease_settings()
            lease_s = d_lease if lease_s is None else lease_s
            max_attempts = d_attempts if max_attempts is None else max_attempts
        self.lease_s, self.max_attempts = lease_s, max_attempts
        self.owner = owner_id("local")
        self._next_lease_work = 0.0
        self._complaints = _Complaints()
        # Results to record again (database errors): (due, current backoff, job id, index, future).
        self._retries: list[tuple[float, float, str, int, Future]] = []
        self._lock = threading.Lock()
        self._active: dict[str, dict[int, Future]] = {}  # job id -> in-flight item futures, in submission order
        self._limits: dict[str, Optional[float]] = {}
        self._events: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lab-job-runner", daemon=True)
        self._started = False

    # -- JobExecutor -----------------------------------------------------------
    def start(self) -> None:
        if not self._started:
            self._started = True
            self._thread.start()

    def submit(self, spec: JobSpec) -> str:
        job_id = self.store.create_job(spec.kind, spec.task, list(spec.items), spec.spec,
                                       spec.time_limit_s if spec.time_limit_s is not None else self.time_limit_s,
                                       backend=self.BACKEND)
        with self._lock:
            self._active[job_id] = {}
        self._events.put(("wake",))
        return job_id

    def progress(self, job_id: str) -> Optional[JobProgress]:
        rec = self.store.get_job(job_id)
        return JobProgress.from_record(rec) if rec is not None else None

    def cancel(self, job_id: str) -> bool:
        if not self.store.cancel_job(job_id):
            return False
        with self._lock:
            futures = list(self._active.pop(job_id, {}).values())
        for fut in futures:
            self.pool.cancel(fut)
        self._events.put(("wake",))
        return True

    def resume(self) -> list[str]:
        ids = []
        for job in self.store.active_jobs(self.BACKEND):  # never another backend's (Celery) jobs
            with self._lock:
                if job.id in self._active:
                    continue
            self.store.requeue_unfinished(job.id)
            with self._lock:
                self._active[job.id] = {}
            ids.append(job.id)
        if ids:
            log.info("resuming %d unfinished job(s): %s", len(ids), ", ".join(ids))
        self._events.put(("wake",))
        return ids

    def retry(self, job_id: str, indices: Sequence[int] | None = None) -> list[int] | None:
        """Put the job's failed items (or those of ``indices`` that failed) back to pending and run them
        again (:meth:`Store.retry_items`); their indices, ``[]`` if none had failed, None for an unknown job.

        Raises ValueError for a cancelled job."""
        idxs = self.store.retry_items(job_id, indices)
        if idxs:
            self.adopt(job_id)
        return idxs

    def adopt(self, job_id: str) -> None:
        """Run a job's claimable items (pending, or running under an expired lease) on this executor, and
        close the job when none is left: ``python -m app jobs resume``, or a retried job."""
        with self._lock:
            self._active.setdefault(job_id, {})
        self._events.put(("wake",))

    def shutdown(self) -> None:
        self._stop.set()
        self._events.put(("wake",))
        if self._started:
            self._thread.join(10)
        with self._lock:
            active, self._active = list(self._active), {}
        for fut_job in active:
            rec = self.store.get_job(fut_job)
            if rec is not None and rec.status == "running":
                self.store.requeue_unfinished(fut_job)  # running -> interrupted, items back to pending

    # -- runner ----------------------------------------------------------------
    def in_flight(self) -> dict[str, list[int]]:
        """Job id -> indices of its items queued in or running on the pool."""
        with self._lock:
            return {j: list(f) for j, f in self._active.items()}

    def _capacity(self) -> int:
        with self._lock:
            busy = sum(len(f) for f in self._active.values())
        return self.pool.workers + 1 - busy

    def _fill(self) -> None:
        """Claim and submit pending items while the pool has room; finish jobs with nothing left."""
        with self._lock:
            jobs = list(self._active)
        for job_id in jobs:
            room = self._capacity()
            rec = self.store.get_job(job_id)
            if rec is None or rec.status in ("done", "cancelled", "failed"):
                with self._lock:
                    self._active.pop(job_id, None)
                continue
            claimed = self.store.claim_items(job_id, room, self.owner, self.lease_s) if room > 0 else []
            if claimed and rec.status != "running":
                self.store.set_status(job_id, "running")
            for item in claimed:
                self._submit_item(rec, item.idx, item.payload)
            with self._lock:
                idle = not self._active.get(job_id)
            if idle and not claimed and room > 0:
                self._maybe_finish(job_id)
            if room - len(claimed) <= 0:
                break

    def _submit_item(self, rec: JobRecord, idx: int, payload: Any) -> None:
        limit = rec.time_limit_s if rec.time_limit_s is not None else self.time_limit_s
        try:
            fut = self.pool.submit(rec.task, payload, timeout=limit, priority=1, tag=(rec.id, idx))
        except PoolClosed:
            return  # shutting down: the item stays running in the store and is re-queued on resume
        with self._lock:
            jobs = self._active.get(rec.id)
            if jobs is None:  # cancelled meanwhile
                self.pool.cancel(fut)
                return
            jobs[idx] = fut
        fut.add_done_callback(lambda f, j=rec.id, i=idx: self._events.put(("done", j, i, f)))

    def _maybe_finish(self, job_id: str) -> None:
        counts = self.store.count_items(job_id)
        if counts.get("pending", 0) == 0 and counts.get("running", 0) == 0:
            rec = self.store.get_job(job_id)
            if rec is not None and rec.status not in ("done", "cancelled", "failed"):
                if rec.total > 0 and counts.get(FAILED, 0) == rec.total:
                    self.store.set_status(job_id, "failed", error="every item failed; see the results for why")
                else:
                    self.store.set_status(job_id, "done")
            with self._lock:
                self._active.pop(job_id, None)

    @staticmethod
    def _outcome(fut: Future) -> tuple[str, str, Optional[float], Any]:
        exc = fut.exception()
        if exc is None:
            r = fut.result()
            if not isinstance(r, Mapping) or not isinstance(r.get("status"), str):
                return FAILED, f"the task returned {type(r).__name__}, not a mapping with a status", None, None
            t_stop = r.get("t_stop")
            return (r["status"], str(r.get("message") or ""),
                    float(t_stop) if isinstance(t_stop, (int, float)) else None, r.get("metrics"))
        if isinstance(exc, TimeLimitExceeded):
            return FAILED, f"time limit: {exc}", None, None
        if isinstance(exc, WorkerCrashed):
            return FAILED, str(exc), None, None
        if isinstance(exc, TaskError):
            return FAILED, f"error: {exc}", None, None
        return FAILED, f"{type(exc).__name__}: {exc}", None, None

    def _forget(self, job_id: str, idx: int, fut: Future) -> None:
        with self._lock:
            futures = self._active.get(job_id)
            if futures is not None and futures.get(idx) is fut:
                del futures[idx]

    def _record(self, job_id: str, idx: int, fut: Future, delay: float = 0.0) -> None:
        """Write an item's outcome; the item stays in flight (its lease renewed) until the write succeeds.

        A write the database refuses is tried again after :attr:`RECORD_RETRY_S`, then after twice the
        previous wait each time, up to :attr:`RECORD_RETRY_MAX_S` (``delay`` is the wait that led to this
        attempt); every refusal is logged once, with its reason. The result is kept until it is written.
        """
        with self._lock:
            futures = self._active.get(job_id)
            if futures is None or futures.get(idx) is not fut:
                return  # cancelled job, or a stale future
        if fut.cancelled() or isinstance(fut.exception(), PoolClosed):
            self._forget(job_id, idx, fut)
            return
        try:
            rec = self._write(job_id, idx, fut)
        except Exception as exc:  # noqa: BLE001 -- the database refused: keep the result and write it again later
            delay = min(self.RECORD_RETRY_MAX_S, max(self.RECORD_RETRY_S, 2.0 * delay))
            log.warning("job runner: recording item %s of job %s failed (%s); trying again in %g s", idx, job_id,
                        _reason(exc), delay)
            self._retries.append((time.monotonic() + delay, delay, job_id, idx, fut))
            return
        self._forget(job_id, idx, fut)
        if rec is not None and rec.done >= rec.total:
            self._maybe_finish(job_id)

    def _write(self, job_id: str, idx: int, fut: Future) -> Optional[JobRecord]:
        """Store the outcome of a finished future: the job's record, None if nothing was counted (the item
        went back to pending after losing its worker, or already had a result)."""
        status, message, t_stop, metrics = self._outcome(fut)
        if isinstance(fut.exception(), WorkerCrashed):
            failure = self._lost_worker(job_id, idx, message)
            if failure is None:
                return None
            message = failure
        if status in ("pending", "running"):
            status, message = FAILED, f"the task returned the non-final status {status!r}"
        return self.store.finish_item(job_id, idx, status, message, t_stop, metrics)

    def _lost_worker(self, job_id: str, idx: int, why: str) -> Optional[str]:
        """An item whose worker process died: None when it is to run again (a kind of
        :attr:`RETRY_LOST_WORKER_KINDS` with claims left: back to pending), else the message to fail it with."""
        job, item = self.store.get_job(job_id), self.store.item(job_id, idx)
        if job is None or item is None or job.kind not in self.RETRY_LOST_WORKER_KINDS:
            return why
        if item.attempts >= self.max_attempts:
            return f"{why}; its worker was lost {item.attempts} times, not tried again"
        if self.store.release_item(job_id, idx, self.owner):
            log.warning("job runner: item %s of job %s lost its worker (%s); queued again for attempt %d of %d",
                        idx, job_id, why, item.attempts + 1, self.max_attempts)
        # else it is no longer ours (its lease expired and it was swept): whoever holds it now runs it
        return None

    def _lease_work(self) -> None:
        """Every third of the lease: renew the leases of the items in flight, and sweep expired ones."""
        now = time.monotonic()
        if now < self._next_lease_work:
            return
        self._next_lease_work = now + self.lease_s / 3.0
        with self._lock:
            keys = [(j, i) for j, futures in self._active.items() for i in futures]
        try:
            self.store.renew_leases(self.owner, keys, self.lease_s)
            self._complaints.ok("renewing leases")
        except Exception as exc:  # noqa: BLE001
            self._complaints.failed("renewing leases", exc)
        try:
            requeued, failed = self.store.sweep_expired(self.BACKEND, self.max_attempts)
            self._complaints.ok("sweeping expired leases")
        except Exception as exc:  # noqa: BLE001
            self._complaints.failed("sweeping expired leases", exc)
            return
        if requeued or failed:
            log.info("job runner: %d item(s) with an expired lease re-queued, %d failed", len(requeued),
                     len(failed))
        for job_id in sorted({j for j, _ in requeued + failed}):
            rec = self.store.get_job(job_id)
            if rec is None or rec.status in ("done", "cancelled", "failed"):
                continue
            with self._lock:  # a job whose runner died: this executor takes it over
                self._active.setdefault(job_id, {})
            if any(j == job_id for j, _ in failed):
                with self._lock:
                    idle = not self._active.get(job_id)
                if idle:
                    self._maybe_finish(job_id)

    def _retry_records(self) -> None:
        now = time.monotonic()
        due = [r for r in self._retries if r[0] <= now]
        if not due:
            return
        self._retries = [r for r in self._retries if r[0] > now]
        for _, delay, job_id, idx, fut in due:
            try:
                self._record(job_id, idx, fut, delay)  # a refusal puts it back with twice the wait
            except Exception:  # e.g. closing the job failed after the write: the other writes must still run
                log.exception("job runner: recording item %s of job %s failed", idx, job_id)

    def _run(self) -> None:
        while not self._stop.is_set():
            for what, step in (("recording", self._retry_records), ("lease upkeep", self._lease_work),
                               ("scheduling", self._fill)):
                try:
                    step()
                    self._complaints.ok(what)
                except Exception as exc:  # noqa: BLE001 -- a database hiccup must not kill the runner
                    self._complaints.failed(what, exc)
            try:
                ev = self._events.get(timeout=0.5)
            except queue.Empty:
                continue
            batch = [ev]
            while True:
                try:
                    batch.append(self._events.get_nowait())
                except queue.Empty:
                    break
            for ev in batch:
                if ev[0] != "done" or self._stop.is_set():
                    continue
                _, job_id, idx, fut = ev
                try:
                    self._record(job_id, idx, fut)
                except Exception:
                    log.exception("job runner: recording item %s of job %s failed", idx, job_id)


class _Complaints:
    """Log a failing step once, with its reason, when it starts failing or its reason changes, and once when
    it works again: a database outage must not print a traceback every half second."""

    def __init__(self) -> None:
        self._failing: dict[str, str] = {}

    def failed(self, what: str, exc: BaseException) -> None:
        reason = _reason(exc)
        if self._failing.get(what) != reason:
            self._failing[what] = reason
            log.warning("job runner: %s failed (%s); trying again", what, reason,
                        exc_info=not isinstance(exc, OSError) and "sqlalchemy" not in type(exc).__module__)

    def ok(self, what: str) -> None:
        if self._failing.pop(what, None) is not None:
            log.warning("job runner: %s works again", what)


def _reason(exc: BaseException) -> str:
    """The first line of a database error (SQLAlchemy's own text goes on with the statement and its values)."""
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip().splitlines()
    return f"{type(orig).__name__}: {text[0][:300]}" if text else type(orig).__name__
