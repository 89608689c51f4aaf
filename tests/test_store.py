"""The job store against SQLite and PostgreSQL (the same SQLAlchemy 2 code for both).

PostgreSQL: the local server at 127.0.0.1:5432, database ``test`` (user postgres or
root, or LAB_TEST_POSTGRES_URL). Each test gets its own schema, dropped afterwards, so
reruns and parallel runs do not collide. Unreachable: skipped, except under CI=true,
where it is a failure.
"""

from __future__ import annotations

import math
import time

import pytest

from app.store import Store
from test_api_support import client_for, exercise, settings_for, wait_job, wait_until


def _items(n: int):
    return [({"controller.params.kp": float(i)}, {"scenario": {"duration": 0.1, "i": i}}) for i in range(n)]


def test_create_and_read_back(store):
    job_id = store.create_job("sweep", "mod:task", _items(3), spec={"grid": {"a": [1, 2, 3]}}, time_limit_s=5)
    job = store.get_job(job_id)
    assert (job.kind, job.task, job.status, job.total, job.done, job.failed) == ("sweep", "mod:task", "queued", 3, 0, 0)
    assert job.spec == {"grid": {"a": [1, 2, 3]}} and job.time_limit_s == 5
    items = store.items(job_id)
    assert [it.idx for it in items] == [0, 1, 2] and all(it.status == "pending" for it in items)
    assert items[2].params == {"controller.params.kp": 2.0} and items[2].payload["scenario"]["i"] == 2
    assert store.get_job("missing") is None and store.item(job_id, 99) is None


def test_many_items_in_batches(store):
    job_id = store.create_job("sweep", "mod:task", _items(4500))
    assert store.count_items(job_id) == {"pending": 4500}
    assert store.item(job_id, 4499).params == {"controller.params.kp": 4499.0}


def test_claim_finish_and_counters(store):
    job_id = store.create_job("sweep", "mod:task", _items(5))
    store.set_status(job_id, "running")
    claimed = store.claim_items(job_id, 2)
    assert [c.idx for c in claimed] == [0, 1] and all(c.status == "running" and c.attempts == 1 for c in claimed)
    assert [c.idx for c in store.claim_items(job_id, 10)] == [2, 3, 4]
    assert store.claim_items(job_id, 10) == []
    rec = store.finish_item(job_id, 0, "ok", "", 0.1, {"rms_error": [1.5, float("nan")], "x": float("inf")})
    assert rec.done == 1 and rec.failed == 0
    rec = store.finish_item(job_id, 1, "failed", "time limit: 1 s")
    assert rec.done == 2 and rec.failed == 1
    # A second result for the same item (a stale duplicate) is ignored and not counted.
    assert store.finish_item(job_id, 1, "ok") is None and store.get_job(job_id).done == 2
    it = store.item(job_id, 0)
    assert it.status == "ok" and it.t_stop == 0.1 and it.finished
    assert it.metrics == {"rms_error": [1.5, None], "x": None}  # JSON has no NaN/inf
    with pytest.raises(ValueError, match="terminal status"):
        store.finish_item(job_id, 2, "running")
    with pytest.raises(ValueError, match="status must be one of"):
        store.set_status(job_id, "paused")


def test_cancel(store):
    job_id = store.create_job("sweep", "mod:task", _items(4))
    store.set_status(job_id, "running")
    store.claim_items(job_id, 1)
    store.finish_item(job_id, 0, "ok")
    store.claim_items(job_id, 1)
    assert store.cancel_job(job_id) is True
    assert store.get_job(job_id).status == "cancelled" and store.get_job(job_id).finished_at is not None
    assert store.count_items(job_id) == {"ok": 1, "cancelled": 3}
    assert store.cancel_job(job_id) is False and store.cancel_job("missing") is False
    assert store.set_status(job_id, "running") is False  # an ended job keeps its status
    assert store.get_job(job_id).status == "cancelled"
    assert store.finish_item(job_id, 1, "ok") is None  # a late result of a cancelled item is dropped


def test_requeue_after_interruption(store):
    job_id = store.create_job("sweep", "mod:task", _items(4))
    store.set_status(job_id, "running")
    store.claim_items(job_id, 3)
    store.finish_item(job_id, 0, "ok")
    store.finish_item(job_id, 1, "failed", "worker died")
    time.sleep(0.02)
    left = store.requeue_unfinished(job_id)
    job = store.get_job(job_id)
    assert left == 2 and job.status == "interrupted" and job.segment_started_at is None
    assert (job.done, job.failed) == (2, 1) and job.elapsed_s > 0
    assert store.count_items(job_id) == {"ok": 1, "failed": 1, "pending": 2}
    assert [j.id for j in store.active_jobs()] == [job_id]
    # Claiming again starts with the lowest index and counts a second attempt for item 2.
    again = store.claim_items(job_id, 5)
    assert [(c.idx, c.attempts) for c in again] == [(2, 2), (3, 1)]


def test_status_timing_and_listing(store):
    a = store.create_job("sweep", "mod:task", _items(2))
    created_a = store.get_job(a).created_at
    wait_until(lambda: time.time() > created_a, timeout=10, what="the clock passing a's creation time")
    b = store.create_job("grading", "mod:task", _items(1))  # so b is strictly newer than a, on any clock
    assert [j.id for j in store.list_jobs()] == [b, a]
    assert [j.id for j in store.active_jobs()] == [a, b]
    store.set_status(a, "running")
    time.sleep(0.05)
    store.claim_items(a, 2)
    store.finish_item(a, 0, "ok")
    job = store.get_job(a)
    # remaining = elapsed per finished item x items left (1 of 2 done).
    assert job.remaining == pytest.approx(job.elapsed, rel=0.05) and job.elapsed >= 0.05
    store.finish_item(a, 1, "ok")
    store.set_status(a, "done")
    job = store.get_job(a)
    assert job.status == "done" and job.remaining == 0.0 and job.finished_at >= job.started_at
    assert math.isclose(job.elapsed, job.elapsed_s) and job.elapsed_s >= 0.05
    assert [j.id for j in store.active_jobs()] == [b]
    store.delete_job(b)
    assert store.get_job(b) is None and store.items(b) == []


def test_data_survives_a_new_engine(backend):
    first = Store(*backend)
    first.create_all()
    job_id = first.create_job("sweep", "mod:task", _items(2), spec={"base": {"duration": 0.1}})
    first.close()
    second = Store(*backend)
    second.create_all()  # idempotent
    assert second.get_job(job_id).spec == {"base": {"duration": 0.1}}
    assert len(second.items(job_id)) == 2
    second.close()


def test_sweep_through_the_api_on_this_backend(backend, tmp_path):
    url, schema = backend
    settings = settings_for(tmp_path, database_url=url, database_schema=schema)
    base = exercise(duration=0.2, servo_rate=500)
    with client_for(settings) as c:
        assert c.get("/api/health").json()["database"]["backend"] == url.split(":")[0].split("+")[0]
        job_id = c.post("/api/sweeps", json={"base": base, "grid": {"servo_rate": [250, 500]}}).json()["job_id"]
        assert wait_job(c, job_id)["status"] == "done"
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
    with client_for(settings) as c:
        assert c.get(f"/api/jobs/{job_id}/results").json()["runs"] == runs
    assert [r["metrics"]["samples"] for r in runs] == [51, 101]
