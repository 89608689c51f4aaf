"""Stalled items shown to the instructor: the running items of a batch whose lease has expired (their worker is
gone) or that have run longer than LAB_STALL_S, with the worker holding each (``Store.stalled_items``, the
``stalled`` field of ``GET /api/instructor/batches/{id}``, drawn by the instructor page's batch view).

The items are put in those states through the store, as a worker would (a claim with a lease; a claim time
moved back for an item that has been running long), so no test waits for a lease or LAB_STALL_S to pass.
"""

from __future__ import annotations

import time

import pytest
from sqlalchemy import update
from sqlalchemy.orm import Session

from app.course.batch import GRADING_TASK
from app.store import Store
from app.store.course_models import CourseJobRow
from app.store.models import JobItemRow
from test_api_support import client_for, settings_for
from test_batch import EX, make_entries

TOKEN = "instructor-secret-for-the-stall-tests"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}
DEAD, SLOW, BUSY = "celery:grader1:4242:deadbeef", "celery:grader2:77:cafe0001", "celery:grader2:78:cafe0002"


def _items(n: int) -> list[tuple[dict, dict]]:
    """(params, payload) of a grading job, as ``submit_batch`` makes them."""
    out = []
    for e in make_entries(n):
        params = {"student_id": e.student_id, "exercise_id": e.exercise_id, "filename": e.filename}
        out.append((params, {"entry": {**params, "source": e.source}}))
    return out


def _claimed_earlier(store: Store, job_id: str, idx: int, seconds: float) -> None:
    """As if the item had been claimed ``seconds`` earlier, its lease with it."""
    with Session(store.engine) as s, s.begin():
        s.execute(update(JobItemRow).where(JobItemRow.job_id == job_id, JobItemRow.idx == idx)
                  .values(started_at=JobItemRow.started_at - seconds,
                          lease_expires=JobItemRow.lease_expires - seconds))


def _stall(store: Store, job_id: str) -> None:
    """Item 0: its 5 s lease expired 25 s ago (DEAD died); 1: running for 2 minutes under a live lease (SLOW);
    2: running for a moment (BUSY); 3: graded; 4 and 5: pending."""
    assert store.claim_item(job_id, 0, DEAD, 5.0) is not None
    _claimed_earlier(store, job_id, 0, 30.0)
    assert store.claim_item(job_id, 1, SLOW, 600.0) is not None
    _claimed_earlier(store, job_id, 1, 120.0)
    assert store.claim_item(job_id, 2, BUSY, 600.0) is not None
    assert store.claim_item(job_id, 3, BUSY, 600.0) is not None
    assert store.finish_item(job_id, 3, "graded", "8 / 8") is not None
    store.set_status(job_id, "running")


def test_store_lists_expired_leases_and_long_runs(store):
    job_id = store.create_job("grading", GRADING_TASK, _items(6), backend="celery")
    _stall(store, job_id)
    now = time.time()
    stalled = store.stalled_items(job_id, stall_s=60.0, now=now)
    assert [(it.idx, it.lease_owner) for it in stalled] == [(0, DEAD), (1, SLOW)]
    assert stalled[0].lease_expires < now < stalled[1].lease_expires  # 0 by its lease, 1 by its running time
    assert now - stalled[1].started_at >= 120.0
    # without a stall time only expired leases count; a stall time longer than the run lists none of the others
    assert [it.idx for it in store.stalled_items(job_id, now=now)] == [0]
    assert [it.idx for it in store.stalled_items(job_id, stall_s=600.0, now=now)] == [0]
    assert store.stalled_items(job_id, stall_s=0.001, now=now + 1.0)[-1].idx == 2  # every running item, at last
    assert store.job_summary(job_id, now=now)["stalled"] == 1  # `jobs list` still counts expired leases only


def test_the_batch_view_lists_stalled_items_with_their_worker(tmp_path):
    """The instructor's batch answer has `stalled`: each item with its file, its worker (lease owner), the
    lease, how long it has run and why it is listed; it is documented in the OpenAPI schema."""
    with client_for(settings_for(tmp_path, instructor_token=TOKEN, stall_s=60.0)) as c:
        store = c.app.state.services.store
        # A Celery job, as a server with LAB_GRADING_BACKEND=celery has them: this server's own runner never
        # sweeps or runs it, so its items stay in the states the test gives them.
        job_id = store.create_job("grading", GRADING_TASK, _items(6), backend="celery")
        with Session(store.engine) as s, s.begin():
            s.add(CourseJobRow(job_id=job_id, kind="batch", exercise_id=EX, created_at=time.time()))
        r = c.get(f"/api/instructor/batches/{job_id}", headers=INSTRUCTOR)
        assert r.status_code == 200 and r.json()["stalled"] == [], r.text  # queued: nothing runs yet

        _stall(store, job_id)
        r = c.get(f"/api/instructor/batches/{job_id}", headers=INSTRUCTOR)
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["status"] == "running" and (body["done"], body["total"]) == (1, 6)
        assert "results" not in body and "recorded" not in body  # only once the job has ended, as before
        dead, slow = body["stalled"]
        assert {k: dead[k] for k in ("index", "student_id", "exercise_id", "filename", "lease_owner",
                                     "lease_expired", "attempts")} == {
            "index": 0, "student_id": "s000", "exercise_id": EX, "filename": f"s000/{EX}.py", "lease_owner": DEAD,
            "lease_expired": True, "attempts": 1}
        assert dead["lease_expires"] < time.time() and dead["reason"].startswith("lease expired")
        assert (slow["index"], slow["student_id"], slow["lease_owner"], slow["lease_expired"]) == (1, "s001", SLOW,
                                                                                                  False)
        assert slow["running_s"] >= 120.0 and slow["lease_expires"] > time.time()
        assert "longer than LAB_STALL_S (60 s)" in slow["reason"], slow["reason"]

        assert c.get(f"/api/instructor/batches/{job_id}").status_code == 401  # the instructor's only
        schema = c.get("/openapi.json").json()["components"]["schemas"]
        assert "stalled" in schema["BatchStatus"]["properties"] and "stalled" in schema["BatchStatus"]["required"]
        assert {"lease_owner", "lease_expired", "running_s", "reason"} <= set(schema["StalledItem"]["properties"])
