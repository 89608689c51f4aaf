"""The Celery backend of the job machinery: two worker processes grade the same batch as the local pool.

Needs the Redis broker at 127.0.0.1:6379 (LAB_TEST_REDIS_URL overrides it); unreachable
means skipped, except under CI=true, where it is a failure. The store is the PostgreSQL
server of tests/test_store.py (a fresh schema per test), the database several grading
machines would share; without PostgreSQL (and not under CI) a SQLite file stands in.
Each test run uses its own queue name, so parallel runs never take each other's messages.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from app.course.batch import GRADED, batch_results, submit_batch, wait
from app.jobs import JobExecutor, LocalJobExecutor, LocalProcessPool
from app.store import Store
from test_api_support import fresh_schema, postgres_url, wait_until
from test_batch import comparable, make_entries

ROOT = Path(__file__).resolve().parents[1]
REDIS_URL = os.environ.get("LAB_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")


def _redis_or_skip() -> str:
    import redis

    try:
        redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3).ping()
    except Exception as exc:  # noqa: BLE001
        reason = f"Redis is not reachable at {REDIS_URL} ({exc})"
        if os.environ.get("CI") == "true":
            pytest.fail(reason + " -- required under CI")
        pytest.skip(reason)
    return REDIS_URL


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    """(url, schema): a fresh PostgreSQL schema, or (outside CI, without PostgreSQL) a SQLite file."""
    url = postgres_url()
    if url is None:
        if os.environ.get("CI") == "true":
            pytest.fail("PostgreSQL is not reachable at 127.0.0.1:5432 -- required under CI")
        yield f"sqlite:///{tmp_path_factory.mktemp('celery')}/lab.db", None
        return
    with fresh_schema(url) as schema:
        yield url, schema


class Workers:
    """``count`` Celery worker processes (one pool process each) on a private queue."""

    def __init__(self, broker: str, queue: str, db: tuple[str, str | None], logdir: Path, count: int = 2):
        self.queue, self.broker = queue, broker
        self.names = [f"lab-test-{i}-{queue}@localhost" for i in range(count)]
        env = dict(os.environ, LAB_CELERY_BROKER_URL=broker, LAB_CELERY_QUEUE=queue, LAB_DATABASE_URL=db[0])
        env.pop("LAB_DATABASE_SCHEMA", None)
        if db[1]:
            env["LAB_DATABASE_SCHEMA"] = db[1]
        self.logs = [logdir / f"worker{i}.log" for i in range(count)]
        self.procs = []
        for name, log in zip(self.names, self.logs):
            cmd = [sys.executable, "-m", "celery", "-A", "app.jobs.celery_executor:celery_app", "worker",
                   "--pool", "prefork", "--concurrency", "1", "--queues", queue, "--hostname", name,
                   "--without-gossip", "--without-mingle", "--loglevel", "INFO"]
            self.procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log.open("w"),
                                               stderr=subprocess.STDOUT, start_new_session=True))

    def wait_ready(self, app, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for p, log in zip(self.procs, self.logs):
                assert p.poll() is None, f"a worker exited ({p.returncode}):\n{log.read_text()[-3000:]}"
            replies = app.control.ping(destination=self.names, timeout=1.0)
            if {n for r in replies for n in r} >= set(self.names):
                return
        pytest.fail("the Celery workers did not answer within "
                    f"{timeout:g} s:\n" + "\n".join(log.read_text()[-2000:] for log in self.logs))

    def stop(self) -> list[int | None]:
        """Warm shutdown (SIGTERM: finish the current task, then exit); kill what is left after 30 s."""
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes = []
        for p in self.procs:
            try:
                codes.append(p.wait(30))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)  # the worker's own process group: its pool process too
                p.wait(10)
                codes.append(None)
        self.forget()
        return codes

    def drained(self) -> bool:
        """Nothing of the private queue is left at the broker: no message waiting, and none delivered to a
        worker but not yet acknowledged (acks_late: a message is acknowledged once its task has returned)."""
        import json

        import redis

        r = redis.Redis.from_url(self.broker)
        try:
            return r.llen(self.queue) == 0 and all(json.loads(v)[2] != self.queue for v in r.hvals("unacked"))
        finally:
            r.close()

    def forget(self) -> None:
        """Remove the private queue's keys from Redis (the queue and kombu's bindings of it)."""
        import redis

        r = redis.Redis.from_url(self.broker)
        r.delete(self.queue, f"_kombu.binding.{self.queue}", f"_kombu.binding_permanent.{self.queue}")
        r.close()


@pytest.fixture(scope="module")
def cluster(database, tmp_path_factory):
    """Two worker processes on a private queue, against the module's database; stopped cleanly at the end."""
    from app.jobs.celery_executor import make_celery_app

    broker = _redis_or_skip()
    queue = f"lab-test-{uuid.uuid4().hex[:10]}"
    app = make_celery_app(broker, queue)
    store = Store(*database)
    store.create_all()
    workers = Workers(broker, queue, database, tmp_path_factory.mktemp("workers"))
    try:
        workers.wait_ready(app)
        yield store, app, workers
    finally:
        codes = workers.stop()
        store.close()
    assert codes == [0, 0], [log.read_text()[-2000:] for log in workers.logs]  # warm shutdown, exit status 0


def _task_counts(app, workers) -> dict[str, int]:
    stats = app.control.inspect(destination=workers.names, timeout=3.0).stats() or {}
    return {name: sum(s.get("total", {}).values()) for name, s in stats.items()}


def test_two_celery_workers_grade_like_the_local_pool(cluster):
    from app.jobs.celery_executor import CeleryJobExecutor

    store, app, workers = cluster
    entries = make_entries(60)
    executor = CeleryJobExecutor(store, app=app, queue=workers.queue)
    assert isinstance(executor, JobExecutor)
    before = _task_counts(app, workers)
    job_id = submit_batch(executor, entries, label="celery")
    seen = []
    final = wait(executor, job_id, timeout=300, poll=0.1, on_progress=lambda p: seen.append(p.done))
    after = _task_counts(app, workers)
    assert final.status == "done" and final.done == 60 and final.failed == 0, final
    assert seen == sorted(seen) and any(0 < d < 60 for d in seen)
    per_worker = {name: after[name] - before.get(name, 0) for name in workers.names}
    assert all(v >= 1 for v in per_worker.values()) and sum(per_worker.values()) == 60, per_worker
    celery_results = batch_results(store, job_id)

    # The same batch on the local pool, against the same store.
    pool = LocalProcessPool(2)
    local = LocalJobExecutor(store, pool)
    local.start()
    try:
        local_id = submit_batch(local, entries, label="local")
        assert wait(local, local_id, timeout=300, poll=0.1).status == "done"
    finally:
        local.shutdown()
        pool.shutdown()
    local_results = batch_results(store, local_id)
    assert len(celery_results) == len(local_results) == 60
    for e, (ce, cr, cs, _), (le, lr, ls, _) in zip(entries, celery_results, local_results):
        assert cs == ls == GRADED and ce["student_id"] == le["student_id"] == e.student_id
        assert comparable(cr) == comparable(lr), e.student_id  # every check: points, passed, message
    scores = sorted({r["score"] for _, r, _, _ in celery_results})
    assert scores[0] == 0.0 and len(scores) >= 3  # 0, partial and full marks
    items = store.items(job_id)
    assert all(it.attempts == 1 for it in items)  # each item graded once


def test_celery_cancel_and_resume(cluster):
    """Cancelled items are skipped by the workers; resume() re-sends what an interruption left."""
    from app.jobs.celery_executor import CeleryJobExecutor

    store, app, workers = cluster
    executor = CeleryJobExecutor(store, app=app, queue=workers.queue)
    cancelled = submit_batch(executor, make_entries(12))
    assert executor.cancel(cancelled) and not executor.cancel(cancelled)
    # An interrupted job: items left running by a producer that stopped (no message for them any more).
    entries = make_entries(6)
    interrupted = store.create_job("grading", "app.course.batch:grade_entry_task",
                                   [({"student_id": e.student_id}, {"entry": dataclasses.asdict(e)}) for e in entries])
    store.claim_items(interrupted, 3)
    store.set_status(interrupted, "running")
    assert executor.resume() == [interrupted]
    final = wait(executor, interrupted, timeout=180, poll=0.1)
    assert final.status == "done" and final.done == 6
    assert [s for _, _, s, _ in batch_results(store, interrupted)] == [GRADED] * 6
    # every message of both jobs has been taken and acknowledged (a revoked one discarded, a cancelled
    # item's a no-op), so a worker that were to run a cancelled item would have done so by now
    wait_until(workers.drained, timeout=60, what="the workers consuming every message of the queue")
    job = store.get_job(cancelled)
    assert job.status == "cancelled" and {it.status for it in store.items(cancelled)} == {"cancelled"}


def test_unreachable_broker_fails_the_job_with_a_reason():
    """Submitting while the broker is down raises at once and leaves a failed job, not a queued one for ever."""
    from app.jobs.celery_executor import BrokerUnavailable, CeleryJobExecutor, make_celery_app

    store = Store("sqlite://")
    store.create_all()
    executor = CeleryJobExecutor(store, app=make_celery_app("redis://127.0.0.1:1/0", "nowhere"))
    t0 = time.monotonic()
    with pytest.raises(BrokerUnavailable, match="broker is unreachable"):
        submit_batch(executor, make_entries(2))
    assert time.monotonic() - t0 < 30
    (job,) = store.list_jobs()
    assert job.status == "failed" and "could not queue the items" in job.error
    assert executor.progress(job.id).status == "failed"


def test_the_server_sends_batches_to_celery_workers(cluster, database, tmp_path, monkeypatch):
    """LAB_GRADING_BACKEND=celery: a zip uploaded to the instructor API is graded by the workers and recorded."""
    import io
    import zipfile

    import app.jobs.celery_executor as celery_executor
    from app.grading import load_exercise
    from test_api_support import ROOT, client_for, settings_for

    store, app, workers = cluster
    monkeypatch.setattr(celery_executor, "celery_app", app)  # the server's default app, on the private queue
    ex = "exercise_10_18"
    files = {f"s{i}/{ex}.py": (ROOT / "solutions" / f"{ex}.py").read_text() for i in range(3)}
    files["s3/" + ex + ".py"] = "def broken(:\n"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    token = "instructor-secret-for-celery-test"
    settings = settings_for(tmp_path, database_url=database[0], database_schema=database[1], workers=1,
                            grading_backend="celery", instructor_token=token, resume_jobs=False)
    before = _task_counts(app, workers)
    with client_for(settings) as c:
        inst = {"Authorization": f"Bearer {token}"}
        r = c.post("/api/instructor/batches", headers=inst,
                   files={"file": ("class.zip", buf.getvalue(), "application/zip")})
        assert r.status_code == 202, r.text
        url = f"/api/instructor/batches/{r.json()['job_id']}"
        deadline = time.monotonic() + 180
        while (status := c.get(url, headers=inst).json())["status"] not in ("done", "failed", "cancelled"):
            assert time.monotonic() < deadline, status
            time.sleep(0.2)
        assert status["status"] == "done" and status["done"] == 4, status
        scores = {x["student_id"]: x["score"] for x in status["results"]}
        full = load_exercise(ex).max_score
        assert scores == {"s0": full, "s1": full, "s2": full, "s3": 0.0}, scores
        assert status["recorded"] == 4
    after = _task_counts(app, workers)
    assert sum(after.values()) - sum(before.values()) == 4  # the Celery workers did the grading


def test_an_item_over_its_time_limit_fails_with_a_reason_and_the_job_ends(cluster):
    """The soft time limit (docs/course-operations.md): the item fails with "time limit exceeded" in the
    worker, and the job still ends. The second item sleeps 10 ms and so finishes within the limit
    (time.sleep returns None, which the worker records as a failed item with that reason)."""
    from app.jobs import JobSpec
    from app.jobs.celery_executor import CeleryJobExecutor

    store, app, workers = cluster
    executor = CeleryJobExecutor(store, app=app, queue=workers.queue)
    job_id = executor.submit(JobSpec("grading", "time:sleep", [({"n": 0}, 60.0), ({"n": 1}, 0.01)], time_limit_s=1.0))
    final = wait(executor, job_id, timeout=90, poll=0.1)  # far less than the 60 s the first item asks for
    items = store.items(job_id)
    # both items failed (for different reasons), so the job ends "failed", as with the local pool
    assert final.status == "failed" and final.done == 2 and "every item failed" in final.error, final
    assert items[0].status == "failed" and items[0].message == "time limit exceeded", items[0]
    assert "returned NoneType" in items[1].message, items[1]  # it ran to its end, under the limit
