"""Fault tests of the Celery backend: a worker killed with SIGKILL in the middle of a batch loses nothing, and
an item that outlives its hard time limit is killed, tried again and then failed, without stopping the batch.

A real Celery worker on the Redis broker and the PostgreSQL store (as tests/test_celery_backend.py, whose
fixtures and skip rules this reuses) grades 12 submissions with 5 s leases; once a few are done it is
killed with SIGKILL (its whole process group: the main process and its pool process) while grading one,
and a new worker is started. The killed worker's item must go back to pending when its lease expires
(swept by the new worker: no producer-side help) and be graded again; the job must end within 3 minutes
with every item stored exactly once and the same reports as an undisturbed grading.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import pytest

from app.course.batch import GRADED, batch_results, submit_batch, wait
from app.grading import grade
from app.store import Store
from test_api_support import wait_until
from test_batch import EX, comparable, make_entries
from test_celery_backend import ROOT, _redis_or_skip, database  # noqa: F401  (database: a fixture)

LEASE_S = 5.0
N = 12


class Worker:
    """One Celery worker process (one pool process) on a private queue, in its own process group."""

    def __init__(self, name: str, broker: str, queue: str, db: tuple[str, str | None], log, **extra: str):
        env = dict(os.environ, LAB_CELERY_BROKER_URL=broker, LAB_CELERY_QUEUE=queue, LAB_DATABASE_URL=db[0],
                   LAB_LEASE_S=str(LEASE_S), PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), str(ROOT)]))
        env.update(extra)
        env.pop("LAB_DATABASE_SCHEMA", None)
        if db[1]:
            env["LAB_DATABASE_SCHEMA"] = db[1]
        self.name, self.log = name, log
        cmd = [sys.executable, "-m", "celery", "-A", "app.jobs.celery_executor:celery_app", "worker",
               "--pool", "prefork", "--concurrency", "1", "--queues", queue, "--hostname", name,
               "--without-gossip", "--without-mingle", "--loglevel", "INFO"]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def wait_ready(self, app, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, f"the worker exited:\n{self.log.read_text()[-3000:]}"
            if any(self.name in r for r in app.control.ping(destination=[self.name], timeout=1.0)):
                return
        pytest.fail(f"worker {self.name} did not answer within {timeout:g} s:\n{self.log.read_text()[-2000:]}")

    def kill(self) -> None:
        """SIGKILL to the whole process group (the main process and its pool process)."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
                return
            except subprocess.TimeoutExpired:
                pass
        self.kill()


def _forget_queue(broker: str, queue: str) -> None:
    """Remove the private queue from Redis, with the killed worker's unacknowledged messages."""
    import redis

    r = redis.Redis.from_url(broker)
    try:
        r.delete(queue, f"_kombu.binding.{queue}", f"_kombu.binding_permanent.{queue}")
        for tag, value in r.hgetall("unacked").items():
            try:
                if json.loads(value)[2] == queue:
                    r.hdel("unacked", tag)
                    r.zrem("unacked_index", tag)
            except (ValueError, IndexError, TypeError):
                continue
    finally:
        r.close()


def test_a_worker_killed_mid_batch_loses_nothing(database, tmp_path):  # noqa: F811
    from app.jobs.celery_executor import CeleryJobExecutor, make_celery_app

    broker = _redis_or_skip()
    queue = f"lab-test-faults-{uuid.uuid4().hex[:10]}"
    app = make_celery_app(broker, queue)
    store = Store(*database)
    store.create_all()
    entries = make_entries(N)
    workers: list[Worker] = []
    t0 = time.monotonic()
    try:
        workers.append(Worker(f"lab-fault-a-{queue}@localhost", broker, queue, database, tmp_path / "a.log"))
        workers[0].wait_ready(app)
        executor = CeleryJobExecutor(store, app=app, queue=queue)  # not started: the workers sweep alone
        job_id = submit_batch(executor, entries, label="faults")

        def mid_batch() -> bool:
            counts = store.count_items(job_id)
            return counts.get(GRADED, 0) >= 2 and counts.get("running", 0) == 1

        wait_until(mid_batch, timeout=120, what="the first worker grading mid-batch")
        workers[0].kill()
        t_kill = time.monotonic()
        lost = [it.idx for it in store.items(job_id) if it.status == "running"]
        assert len(lost) == 1, store.count_items(job_id)
        assert store.get_job(job_id).done < N

        workers.append(Worker(f"lab-fault-b-{queue}@localhost", broker, queue, database, tmp_path / "b.log"))
        workers[1].wait_ready(app)
        final = wait(executor, job_id, timeout=180, poll=0.2)
        t_end = time.monotonic()
    finally:
        for w in workers:
            w.stop()
        _forget_queue(broker, queue)
    items = store.items(job_id)
    results = batch_results(store, job_id)
    store.close()
    print(f"\nkilled after {t_kill - t0:.1f} s, job ended {t_end - t_kill:.1f} s after the kill")
    assert final.status == "done" and final.done == N and final.failed == 0, final
    # every item stored exactly once: one terminal row each, and the job counted each once
    assert [it.status for it in items] == [GRADED] * N
    assert all(it.lease_owner is None and it.lease_expires is None for it in items)
    assert items[lost[0]].attempts == 2, items[lost[0]]  # the killed worker's item, graded again once
    assert sorted(it.attempts for it in items) == [1] * (N - 1) + [2]
    # the same reports as an undisturbed grading of each file
    expected = {}
    for e, (entry, report, status, _) in zip(entries, results):
        assert status == GRADED and entry["student_id"] == e.student_id
        if e.source not in expected:
            expected[e.source] = comparable(grade(EX, e.source).to_dict())
        assert comparable(report) == expected[e.source], e.student_id
    assert "lease expired: re-sent 1 item(s)" in (tmp_path / "b.log").read_text()


def test_an_item_past_its_hard_time_limit_is_killed_retried_and_failed(database, tmp_path, monkeypatch):  # noqa: F811
    """An item that ignores the soft limit (the exception) is killed at the hard limit; its lease expires, it is
    sent again, killed again, and after LAB_LEASE_MAX_ATTEMPTS losses it is failed with the reason. The other
    items of the batch are done by the same worker, and the job ends."""
    from app.jobs.celery_executor import CeleryJobExecutor, make_celery_app
    from app.jobs.executor import JobSpec

    broker = _redis_or_skip()
    queue = f"lab-test-hard-{uuid.uuid4().hex[:10]}"
    limits = {"LAB_CELERY_HARD_LIMIT_MARGIN_S": "1", "LAB_LEASE_MAX_ATTEMPTS": "2", "LAB_LEASE_S": str(LEASE_S)}
    for k, v in limits.items():
        monkeypatch.setenv(k, v)
    app = make_celery_app(broker, queue)
    store = Store(*database)
    store.create_all()
    worker = Worker(f"lab-hard-{queue}@localhost", broker, queue, database, tmp_path / "w.log", **limits)
    try:
        worker.wait_ready(app)
        executor = CeleryJobExecutor(store, app=app, queue=queue, time_limit_s=1.0)
        executor.start()  # its sweeper re-sends what the hard limit killed
        try:
            items = [({"n": i}, {"seconds": s}) for i, s in enumerate([0.0, 600.0, 0.0])]
            job_id = executor.submit(JobSpec("test", "stubborn_tasks:ignore_the_soft_limit", items))
            final = wait(executor, job_id, timeout=120, poll=0.2)
        finally:
            executor.shutdown()
        rows = store.items(job_id)
        log = (tmp_path / "w.log").read_text()
    finally:
        worker.stop()
        _forget_queue(broker, queue)
        store.close()
    assert final.status == "done" and final.done == 3 and final.failed == 1, final
    assert [r.status for r in rows] == ["done", "failed", "done"], [(r.status, r.message) for r in rows]
    stuck = rows[1]
    assert stuck.attempts == 2 and "lost 2 times" in stuck.message, (stuck.attempts, stuck.message)
    assert "Hard time limit (2.0s) exceeded" in log or "TimeLimitExceeded" in log, log[-3000:]
