"""Job machinery: batches of simulation runs in worker processes, state kept in the database.

* :mod:`app.jobs.pool` -- :class:`LocalProcessPool`, worker processes with per-task
  time limits, cancellation and crash isolation;
* :mod:`app.jobs.executor` -- the :class:`JobExecutor` protocol and :class:`LocalJobExecutor`;
* :mod:`app.jobs.sweep` -- expanding a sweep request into validated scenarios;
* :mod:`app.jobs.tasks` -- the functions the workers run.
"""

from app.jobs.executor import JobExecutor, JobProgress, JobSpec, LocalJobExecutor
from app.jobs.pool import LocalProcessPool, PoolClosed, TaskError, TimeLimitExceeded, WorkerCrashed

__all__ = ["JobExecutor", "JobProgress", "JobSpec", "LocalJobExecutor", "LocalProcessPool", "PoolClosed",
           "TaskError", "TimeLimitExceeded", "WorkerCrashed"]


def __getattr__(name: str):
    # The Celery backend is imported on first use only: the local pool must not pay for (or need) Celery.
    if name == "CeleryJobExecutor":
        from app.jobs.celery_executor import CeleryJobExecutor

        return CeleryJobExecutor
    raise AttributeError(f"module 'app.jobs' has no attribute {name!r}")
