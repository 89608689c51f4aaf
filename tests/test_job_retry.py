"""Retrying failed job items on their own (store, local executor, instructor API, ``python -m app jobs``).

A failure is produced for real where it is cheap (``math:sqrt`` of a negative number fails its item in the
worker; the payload is then corrected in the database, as when the fault went away) and, for the course
batch, by marking a graded item failed the way the lease sweep fails an item whose worker was lost.
"""

from __future__ import annotations

import io
import subprocess
import sys
import time
import zipfile

import pytest
from sqlalchemy import update

from app.jobs import JobSpec, LocalJobExecutor, LocalProcessPool
from app.store import Store
from app.store.models import JobItemRow, JobRow
from test_api_support import (ROOT, clean_env, client_for, fresh_schema, postgres_url_or_skip, settings_for,
                              wait_status, wait_until)

EX = "exercise_10_10"


def _wait_job(store: Store, job_id: str, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while True:
        rec = store.get_job(job_id)
        if rec.status in ("done", "failed", "cancelled"):
            return rec
        assert time.monotonic() < deadline, f"job {job_id} still {rec.status}"
        time.sleep(0.05)


def _fix_payload(store: Store, job_id: str, idx: int, payload) -> None:
    with store._session.begin() as s:
        s.execute(update(JobItemRow).where(JobItemRow.job_id == job_id, JobItemRow.idx == idx)
                  .values(payload=payload))


def test_store_retry_items_resets_only_failed_items_and_reopens_the_job(tmp_path):
    store = Store(f"sqlite:///{tmp_path}/j.db")
    store.create_all()
    job_id = store.create_job("grading", "x:y", [({"n": i}, i) for i in range(3)])
    for it in store.claim_items(job_id, 3, "me", 30.0):
        store.finish_item(job_id, it.idx, "failed" if it.idx == 1 else "graded", "boom" if it.idx == 1 else "")
    store.set_status(job_id, "done")
    before = store.item(job_id, 0)
    assert store.retry_items("nope") is None
    assert store.retry_items(job_id, [0, 2]) == []  # graded items are never touched
    assert store.item(job_id, 0) == before
    assert store.retry_items(job_id) == [1]
    it, rec = store.item(job_id, 1), store.get_job(job_id)
    assert (it.status, it.message, it.attempts, it.lease_owner, it.finished_at) == ("pending", "", 0, None, None)
    assert (rec.status, rec.done, rec.failed, rec.finished_at) == ("queued", 2, 0, None)
    assert store.retry_items(job_id) == []  # nothing failed any more
    (claimed,) = store.claim_items(job_id, 5, "me", 30.0)
    assert claimed.idx == 1 and claimed.attempts == 1
    store.finish_item(job_id, 1, "graded", "ok")
    assert store.get_job(job_id).done == 3 and store.get_job(job_id).failed == 0
    store.cancel_job(store.create_job("grading", "x:y", [({}, 0)]))
    cancelled = store.list_jobs(1)[0].id
    with pytest.raises(ValueError, match="cancelled"):
        store.retry_items(cancelled)
    store.close()


def test_local_executor_retries_a_failed_item_which_is_then_stored_once(tmp_path):
    store = Store(f"sqlite:///{tmp_path}/j.db")
    store.create_all()
    pool = LocalProcessPool(1)
    ex = LocalJobExecutor(store, pool, lease_s=30.0)
    ex.start()
    try:
        # builtins:dict turns {"status": ...} into a result; a list of pairs that is not one fails the item
        items = [({"n": 0}, {"status": "ok"}), ({"n": 1}, [1, 2, 3]), ({"n": 2}, {"status": "ok"})]
        job_id = ex.submit(JobSpec("sweep", "builtins:dict", items))
        rec = _wait_job(store, job_id)
        assert (rec.status, rec.done, rec.failed) == ("done", 3, 1)
        assert store.item(job_id, 1).status == "failed"
        kept = store.item(job_id, 0)

        _fix_payload(store, job_id, 1, {"status": "ok", "message": "second time lucky"})  # the fault went away
        assert ex.retry(job_id) == [1]
        rec = _wait_job(store, job_id)
        assert (rec.status, rec.done, rec.failed, rec.total) == ("done", 3, 0, 3)
        it = store.item(job_id, 1)
        assert (it.status, it.message, it.attempts) == ("ok", "second time lucky", 1)
        assert store.item(job_id, 0) == kept  # a finished item is never touched
        assert ex.retry(job_id) == []
        assert ex.retry("no-such-job") is None
    finally:
        ex.shutdown()
        pool.shutdown()
        store.close()


def _zip(files: dict[str, str]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return buf.getvalue()


def _lose_item(store: Store, job_id: str, idx: int) -> None:
    """Fail an item as the lease sweep does when its worker was lost too often."""
    with store._session.begin() as s:
        s.execute(update(JobItemRow).where(JobItemRow.job_id == job_id, JobItemRow.idx == idx)
                  .values(status="failed", message="its worker was lost 3 times (lease expired); not tried again",
                          metrics=None))
        s.execute(update(JobRow).where(JobRow.id == job_id).values(failed=1, status="done"))


def test_instructor_retry_route_grades_the_failed_item_once(tmp_path):
    solution = (ROOT / "solutions" / f"{EX}.py").read_text()
    with client_for(settings_for(tmp_path, workers=2, instructor_token="instructor-secret-for-tests")) as c:
        inst = {"Authorization": "Bearer instructor-secret-for-tests"}
        r = c.post("/api/instructor/roster", headers={**inst, "content-type": "text/csv"},
                   content="student_id,name,email\ns1,A One,a@x.org\ns2,B Two,b@x.org\n")
        codes = {s["student_id"]: s["code"] for s in r.json()["students"]}
        data = _zip({f"s1/{EX}.py": solution, f"s2/{EX}.py": solution})
        r = c.post("/api/instructor/batches", headers=inst, files={"file": ("class.zip", data, "application/zip")})
        assert r.status_code == 202, r.text
        job_id = r.json()["job_id"]
        store = c.app.state.course.store
        _wait_job(store, job_id, timeout=180)  # not through the batch view: nothing recorded yet
        assert c.post(f"/api/instructor/jobs/{job_id}/retry", headers=inst).status_code == 409  # nothing failed
        _lose_item(store, job_id, 1)

        status = c.get(f"/api/instructor/batches/{job_id}", headers=inst).json()
        assert (status["status"], status["failed"], status["recorded"]) == ("done", 1, 1)

        assert c.post("/api/instructor/jobs/nope/retry", headers=inst).status_code == 404
        assert c.post(f"/api/instructor/jobs/{job_id}/retry", headers=inst, json={"items": [0]}).status_code == 409
        assert c.post(f"/api/instructor/jobs/{job_id}/retry", headers=inst, json={"items": [7]}).status_code == 422
        login = c.post("/api/auth/login", json={"student_id": "s1", "code": codes["s1"]}).json()
        r = c.post(f"/api/instructor/jobs/{job_id}/retry", headers={"X-CSRF-Token": login["csrf_token"]})
        assert r.status_code == 403, r.text
        c.post("/api/auth/logout", headers={"X-CSRF-Token": login["csrf_token"]})
        assert c.post(f"/api/instructor/jobs/{job_id}/retry").status_code == 401

        r = c.post(f"/api/instructor/jobs/{job_id}/retry", headers=inst)
        assert r.status_code == 202, r.text
        assert r.json()["requeued"] == 1 and r.json()["items"] == [1]
        status = wait_status(c, f"/api/instructor/batches/{job_id}", inst, timeout=180, poll=0.2)
        assert (status["status"], status["done"], status["failed"], status["total"]) == ("done", 2, 0, 2)
        assert status["recorded"] == 1 and [x["score"] for x in status["results"]] == [12.0, 12.0]
        again = c.get(f"/api/instructor/batches/{job_id}", headers=inst).json()
        assert again["recorded"] == 0
        for sid in codes:
            subs = c.get(f"/api/instructor/students/{sid}/submissions", headers=inst).json()
            assert len(subs) == 1 and subs[0]["score"] == 12.0  # each file stored once
        assert c.post(f"/api/instructor/jobs/{job_id}/retry", headers=inst).status_code == 409


# -- the command line ------------------------------------------------------------------------

def _cli(tmp_path, *args: str, timeout: float = 180):
    env = clean_env(LAB_DATABASE_URL=f"sqlite:///{tmp_path}/lab.db", LAB_DATA_DIR=str(tmp_path), LAB_WORKERS="1")
    return subprocess.run([sys.executable, "-m", "app", "jobs", *args], cwd=ROOT, capture_output=True, text=True,
                          env=env, timeout=timeout)


def _failed_job(store: Store) -> str:
    job_id = store.create_job("sweep", "builtins:dict", [({"filename": "a.py", "student_id": "s1"}, {"status": "ok"}),
                                                         ({"filename": "b.py", "student_id": "s2"}, [1, 2, 3])],
                              backend="local")
    for it in store.claim_items(job_id, 2, "local:gone:1:x", 30.0):
        store.finish_item(job_id, it.idx, "ok" if it.idx == 0 else "failed",
                          "" if it.idx == 0 else "error: TypeError: cannot convert")
    store.set_status(job_id, "done")
    return job_id


def test_cli_jobs_list_show_retry_resume_and_exit_statuses(tmp_path):
    store = Store(f"sqlite:///{tmp_path}/lab.db")
    store.create_all()
    job_id = _failed_job(store)
    stalled = store.create_job("sweep", "builtins:dict", [({"filename": "c.py"}, {"status": "ok"})], backend="local")
    store.claim_items(stalled, 1, "local:dead:2:y", 0.01)  # its owner died: the lease expires at once
    store.set_status(stalled, "running")
    time.sleep(0.05)

    r = _cli(tmp_path, "list")
    assert r.returncode == 0, r.stderr
    lines = {ln.split()[0]: ln.split() for ln in r.stdout.splitlines()[1:]}
    # id kind backend state done failed running pending stalled total
    assert lines[job_id][1:] == ["sweep", "local", "done", "1", "1", "0", "0", "0", "2"]
    assert lines[stalled][1:] == ["sweep", "local", "running", "0", "0", "1", "0", "1", "1"]

    r = _cli(tmp_path, "show", job_id)
    assert r.returncode == 0, r.stderr
    assert "b.py (s2)" in r.stdout and "cannot convert" in r.stdout and "failed" in r.stdout
    r = _cli(tmp_path, "show", stalled)
    assert "local:dead:2:y" in r.stdout and "expired" in r.stdout and "1 stalled" in r.stdout
    # Until the resume below, the dead owner's lease is live again: any runner sweeps every expired lease
    # of its backend, so the retry runs would otherwise take the stalled item over (rightly), racing it.
    assert store.renew_leases("local:dead:2:y", [(stalled, 0)], 3600.0) == 1

    for cmd in ("show", "retry", "resume"):
        r = _cli(tmp_path, cmd, "no-such-job")
        assert r.returncode == 2 and "no job 'no-such-job'" in r.stderr, (cmd, r.returncode, r.stderr)

    _fix_payload(store, job_id, 1, {"status": "ok", "message": "fixed"})
    r = _cli(tmp_path, "retry", job_id, "--backend", "local", "--workers", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "1 failed item(s) back to pending: 1" in r.stderr and "done, 2/2 finished, 0 failed" in r.stderr
    it = store.item(job_id, 1)
    assert (it.status, it.message, it.attempts) == ("ok", "fixed", 1)
    r = _cli(tmp_path, "retry", job_id)
    assert r.returncode == 2 and "nothing to retry" in r.stderr

    assert store.item(stalled, 0).attempts == 1  # untouched by the retry runs
    assert store.renew_leases("local:dead:2:y", [(stalled, 0)], 0.001) == 1
    wait_until(lambda: store.item(stalled, 0).lease_expires < time.time(), timeout=10, what="the lease expiring")
    r = _cli(tmp_path, "resume", "--database", f"sqlite:///{tmp_path}/lab.db", stalled)
    assert r.returncode == 0, r.stderr[-2000:]
    rec = store.get_job(stalled)
    assert (rec.status, rec.done, rec.failed) == ("done", 1, 0)
    assert store.item(stalled, 0).attempts == 2  # taken over once, graded once
    store.close()

    r = _cli(tmp_path, "list", "--database", "postgresql+psycopg://nobody@127.0.0.1:1/none")
    assert r.returncode == 3 and "cannot open the job database" in r.stderr, r.stderr


def test_retry_on_postgresql(tmp_path):
    url = postgres_url_or_skip()
    with fresh_schema(url) as schema:
        store = Store(url, schema)
        store.create_all()
        try:
            job_id = _failed_job(store)
            assert store.retry_items(job_id, [0]) == []
            assert store.retry_items(job_id) == [1]
            rec = store.get_job(job_id)
            assert (rec.status, rec.done, rec.failed) == ("queued", 1, 0)
            assert store.job_summary(job_id) == {"ok": 1, "pending": 1, "stalled": 0}
            _fix_payload(store, job_id, 1, {"status": "ok"})
            pool = LocalProcessPool(1)
            ex = LocalJobExecutor(store, pool, lease_s=30.0)
            ex.start()
            try:
                ex.adopt(job_id)
                rec = _wait_job(store, job_id)
            finally:
                ex.shutdown()
                pool.shutdown()
            assert (rec.status, rec.done, rec.failed) == ("done", 2, 0)
        finally:
            store.close()
