"""A :class:`~app.jobs.JobExecutor` on Celery: job items run by Celery workers on any number of machines.

The store (SQLite for one machine, PostgreSQL for several) stays the one
source of truth, exactly as with :class:`~app.jobs.LocalJobExecutor`: the
producer (the web server or the CLI) records the job and its items, then
sends one small Celery message ``(job_id, idx)`` per item to a Redis queue.
A worker that receives a message

1. claims the item in the store (``pending``, or ``running`` under an
   expired lease, -> ``running`` with a lease of LAB_LEASE_S, atomically; a
   message whose item is not claimable -- cancelled, done, or held by a live
   worker, e.g. a duplicate message -- does nothing),
2. runs the job's task function (``"module:function"``) on the item's
   payload, read from the store, renewing the lease every third of its
   length (:class:`app.jobs.leases.Heartbeat`), and
3. records the outcome with :meth:`Store.finish_item` (once per item) and
   closes the job when it was the last item.

So progress, cancellation and results work from any machine that reaches
the database, and the same grades come out as with the local pool (the
same task function runs on the same payload).

Loss-free delivery: messages are acknowledged late, after the item is
recorded (``task_acks_late``), rejected and requeued when the worker process
is lost (``task_reject_on_worker_lost``), taken one at a time per worker
process (``worker_prefetch_multiplier = 1``), and a message taken by a worker
that died is delivered again after LAB_CELERY_VISIBILITY_TIMEOUT_S (Redis's
``visibility_timeout``, above the longest hard time limit rather than
Redis's default hour). Independently of the broker, an item whose worker was
killed has its lease expire: a sweep (every third of LAB_LEASE_S, in every
worker's main process and in the producer once :meth:`CeleryJobExecutor.start`
ran) puts it back to pending and sends its message again, once whoever
sweeps; an item whose worker was lost LAB_LEASE_MAX_ATTEMPTS times fails.

Configuration: LAB_CELERY_BROKER_URL, LAB_CELERY_QUEUE, LAB_DATABASE_URL and
LAB_DATABASE_SCHEMA, read by the producer and the workers alike
(docs/settings.md).

Start a worker with::

    celery -A app.jobs.celery_executor:celery_app worker --pool prefork --concurrency 2

Differences from the local pool: a cancelled job's running items finish
their current work in the worker (their results are then ignored), and
:meth:`CeleryJobExecutor.shutdown` stops only the producer -- workers keep
working on the queue. An item whose worker process was killed by the hard
time limit is taken again once its lease expires (and fails after
LAB_LEASE_MAX_ATTEMPTS such losses).
"""

from __future__ import annotations

import logging
import os
import threading
from typing import Any, Mapping, Optional

from celery import Celery
from celery import signals
from celery.exceptions import SoftTimeLimitExceeded

from app.jobs.executor import JobProgress, JobSpec
from app.jobs.leases import Heartbeat, Periodic, lease_settings, owner_id
from app.jobs.pool import resolve_task
from app.store import FAILED, PENDING, RUNNING, ItemRecord, Store

__all__ = ["CeleryJobExecutor", "BrokerUnavailable", "celery_app", "make_celery_app", "run_item", "claim_item", "RUN_ITEM",
           "DEFAULT_BROKER_URL", "DEFAULT_QUEUE"]

log = logging.getLogger(__name__)

DEFAULT_BROKER_URL = "redis://127.0.0.1:6379/0"
DEFAULT_QUEUE = "lab-jobs"
#: Celery's name of the task that runs one job item.
RUN_ITEM = "lab.run_item"
#: The backend name jobs sent to Celery are recorded with (``jobs.backend``).
BACKEND = "celery"


class BrokerUnavailable(RuntimeError):
    """The items could not be sent to the broker (the job is recorded as failed, with the reason)."""


def make_celery_app(broker_url: str | None = None, queue: str | None = None) -> Celery:
    """A Celery application configured for job items (broker and queue default to the environment)."""
    from app.settings import Settings

    s = Settings()
    app = Celery("lab", broker=broker_url or s.celery_broker_url, set_as_current=False)
    app.conf.update(
        task_default_queue=queue or s.celery_queue,
        task_serializer="json", accept_content=["json"],
        task_ignore_result=True,  # results go to the store, not to a Celery result backend
        # Loss-free delivery (Celery's "Should I use retry or acks_late?" and Redis "visibility timeout"):
        # acknowledge after the item is recorded, requeue when the worker process is lost, one message at a
        # time per process, and redeliver an unacknowledged message after a timeout matched to the grading
        # time limits (not Redis's default of one hour). Leases (app.jobs.leases) catch what this misses.
        task_acks_late=True, task_reject_on_worker_lost=True, worker_prefetch_multiplier=1,
        broker_transport_options={"visibility_timeout": s.celery_visibility_timeout_s},
        worker_cancel_long_running_tasks_on_connection_loss=True,
        broker_connection_retry_on_startup=True,
        # Sending: a few quick retries, then fail (a web request must not hang on a dead broker).
        broker_connection_timeout=3.0,
        task_publish_retry_policy={"max_retries": 2, "interval_start": 0.2, "interval_step": 0.5,
                                   "interval_max": 1.0},
        worker_hijack_root_logger=False,
    )
    return app


#: The application the workers run (``celery -A app.jobs.celery_executor:celery_app worker``).
celery_app = make_celery_app()

_store_lock = threading.Lock()
_stores: dict[tuple[int, str, Optional[str]], Store] = {}


def _worker_store() -> Store:
    """The store of this worker process, from LAB_DATABASE_URL / LAB_DATABASE_SCHEMA (one per process)."""
    from app.settings import Settings

    s = Settings()
    key = (os.getpid(), s.database_url, s.database_schema)  # a forked child must not share the parent's engine
    with _store_lock:
        if key not in _stores:
            _stores[key] = Store(s.database_url, s.database_schema)
        return _stores[key]


_owner_lock = threading.Lock()
_owners: dict[int, str] = {}


def _owner() -> str:
    """This process's lease owner id (a forked pool process gets its own)."""
    with _owner_lock:
        return _owners.setdefault(os.getpid(), owner_id("celery"))


def claim_item(store: Store, job_id: str, idx: int, lease_s: float | None = None,
               owner: str | None = None) -> ItemRecord | None:
    """Claim one item with a lease (pending, or running under an expired lease -> running); the item, or
    None if it is not claimable (done, cancelled, or a live worker holds it)."""
    if lease_s is None:
        lease_s = lease_settings()[0]
    return store.claim_item(job_id, idx, owner or _owner(), lease_s)


def _outcome(result: Any) -> tuple[str, str, Optional[float], Any]:
    """(status, message, t_stop, metrics) from a task's return value, as the local executor reads it."""
    if not isinstance(result, Mapping) or not isinstance(result.get("status"), str):
        return FAILED, f"the task returned {type(result).__name__}, not a mapping with a status", None, None
    status = result["status"]
    if status in (PENDING, RUNNING):
        return FAILED, f"the task returned the non-final status {status!r}", None, None
    t_stop = result.get("t_stop")
    return (status, str(result.get("message") or ""),
            float(t_stop) if isinstance(t_stop, (int, float)) else None, result.get("metrics"))


def _maybe_finish(store: Store, job_id: str) -> None:
    counts = store.count_items(job_id)
    if counts.get(PENDING, 0) or counts.get(RUNNING, 0):
        return
    rec = store.get_job(job_id)
    if rec is None or rec.status in ("done", "cancelled", "failed"):
        return
    if rec.total > 0 and counts.get(FAILED, 0) == rec.total:
        store.set_status(job_id, "failed", error="every item failed; see the results for why")
    else:
        store.set_status(job_id, "done")


def execute_item(store: Store, job_id: str, idx: int, lease_s: float | None = None,
                 owner: str | None = None) -> str:
    """Claim, run and record one item (what a worker does with one message); what happened, for logs.

    The lease is renewed every ``lease_s / 3`` while the task runs; the result is stored unless the item
    already has one (e.g. from a worker that took it over after this one's lease expired).
    """
    job = store.get_job(job_id)
    if job is None:
        return "unknown job"
    if job.status in ("done", "cancelled", "failed"):
        return f"job {job.status}"
    if lease_s is None:
        lease_s = lease_settings()[0]
    owner = owner or _owner()
    item = claim_item(store, job_id, idx, lease_s, owner)
    if item is None:
        return "not claimable"
    if job.status != "running":
        store.set_status(job_id, "running")
    with Heartbeat(store, owner, [(job_id, idx)], lease_s):
        try:
            status, message, t_stop, metrics = _outcome(resolve_task(job.task)(item.payload))
        except SoftTimeLimitExceeded:
            status, message, t_stop, metrics = FAILED, "time limit exceeded", None, None
        except Exception as exc:  # noqa: BLE001 -- reported in the item, as the local pool does
            status, message, t_stop, metrics = FAILED, f"error: {type(exc).__name__}: {exc}", None, None
    rec = store.finish_item(job_id, idx, status, message, t_stop, metrics)
    if rec is not None and rec.done >= rec.total:
        _maybe_finish(store, job_id)
    return status


@celery_app.task(name=RUN_ITEM)
def run_item(job_id: str, idx: int) -> str:
    """Celery task: run item ``idx`` of job ``job_id`` against the worker's store."""
    return execute_item(_worker_store(), job_id, idx)


def hard_limit_margin_s() -> float:
    """Seconds between an item's soft time limit (an exception in the task) and its hard one (the pool process
    is killed): LAB_CELERY_HARD_LIMIT_MARGIN_S."""
    from app.settings import Settings

    return Settings().celery_hard_limit_margin_s


def _limit_options(queue: str, limit: Optional[float]) -> dict[str, Any]:
    """``send_task`` options for an item with wall-clock limit ``limit`` (soft; the hard one comes later)."""
    opts: dict[str, Any] = {"queue": queue}
    if limit is not None:
        opts.update(soft_time_limit=limit, time_limit=limit + hard_limit_margin_s())
    return opts


def _send_items(app: Celery, queue: str, store: Store, keys: list[tuple[str, int]],
                default_limit: Optional[float] = None) -> list[str]:
    """Send one message per (job id, index), with the job's time limits; the task ids."""
    ids = []
    limits: dict[str, Optional[float]] = {}
    with app.producer_or_acquire() as producer:
        for job_id, idx in keys:
            if job_id not in limits:
                job = store.get_job(job_id)
                limits[job_id] = job.time_limit_s if job is not None and job.time_limit_s is not None \
                    else default_limit
            opts = _limit_options(queue, limits[job_id])
            ids.append(app.send_task(RUN_ITEM, args=[job_id, idx], producer=producer, **opts).id)
    return ids


class LeaseSweeper:
    """Re-queue and re-send the Celery items whose lease expired (their worker died); see :mod:`app.jobs.leases`.

    Any number of sweepers (the producer, every worker) may run against one store: each expired item is
    taken by one of them (a conditional UPDATE), which sends its message again. Items whose message could
    not be sent (the broker was down) are sent again at the next sweep.
    """

    def __init__(self, store: Store, app: Celery, queue: str, lease_s: float | None = None,
                 max_attempts: int | None = None, default_limit: Optional[float] = None):
        d_lease, d_attempts = lease_settings()
        self.store, self.app, self.queue = store, app, queue
        self.lease_s = lease_s if lease_s is not None else d_lease
        self.max_attempts = max_attempts if max_attempts is not None else d_attempts
        self.default_limit = default_limit
        self._unsent: list[tuple[str, int]] = []
        self._lock = threading.Lock()
        self._periodic: Periodic | None = None

    def sweep(self) -> list[tuple[str, int]]:
        """One sweep; the (job id, index) items re-sent."""
        requeued, failed = self.store.sweep_expired(BACKEND, self.max_attempts)
        for job_id in sorted({j for j, _ in failed}):
            _maybe_finish(self.store, job_id)
        with self._lock:
            todo, self._unsent = self._unsent + requeued, []
        if not todo:
            return []
        # Only what is still pending (an unsent item may have been finished by a late result since).
        todo = [(j, i) for j, i in todo if (it := self.store.item(j, i)) is not None and it.status == PENDING]
        try:
            _send_items(self.app, self.queue, self.store, todo, self.default_limit)
        except Exception:  # noqa: BLE001 -- the broker is down: try again at the next sweep
            log.warning("could not re-send %d item(s) whose lease expired; retrying", len(todo), exc_info=True)
            with self._lock:
                self._unsent.extend(todo)
            return []
        log.info("lease expired: re-sent %d item(s): %s", len(todo),
                 ", ".join(f"{j}#{i}" for j, i in todo[:20]))
        return todo

    def start(self) -> "LeaseSweeper":
        if self._periodic is None:
            self._periodic = Periodic(self.sweep, self.lease_s / 3.0, "lab-lease-sweeper").start()
        return self

    def stop(self) -> None:
        if self._periodic is not None:
            self._periodic.stop()
            self._periodic = None


_worker_sweeper: LeaseSweeper | None = None


@signals.worker_ready.connect
def _start_worker_sweeper(sender: Any = None, **_: Any) -> None:
    """Every worker's main process sweeps expired leases too, so a restarted worker recovers the items of
    the one that was killed even when no producer is running."""
    global _worker_sweeper
    app = getattr(sender, "app", None) or celery_app
    if _worker_sweeper is None:
        _worker_sweeper = LeaseSweeper(_worker_store(), app, app.conf.task_default_queue).start()


@signals.worker_shutdown.connect
def _stop_worker_sweeper(**_: Any) -> None:
    global _worker_sweeper
    if _worker_sweeper is not None:
        _worker_sweeper.stop()
        _worker_sweeper = None


class CeleryJobExecutor:
    """:class:`~app.jobs.JobExecutor` whose items run on Celery workers.

    Parameters
    ----------
    store
        Where jobs live; the workers must be configured with the same database
        (LAB_DATABASE_URL, LAB_DATABASE_SCHEMA).
    app
        The Celery application used to send messages (default :data:`celery_app`).
    queue
        Queue the items go to (default: the application's default queue).
    time_limit_s
        Default wall-clock limit per item (soft limit; the hard one is LAB_CELERY_HARD_LIMIT_MARGIN_S later).
    """

    def __init__(self, store: Store, app: Celery | None = None, queue: str | None = None,
                 time_limit_s: float | None = None):
        self.store = store
        self.app = app or celery_app
        self.queue = queue or self.app.conf.task_default_queue
        self.time_limit_s = time_limit_s
        self._lock = threading.Lock()
        self._task_ids: dict[str, list[str]] = {}
        self.sweeper = LeaseSweeper(store, self.app, self.queue, default_limit=time_limit_s)

    def start(self) -> None:
        """Start sweeping expired leases (the workers are separate processes, ``celery ... worker``)."""
        self.sweeper.start()

    def _send(self, job_id: str, indices: list[int], limit: Optional[float]) -> None:
        vt = (self.app.conf.broker_transport_options or {}).get("visibility_timeout")
        opts = _limit_options(self.queue, limit)
        if "time_limit" in opts and vt is not None and opts["time_limit"] >= vt:
            log.warning("job %s: the items' hard time limit (%.0f s) is not below the broker's visibility "
                        "timeout (%.0f s, LAB_CELERY_VISIBILITY_TIMEOUT_S): their messages may be delivered "
                        "twice (graded twice, stored once)", job_id, opts["time_limit"], vt)
        ids = []
        with self.app.producer_or_acquire() as producer:
            for idx in indices:
                ids.append(self.app.send_task(RUN_ITEM, args=[job_id, idx], producer=producer, **opts).id)
        with self._lock:
            self._task_ids.setdefault(job_id, []).extend(ids)

    def submit(self, spec: JobSpec) -> str:
        limit = spec.time_limit_s if spec.time_limit_s is not None else self.time_limit_s
        job_id = self.store.create_job(spec.kind, spec.task, list(spec.items), spec.spec, limit, backend=BACKEND)
        if not spec.items:
            self.store.set_status(job_id, "done")
            return job_id
        try:
            self._send(job_id, list(range(len(spec.items))), limit)
        except Exception as exc:  # the broker is down: the job must not sit "queued" for ever
            self.store.set_status(job_id, "failed", error=f"could not queue the items: {exc}")
            raise BrokerUnavailable(f"the Celery broker is unreachable ({type(exc).__name__}: {exc}); "
                                    "the job was not queued") from exc
        return job_id

    def progress(self, job_id: str) -> Optional[JobProgress]:
        rec = self.store.get_job(job_id)
        return JobProgress.from_record(rec) if rec is not None else None

    def cancel(self, job_id: str) -> bool:
        """Cancel in the store (workers then skip the job's messages) and revoke the queued messages."""
        if not self.store.cancel_job(job_id):
            return False
        with self._lock:
            ids = self._task_ids.pop(job_id, [])
        if ids:
            try:
                self.app.control.revoke(ids)  # best effort: the store already makes them no-ops
            except Exception:  # noqa: BLE001
                log.warning("could not revoke the messages of job %s", job_id, exc_info=True)
        return True

    def resume(self) -> list[str]:
        """Re-queue and re-send the unfinished items of every active Celery job (or job without a backend).

        Not needed after a worker died (the leases take care of that): for a producer restarted after the
        broker lost its messages, or jobs queued before leases existed.

        Call it when no worker is still running those items (after the
        workers were restarted too); an item re-sent while a worker still
        has it is graded twice but recorded once.
        """
        ids = []
        # Celery's jobs, and those recorded without a backend (before jobs had one); never the local pool's.
        for job in [j for j in self.store.active_jobs() if j.backend in (None, BACKEND)]:
            self.store.requeue_unfinished(job.id)
            pending = [it.idx for it in self.store.items(job.id) if it.status == PENDING]
            if pending:
                self._send(job.id, pending, job.time_limit_s if job.time_limit_s is not None else self.time_limit_s)
            else:
                _maybe_finish(self.store, job.id)
            ids.append(job.id)
        if ids:
            log.info("re-sent the unfinished items of %d job(s): %s", len(ids), ", ".join(ids))
        return ids

    def _limit(self, job_id: str) -> Optional[float]:
        job = self.store.get_job(job_id)
        return job.time_limit_s if job is not None and job.time_limit_s is not None else self.time_limit_s

    def retry(self, job_id: str, indices: list[int] | None = None) -> list[int] | None:
        """Put the job's failed items (or those of ``indices`` that failed) back to pending and send their
        messages again; their indices, ``[]`` if none had failed, None for an unknown job.

        Raises ValueError for a cancelled job, :class:`BrokerUnavailable` when the messages could not be sent
        (the items stay pending: ``python -m app jobs resume JOB_ID`` sends them later)."""
        idxs = self.store.retry_items(job_id, indices)
        if idxs:
            try:
                self._send(job_id, idxs, self._limit(job_id))
            except Exception as exc:  # noqa: BLE001
                raise BrokerUnavailable(f"the Celery broker is unreachable ({type(exc).__name__}: {exc}); "
                                        f"{len(idxs)} item(s) are pending but not sent") from exc
        return idxs

    def resume_job(self, job_id: str) -> list[int]:
        """One job's recovery: sweep expired leases (re-sending those items), then send a message for each
        item still pending; the indices sent. A job with nothing left to run is closed.

        An item whose message is still queued is then sent twice: graded twice, stored once."""
        swept = {i for j, i in self.sweeper.sweep() if j == job_id}
        pending = [it.idx for it in self.store.items(job_id) if it.status == PENDING and it.idx not in swept]
        if pending:
            try:
                self._send(job_id, pending, self._limit(job_id))
            except Exception as exc:  # noqa: BLE001
                raise BrokerUnavailable(f"the Celery broker is unreachable ({type(exc).__name__}: {exc})") from exc
        counts = self.store.count_items(job_id)
        if not counts.get(PENDING, 0) and not counts.get(RUNNING, 0):
            _maybe_finish(self.store, job_id)
        return sorted(swept | set(pending))

    def shutdown(self) -> None:
        """Stop sending; the workers keep processing what is queued (they are not ours to stop)."""
        self.sweeper.stop()
        with self._lock:
            self._task_ids.clear()
