"""Leases on job items (app.jobs.leases): an item whose owner died goes back to pending, once, and is
stored once even when the owner that was thought dead finishes too; the local executor records a result
the database refused once it accepts it; a server never resumes Celery jobs locally; grade-batch gives up
on a stalled batch with exit status 3, naming the items."""

from __future__ import annotations

import threading
import time

import pytest
from sqlalchemy import text

from app.jobs import JobSpec, LocalJobExecutor, LocalProcessPool
from app.store import Store
from test_api_support import wait_until


def _items(n):
    return [({"i": i}, {"status": "ok", "message": f"item {i}"}) for i in range(n)]


def test_an_expired_lease_is_requeued_once_and_the_item_stored_once(store):
    job_id = store.create_job("grading", "builtins:dict", _items(2), backend="celery")
    store.set_status(job_id, "running")
    a = store.claim_item(job_id, 0, "worker-a", 0.3)
    assert a is not None and a.lease_owner == "worker-a" and a.attempts == 1
    # A live lease: nobody else can claim the item (a duplicate message does nothing), nothing is swept.
    assert store.claim_item(job_id, 0, "worker-b", 5.0) is None
    assert store.sweep_expired("celery") == ([], [])
    time.sleep(0.4)  # worker-a "dies": its lease is not renewed
    assert store.renew_leases("worker-b", [(job_id, 0)], 5.0) == 0  # only the owner renews
    # Several sweepers at once (the server and two workers): the item is re-queued by exactly one.
    results, barrier = [], threading.Barrier(4)

    def sweep():
        barrier.wait()
        results.append(store.sweep_expired("celery"))

    threads = [threading.Thread(target=sweep) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    requeued = [k for r, _ in results for k in r]
    assert requeued == [(job_id, 0)] and all(f == [] for _, f in results)
    assert store.item(job_id, 0).status == "pending" and store.item(job_id, 0).lease_owner is None
    assert store.sweep_expired("local") == ([], [])  # a local sweep never touches a Celery job
    b = store.claim_item(job_id, 0, "worker-b", 5.0)
    assert b is not None and b.attempts == 2
    # worker-a was only slow: its result arrives first and is stored; worker-b's is ignored.
    rec = store.finish_item(job_id, 0, "ok", "from a")
    assert rec is not None and rec.done == 1
    assert store.finish_item(job_id, 0, "ok", "from b") is None
    assert store.claim_item(job_id, 0, "worker-c", 5.0) is None  # a redelivered message does nothing
    it = store.item(job_id, 0)
    assert (it.status, it.message, it.lease_owner, it.lease_expires) == ("ok", "from a", None, None)
    job = store.get_job(job_id)
    assert (job.done, job.failed) == (1, 0)


def test_an_item_whose_worker_is_lost_every_time_fails(store):
    job_id = store.create_job("grading", "builtins:dict", _items(1), backend="celery")
    for attempt in range(1, 4):
        assert store.claim_item(job_id, 0, f"w{attempt}", 0.05).attempts == attempt
        time.sleep(0.1)
        requeued, failed = store.sweep_expired("celery", max_attempts=3)
        assert (requeued, failed) == (([(job_id, 0)], []) if attempt < 3 else ([], [(job_id, 0)]))
    it = store.item(job_id, 0)
    assert it.status == "failed" and "lost 3 times" in it.message
    assert (store.get_job(job_id).done, store.get_job(job_id).failed) == (1, 1)


def test_execute_item_renews_its_lease_while_it_runs(store):
    from app.jobs.celery_executor import execute_item

    job_id = store.create_job("grading", "time:sleep", [({}, 1.2)], backend="celery")
    out = []
    t = threading.Thread(target=lambda: out.append(execute_item(store, job_id, 0, lease_s=0.3, owner="w")))
    t.start()
    wait_until(lambda: store.item(job_id, 0).status == "running", timeout=10, what="the item running")
    for _ in range(4):  # 1.2 s of work under a 0.3 s lease: the heartbeat keeps it
        time.sleep(0.2)
        assert store.sweep_expired("celery") == ([], [])
    t.join(10)
    assert out == ["failed"] and "returned NoneType" in store.item(job_id, 0).message  # time.sleep -> None


def test_the_local_executor_takes_over_an_expired_lease(store):
    """Items left running by a runner that died (another process) go back to pending and are run here."""
    job_id = store.create_job("sweep", "builtins:dict", _items(3))
    store.set_status(job_id, "running")
    assert len(store.claim_items(job_id, 3, "dead-runner", 0.5)) == 3
    pool = LocalProcessPool(1)
    ex = LocalJobExecutor(store, pool, lease_s=0.6)
    ex.start()
    try:
        wait_until(lambda: store.get_job(job_id).status == "done", timeout=60, what="the job ending")
    finally:
        ex.shutdown()
        pool.shutdown()
    assert [(it.status, it.attempts) for it in store.items(job_id)] == [("ok", 2)] * 3
    assert store.get_job(job_id).done == 3


def test_a_result_the_database_refused_is_written_later(store, monkeypatch):
    pool = LocalProcessPool(1)
    ex = LocalJobExecutor(store, pool, lease_s=3.0)
    ex.RECORD_RETRY_S = 0.2
    real, failures = store.finish_item, []

    def flaky(*a, **k):
        if len(failures) < 2:
            failures.append(a)
            raise OSError("disk I/O error")
        return real(*a, **k)

    monkeypatch.setattr(store, "finish_item", flaky)
    ex.start()
    try:
        job_id = ex.submit(JobSpec("sweep", "builtins:dict", _items(2)))
        wait_until(lambda: store.get_job(job_id).status == "done", timeout=60, what="the job ending")
    finally:
        ex.shutdown()
        pool.shutdown()
    assert len(failures) == 2
    assert [(it.status, it.message) for it in store.items(job_id)] == [("ok", "item 0"), ("ok", "item 1")]


def test_a_local_executor_never_resumes_celery_jobs(store):
    """A server with LAB_GRADING_BACKEND=celery starts a local executor and resumes: Celery jobs stay."""
    celery_job = store.create_job("grading", "builtins:dict", _items(2), backend="celery")
    store.claim_item(celery_job, 0, "celery-worker", 60.0)
    store.set_status(celery_job, "running")
    local_job = store.create_job("sweep", "builtins:dict", _items(1))
    pool = LocalProcessPool(1)
    ex = LocalJobExecutor(store, pool)
    try:
        assert ex.resume() == [local_job]
    finally:
        ex.shutdown()
        pool.shutdown()
    assert store.count_items(celery_job) == {"running": 1, "pending": 1}
    assert store.item(celery_job, 0).lease_owner == "celery-worker"


def test_old_databases_get_the_new_columns(backend):
    """create_all on a database made before leases (and before migrations: the first release's tables, no
    Alembic version) adds the lease columns (and is idempotent); leases then work on the old rows' table."""
    from test_migrations import make_legacy

    make_legacy(*backend, release="first")
    store = Store(*backend)
    try:
        store.create_all()
        store.create_all()
        job_id = store.create_job("grading", "builtins:dict", _items(1), backend="celery")
        assert store.claim_item(job_id, 0, "w", 5.0).lease_owner == "w"
        assert store.get_job(job_id).backend == "celery"
    finally:
        store.close()


def test_grade_batch_gives_up_on_a_stalled_batch(tmp_path, monkeypatch, capsys):
    """No worker consumes the queue: grade-batch --backend celery stops with exit status 3, naming the items."""
    import uuid

    import redis

    import app.jobs.celery_executor as ce
    from app.cli import main
    from test_celery_backend import REDIS_URL, _redis_or_skip

    _redis_or_skip()
    queue = f"lab-test-stall-{uuid.uuid4().hex[:8]}"
    monkeypatch.setattr(ce, "celery_app", ce.make_celery_app(REDIS_URL, queue))
    subs = tmp_path / "subs"
    subs.mkdir()
    for sid in ("alice", "bob"):
        (subs / f"{sid}.py").write_text("def f(:\n")
    t0 = time.monotonic()
    try:
        code = main(["grade-batch", "exercise_10_18", str(subs), "--backend", "celery",
                     "--database", f"sqlite:///{tmp_path}/b.db", "--stall-timeout", "2"])
    finally:
        r = redis.Redis.from_url(REDIS_URL)
        r.delete(queue, f"_kombu.binding.{queue}")
        r.close()
    err = capsys.readouterr().err
    assert code == 3, err
    assert time.monotonic() - t0 < 30
    assert "stalled" in err and "no progress for 2 s" in err and "2 item(s) unfinished" in err, err
    assert "alice" in err and "bob" in err and "pending" in err, err
