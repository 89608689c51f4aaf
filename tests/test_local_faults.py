"""Fault tests of the local backend (LocalJobExecutor on LocalProcessPool): a batch survives a pool worker
killed with SIGKILL, the server killed with SIGKILL and started again, its database connections dropped
(PostgreSQL), and its data volume filling up (SQLite on a small tmpfs); and a result write the store
refuses is retried with a doubling wait, never dropped.

Each fault test grades a small batch (6 files of exercise 10.18, tests/test_batch.py's mix of right and wrong
answers) with short leases, injects its fault mid-batch, and checks that the job ends, that every item is
stored exactly once (status graded, claimed as often as the fault explains) and that the reports are those
of an undisturbed grading (tests/test_batch.py's ``comparable``). Every wait is on state (``wait_until``),
never a sleep; the deadlines only bound a failure. tests/test_celery_faults.py does the same for Celery.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path

import httpx
import pytest
import sqlalchemy
from sqlalchemy.engine import make_url

from app.course.batch import GRADED, batch_results, submit_batch, wait
from app.grading import grade
from app.jobs import JobSpec, LocalJobExecutor, LocalProcessPool
from app.store import Store
from test_api_support import (ROOT, TERMINAL, clean_env, free_port, fresh_schema, postgres_url_or_skip,
                              stop_process, wait_for_server, wait_until)
from test_batch import EX, comparable, make_entries
from test_storage_errors import BWRAP_ROOT, needs_bwrap

N = 6
LEASE_S = 3.0
TOKEN = "instructor-secret-for-the-fault-tests"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def expected() -> dict[str, dict]:
    """source -> the report of an undisturbed grading of it (grading is deterministic)."""
    return {src: comparable(grade(EX, src).to_dict()) for src in {e.source for e in make_entries(N)}}


def _check_stored_once(store: Store, job_id: str, expected: dict[str, dict], attempts: dict[int, int]) -> None:
    """The job ended done; every item has one result, graded, claimed ``attempts[idx]`` times (default 1),
    with the report of an undisturbed grading."""
    entries = make_entries(N)
    job = store.get_job(job_id)
    assert (job.status, job.done, job.failed, job.total) == ("done", N, 0, N), job
    items = store.items(job_id)
    assert [(it.idx, it.status) for it in items] == [(i, GRADED) for i in range(N)], [
        (it.idx, it.status, it.message) for it in items]
    assert all(it.lease_owner is None and it.lease_expires is None for it in items)
    assert [it.attempts for it in items] == [attempts.get(i, 1) for i in range(N)]
    results = batch_results(store, job_id)
    assert len(results) == N
    for e, (entry, report, status, _) in zip(entries, results):
        assert status == GRADED and entry["student_id"] == e.student_id
        assert comparable(report) == expected[e.source], e.student_id


# -- storage-write retries -------------------------------------------------------------------------------------
def test_a_refused_result_write_waits_twice_as_long_each_time_and_is_never_dropped(tmp_path, caplog, monkeypatch):
    """The runner's backoff: a result the store refuses is written again after RECORD_RETRY_S, then after
    twice the previous wait, up to RECORD_RETRY_MAX_S, each refusal logged once with its reason; another
    write starts again from the first step. (Scaled down to hundredths of a second.)"""
    caplog.set_level(logging.WARNING, logger="app.jobs.executor")
    store = Store(f"sqlite:///{tmp_path}/lab.db")
    store.create_all()
    pool = LocalProcessPool(1)
    executor = LocalJobExecutor(store, pool, lease_s=30.0)
    monkeypatch.setattr(executor, "RECORD_RETRY_S", 0.01)
    monkeypatch.setattr(executor, "RECORD_RETRY_MAX_S", 0.04)
    real, refusals = store.finish_item, {0: 6, 1: 1}  # item 0 is refused six times, item 1 once

    def flaky(job_id: str, idx: int, *args, **kwargs):
        if refusals.get(idx, 0):
            refusals[idx] -= 1
            raise OSError(f"disk I/O error (item {idx})")
        return real(job_id, idx, *args, **kwargs)

    monkeypatch.setattr(store, "finish_item", flaky)
    executor.start()
    try:
        items = [({"i": i}, {"status": "ok", "message": f"item {i}"}) for i in range(3)]
        job_id = executor.submit(JobSpec("sweep", "builtins:dict", items))
        final = wait(executor, job_id, timeout=60, poll=0.05)
    finally:
        executor.shutdown()
        pool.shutdown()
    assert (final.status, final.done, final.failed) == ("done", 3, 0), final
    assert [(it.status, it.message, it.attempts) for it in store.items(job_id)] == [
        ("ok", f"item {i}", 1) for i in range(3)]
    store.close()
    line = re.compile(rf"job runner: recording item (\d) of job {job_id} failed \((.*)\); trying again in (\S+) s")
    logged = [line.fullmatch(r.getMessage()).groups() for r in caplog.records if "recording item" in r.getMessage()]
    waits = {i: [float(w) for j, _, w in logged if int(j) == i] for i in range(3)}
    assert waits == {0: [0.01, 0.02, 0.04, 0.04, 0.04, 0.04], 1: [0.01], 2: []}, logged
    assert all(why == f"OSError: disk I/O error (item {j})" for j, why, _ in logged), logged


def test_a_database_outage_is_logged_once_and_its_end_once(tmp_path, caplog, monkeypatch):
    """While the store refuses every claim, the runner's scheduling step fails every half second; it says so
    once, with the reason (no traceback for a database error), and once more when it works again. The job
    then ends as if nothing had happened."""
    caplog.set_level(logging.WARNING, logger="app.jobs.executor")
    store = Store(f"sqlite:///{tmp_path}/lab.db")
    store.create_all()
    pool = LocalProcessPool(1)
    executor = LocalJobExecutor(store, pool, lease_s=30.0)
    real, refusals = store.claim_items, [8]  # eight scheduling rounds, four seconds of outage

    def down(*args, **kwargs):
        if refusals[0]:
            refusals[0] -= 1
            raise sqlalchemy.exc.OperationalError("SELECT", {}, Exception("database is locked"))
        return real(*args, **kwargs)

    monkeypatch.setattr(store, "claim_items", down)
    executor.start()
    try:
        job_id = executor.submit(JobSpec("sweep", "builtins:dict", [({"i": 0}, {"status": "ok"})]))
        final = wait(executor, job_id, timeout=60, poll=0.05)
    finally:
        executor.shutdown()
        pool.shutdown()
        store.close()
    assert refusals == [0] and (final.status, final.done) == ("done", 1), final
    said = [r for r in caplog.records if "scheduling" in r.getMessage()]
    assert [r.getMessage() for r in said] == [
        "job runner: scheduling failed (Exception: database is locked); trying again",
        "job runner: scheduling works again"], [r.getMessage() for r in said]
    assert not said[0].exc_info  # one line, not a traceback


# -- a. a pool worker killed ---------------------------------------------------------------------------------
def test_a_pool_worker_killed_mid_batch_is_replaced_and_its_item_graded_again(tmp_path, expected, caplog):
    """SIGKILL to the worker process grading an item: the item goes back to pending (not failed: a grading
    worker's death is the machine's fault), a live worker grades it, and nothing else is graded twice.

    To kill the worker surely *while* it grades (not in the instant between two items), it is frozen first
    (SIGSTOP) and killed only once the other worker has graded every other item: the frozen one then holds
    the last item for certain."""
    caplog.set_level(logging.WARNING, logger="app.jobs.executor")
    store = Store(f"sqlite:///{tmp_path}/lab.db")
    store.create_all()
    pool = LocalProcessPool(2)
    executor = LocalJobExecutor(store, pool, lease_s=LEASE_S)
    executor.start()
    try:
        job_id = submit_batch(executor, make_entries(N), label="a worker killed")

        def busy_worker() -> int | None:
            running = pool.running()
            return next(iter(running)) if running and store.get_job(job_id).done >= 1 else None

        pid = wait_until(busy_worker, timeout=120, what="a worker grading mid-batch")
        os.kill(pid, signal.SIGSTOP)
        try:
            def frozen_with_the_last_item() -> tuple[int] | None:  # (index,): index 0 is a valid answer too
                tag = pool.running().get(pid)
                others = [it for it in store.items(job_id) if tag is None or it.idx != tag[1]]
                assert store.get_job(job_id).status not in TERMINAL, "the frozen worker held no item"
                return (tag[1],) if tag and all(it.status == GRADED for it in others) else None

            try:
                (victim,) = wait_until(frozen_with_the_last_item, timeout=120, what="every other item graded")
            except AssertionError as exc:
                items = [(it.idx, it.status, it.attempts, it.message) for it in store.items(job_id)]
                raise AssertionError(f"{exc}; pool {pool.running()}, items {items}") from None
            assert store.item(job_id, victim).status == "running"
        finally:
            with contextlib.suppress(ProcessLookupError):  # (gone already if the pool's time limit struck)
                os.kill(pid, signal.SIGKILL)
        final = wait(executor, job_id, timeout=120, poll=0.05)
        assert final.status == "done", final
        assert pid not in pool.worker_pids()
    finally:
        executor.shutdown()
        pool.shutdown()
    _check_stored_once(store, job_id, expected, {victim: 2})
    lost = [r.getMessage() for r in caplog.records if "lost its worker" in r.getMessage()]
    assert len(lost) == 1 and f"item {victim} of job {job_id}" in lost[0], lost
    assert f"worker process {pid} died (killed by signal SIGKILL)" in lost[0], lost
    store.close()


# -- a server process (b, d) ---------------------------------------------------------------------------------
class Server:
    """``python -m app`` on a SQLite data folder (inside ``prefix``, e.g. bwrap, if given), its output in a file."""

    def __init__(self, data: Path, log: Path, prefix: list[str] | None = None, pass_fds: tuple[int, ...] = (),
                 lease_s: float = LEASE_S):
        self.url, self.log = f"http://127.0.0.1:{free_port()}", log
        env = clean_env(LAB_DATA_DIR=str(data), LAB_DATABASE_URL=f"sqlite:///{data}/lab.db", LAB_WORKERS="2",
                        LAB_LEASE_S=str(lease_s), LAB_INSTRUCTOR_TOKEN=TOKEN)
        with log.open("w") as out:
            self.proc = subprocess.Popen([*(prefix or []), sys.executable, "-m", "app", "--port",
                                          self.url.rsplit(":", 1)[1]], cwd=ROOT, env=env, stdout=out,
                                         stderr=subprocess.STDOUT, pass_fds=pass_fds)

    def wait_ready(self) -> "Server":
        try:
            wait_for_server(self.proc, self.url)
        except AssertionError:
            raise AssertionError(f"the server did not start:\n{self.log.read_text()[-3000:]}") from None
        return self

    def get(self, path: str) -> httpx.Response:
        return httpx.get(self.url + path, headers=INSTRUCTOR, timeout=30)

    def upload(self, entries) -> str:
        """Post the entries as a zip to the instructor's batch endpoint; the job id."""
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            for e in entries:
                z.writestr(e.filename, e.source)
        r = httpx.post(f"{self.url}/api/instructor/batches", headers=INSTRUCTOR, timeout=60,
                       files={"file": ("class.zip", buf.getvalue(), "application/zip")})
        assert r.status_code == 202, r.text
        return r.json()["job_id"]

    def batch(self, job_id: str) -> dict:
        r = self.get(f"/api/instructor/batches/{job_id}")
        assert r.status_code == 200, r.text
        return r.json()

    def wait_batch_ended(self, job_id: str) -> dict:
        """Poll the batch until it has ended; its last answer."""
        def ended() -> dict | None:
            b = self.batch(job_id)
            return b if b["status"] in TERMINAL else None

        return wait_until(ended, timeout=180, what=f"batch {job_id} ending", poll=0.2)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            stop_process(self.proc)


def _check_recorded_once(server: Server, final: dict) -> None:
    """The ended batch's answer: done, nothing failed or stalled, each file recorded as one submission."""
    assert (final["status"], final["done"], final["failed"], final["total"]) == ("done", N, 0, N), final
    assert final["stalled"] == [] and final["recorded"] == N, final
    assert [x["status"] for x in final["results"]] == [GRADED] * N
    for e in make_entries(N):
        subs = server.get(f"/api/instructor/students/{e.student_id}/submissions").json()
        assert [s["origin"] for s in subs] == ["batch"], (e.student_id, subs)


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc/*/stat)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:  # gone meanwhile
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:  # the field after "(comm) state"
                out.append(int(d.name))
    return out


def _pool_workers(server_pid: int) -> list[int]:
    """A server's pool worker processes: the children of its multiprocessing fork server."""
    def is_forkserver(pid: int) -> bool:
        try:
            return b"multiprocessing.forkserver" in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return False

    return [w for f in _children(server_pid) if is_forkserver(f) for w in _children(f)]


# -- b. the server killed ------------------------------------------------------------------------------------
def test_the_server_killed_mid_batch_resumes_it_when_started_again(tmp_path, expected):
    """SIGKILL to the server (no shutdown at all) while it grades a batch uploaded through the instructor API;
    started again on the same data folder, it resumes the batch: the items graded before the kill are kept,
    those it was grading are graded once more, the others once."""
    data = tmp_path / "data"
    url = f"sqlite:///{data}/lab.db"
    first = Server(data, tmp_path / "first.log").wait_ready()
    try:
        job_id = first.upload(make_entries(N))
        store = Store(url)  # the server's own database, read beside it (WAL: a reader never blocks it)

        def mid_batch() -> bool:
            counts = store.count_items(job_id)
            return counts.get(GRADED, 0) >= 1 and counts.get("running", 0) >= 1

        wait_until(mid_batch, timeout=120, what="the server grading mid-batch")
        first.kill()
    finally:
        first.stop()
    # What the dead server left: nothing can change it now (only the server writes the database).
    left = {it.idx: it.status for it in store.items(job_id)}
    store.close()
    assert sum(s == GRADED for s in left.values()) < N, left
    running = [i for i, s in left.items() if s == "running"]

    # The dead server's 3 s leases run out on their own; the new server's are long, so that on a loaded runner
    # (its warm-up compiling beside two gradings) a late renewal cannot expire a lease it holds and count an
    # extra claim -- the attempts below are what the resume alone gives.
    second = Server(data, tmp_path / "second.log", lease_s=15.0).wait_ready()
    try:
        final = second.wait_batch_ended(job_id)
        _check_recorded_once(second, final)
    finally:
        second.stop()
    store = Store(url)
    _check_stored_once(store, job_id, expected, {i: 2 for i in running})
    store.close()


# -- c. database connections dropped --------------------------------------------------------------------------
def test_database_connections_dropped_mid_batch_lose_no_result(expected, caplog):
    """PostgreSQL: every connection of the store is terminated while the runner writes a result (held back by
    a table lock, so that the write is surely in flight). The write that was cut is tried again (backoff) and
    succeeds on a new connection; every item is stored once, none graded twice.

    Only this test's own connections are terminated: its store connects with an application_name of its own."""
    caplog.set_level(logging.WARNING, logger="app.jobs.executor")
    url = postgres_url_or_skip()
    name = f"lab-faults-{uuid.uuid4().hex[:10]}"
    app_url = make_url(url).update_query_dict({"application_name": name}).render_as_string(hide_password=False)
    admin = sqlalchemy.create_engine(url, isolation_level="AUTOCOMMIT")
    locker = sqlalchemy.create_engine(url)
    mine = "application_name = :name AND datname = current_database() AND pid <> pg_backend_pid()"

    def terminate(where: str = "true", **params) -> int:
        with admin.connect() as conn:
            return len(conn.execute(sqlalchemy.text(f"SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                                                    f"WHERE {mine} AND {where}"), {"name": name, **params}).all())

    with fresh_schema(url) as schema:
        store = Store(app_url, schema)
        store.create_all()
        pool = LocalProcessPool(2)
        executor = LocalJobExecutor(store, pool, lease_s=30.0)  # long: no lease may run out meanwhile
        executor.start()
        try:
            job_id = submit_batch(executor, make_entries(N), label="connections dropped")
            wait_until(lambda: store.get_job(job_id).done >= 1, timeout=120, what="the first item graded")
            with locker.connect() as lock:
                # Every write to the items table now waits: the runner's next result write is held in flight.
                lock.execute(sqlalchemy.text(f'LOCK TABLE "{schema}".job_items IN EXCLUSIVE MODE'))

                def result_write_waiting() -> int | None:
                    with admin.connect() as conn:
                        waiting = conn.execute(sqlalchemy.text(
                            f"SELECT pid, query FROM pg_stat_activity WHERE {mine} AND wait_event_type = 'Lock'"),
                            {"name": name}).all()
                    for pid, query in waiting:
                        if "SET status=" in query and "metrics=" in query:  # Store.finish_item's UPDATE
                            return pid
                        terminate("pid = :pid", pid=pid)  # a claim or a lease renewal: cut too, the runner goes on
                    return None

                wait_until(result_write_waiting, timeout=120, what="the runner writing a result")
                # the runner waits in that write, so nothing else is under way: every connection of the store
                # goes, the waiting one and the pool's idle ones (found dead by the pre-ping, replaced on use)
                assert terminate() >= 1
                lock.rollback()
            final = wait(executor, job_id, timeout=120, poll=0.05)
            assert final.status == "done", final
        finally:
            executor.shutdown()
            pool.shutdown()
        _check_stored_once(store, job_id, expected, {})
        store.close()
    admin.dispose()
    locker.dispose()
    refused = [r.getMessage() for r in caplog.records if r.getMessage().startswith("job runner: recording item")]
    # the cut write, logged once with the reason; written at the next try (0.5 s later: no second refusal)
    assert len(refused) == 1, refused
    assert f"of job {job_id} failed (" in refused[0] and "terminating connection" in refused[0], refused
    assert refused[0].endswith("trying again in 0.5 s"), refused


# -- d. the data volume full ---------------------------------------------------------------------------------
@needs_bwrap
def test_a_full_data_volume_mid_batch_loses_nothing(tmp_path, expected):
    """The server's data folder is a 24 MiB tmpfs (bubblewrap); a file fills it while the first items of a
    batch are being graded. While it is full, health answers 503 "degraded", the result writes are refused
    and the results kept (nothing fails, nothing is counted); once the file is removed, they are written and
    the batch ends, each file graded once."""
    data = tmp_path / "data"
    data.mkdir()
    r_info, w_info = os.pipe()
    prefix = [*BWRAP_ROOT, "--size", str(24 << 20), "--tmpfs", str(data), "--info-fd", str(w_info), "--"]
    server = Server(data, tmp_path / "server.log", prefix, pass_fds=(w_info,))
    os.close(w_info)
    try:
        with os.fdopen(r_info) as f:
            child = json.loads(f.read())["child-pid"]
        inside = Path(f"/proc/{child}/root") / str(data).lstrip("/")  # the server's view of its tmpfs
        server.wait_ready()
        # The pool's workers are frozen while the batch is submitted and the disk filled: the items the runner
        # claimed cannot be graded before the disk is full, so their results surely meet the full disk.
        def both_workers() -> list[int] | None:
            found = _pool_workers(child)
            return found if len(found) == 2 else None  # LAB_WORKERS=2, started with the server

        workers = wait_until(both_workers, timeout=60, what="the server's two pool workers")
        for pid in workers:
            os.kill(pid, signal.SIGSTOP)
        try:
            job_id = server.upload(make_entries(N))
            wait_until(lambda: server.batch(job_id)["status"] == "running", timeout=60, what="items claimed",
                       poll=0.1)
            filler = inside / "filler"
            with open(filler, "wb") as f:  # fill the server's disk to the last block
                try:
                    while True:
                        f.write(b"\0" * (1 << 20))
                        f.flush()
                except OSError:
                    pass
        finally:
            for pid in workers:
                os.kill(pid, signal.SIGCONT)
        refused = re.compile(rf"recording item (\d+) of job {job_id} failed \((.*)\); trying again")
        try:
            first = wait_until(lambda: refused.search(server.log.read_text()), timeout=120, poll=0.1,
                               what="a result write refused by the full disk")
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n{server.log.read_text()[-3000:]}") from None
        assert "full" in first.group(2), first.group(0)
        health = server.get("/api/health")
        assert health.status_code == 503, health.text
        body = health.json()
        assert body["status"] == "degraded" and body["database"]["writable"] is False, body
        assert "full" in body["database"]["reason"], body
        during = server.batch(job_id)  # nothing counted, nothing failed: the refused results are kept
        assert (during["status"], during["done"], during["failed"]) == ("running", 0, 0), during

        filler.unlink()
        final = server.wait_batch_ended(job_id)
        _check_recorded_once(server, final)
        assert server.get("/api/health").status_code == 200
        # The tmpfs goes with the server, and SQLite resolves /proc/PID/root to the host's path: read a copy,
        # taken while the server is idle (the batch has ended; no request is writing).
        copy = tmp_path / "copy"
        copy.mkdir()
        for f in ("lab.db", "lab.db-wal"):
            if (inside / f).exists():
                shutil.copyfile(inside / f, copy / f)
        store = Store(f"sqlite:///{copy}/lab.db")
        try:
            _check_stored_once(store, job_id, expected, {})  # the refused results were kept, not regraded
        finally:
            store.close()
    finally:
        server.stop()
