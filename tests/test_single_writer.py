"""One server per SQLite file (issue 18, item 4): a second server on the same database file refuses to start
with one line and exit status 3, the first keeps serving, and a killed server leaves no stale lock.

The lock is ``flock`` on ``<database>.lock`` (app/store/writer_lock.py): the kernel drops it with the
process, however that ends.
"""

from __future__ import annotations

import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from test_api_support import ROOT, clean_env, client_for, free_port, settings_for, stop_process, wait_for_server

from app.store import writer_lock
from app.store.writer_lock import WriterLockBusy


def _env(data: Path) -> dict[str, str]:
    return clean_env(LAB_DATA_DIR=str(data), LAB_DATABASE_URL=f"sqlite:///{data}/lab.db", LAB_WORKERS="1")


def _start(data: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app", "--port", str(port)], cwd=ROOT, env=_env(data),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return proc, f"http://127.0.0.1:{port}"


def _holder(path: Path) -> subprocess.Popen:
    """Another process that holds ``path``'s lock until it is killed."""
    code = ("import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o600); "
            "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, b'%d\\n' % os.getpid()); print('held', flush=True); "
            "time.sleep(600)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_server_on_one_sqlite_file_refuses_and_a_killed_one_leaves_no_lock(tmp_path):
    data = tmp_path / "data"
    first, url = _start(data)
    try:
        wait_for_server(first, url)
        lock = data / "lab.db.lock"
        assert stat.S_IMODE(lock.stat().st_mode) == 0o600
        assert lock.read_text().strip() == str(first.pid)

        t0 = time.monotonic()
        port = free_port()
        second = subprocess.run([sys.executable, "-m", "app", "--port", str(port)], cwd=ROOT, env=_env(data),
                                capture_output=True, text=True, timeout=120)
        took = time.monotonic() - t0
        lines = [x for x in second.stderr.splitlines() if x.strip()]
        assert second.returncode == 3, (second.returncode, second.stderr[-2000:])
        assert len(lines) == 1, second.stderr[-2000:]
        line = lines[0]
        assert line.startswith("cannot start: ") and str(data / "lab.db") in line, line
        assert f"pid {first.pid}" in line and "PostgreSQL" in line, line
        assert took < 60, f"the refusal took {took:.1f} s"
        with pytest.raises(httpx.TransportError):  # it never listened
            httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=2)

        r = httpx.get(f"{url}/api/health", timeout=30)  # the first one is untouched
        assert r.status_code == 200 and r.json()["database"]["writable"], r.text
        assert first.poll() is None
    finally:
        first.send_signal(signal.SIGKILL)  # no shutdown at all: the lock must go with the process
        first.wait(30)

    third, url = _start(data)
    try:
        wait_for_server(third, url)
        assert httpx.get(f"{url}/api/health", timeout=30).status_code == 200
        assert (data / "lab.db.lock").read_text().strip() == str(third.pid)
    finally:
        stop_process(third)


def test_the_app_lifespan_takes_the_lock_and_refuses_when_another_process_holds_it(tmp_path):
    settings = settings_for(tmp_path, workers=1)
    lock = tmp_path / "lab.db.lock"
    holder = _holder(lock)
    try:
        with pytest.raises(WriterLockBusy) as err:
            writer_lock.check_free(settings.database_url)
        assert f"pid {holder.pid}" in str(err.value) and str(tmp_path / "lab.db") in str(err.value)
        with pytest.raises(WriterLockBusy):
            with client_for(settings):
                pass
    finally:
        holder.kill()
        holder.wait(10)
    with client_for(settings) as c:  # the holder is gone: free again, and now this process holds it
        assert c.get("/api/health").status_code == 200
        holder = subprocess.run([sys.executable, "-c", "import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDWR); "
                                 "fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)", str(lock)], capture_output=True)
        assert holder.returncode != 0 and b"BlockingIOError" in holder.stderr
    writer_lock.check_free(settings.database_url)  # released when the app stopped


def test_one_process_may_hold_the_lock_twice_and_postgres_takes_none(tmp_path):
    url = f"sqlite:///{tmp_path}/sub/lab.db"
    a = writer_lock.acquire(url)
    b = writer_lock.acquire(url)  # re-entrant in one process: two apps in one test process share it
    assert a is not None and b is not None and (tmp_path / "sub").is_dir()
    a.release()
    a.release()  # twice is once
    probe = [sys.executable, "-c", "import sys; from app.store.writer_lock import check_free; check_free(sys.argv[1])",
             url]
    assert subprocess.run(probe, cwd=ROOT, capture_output=True).returncode != 0  # b still holds it
    b.release()
    assert subprocess.run(probe, cwd=ROOT, capture_output=True).returncode == 0
    assert writer_lock.acquire("postgresql+psycopg://lab@db.example.org/lab") is None
    assert writer_lock.acquire("sqlite://") is None and writer_lock.acquire("sqlite:///:memory:") is None
    writer_lock.check_free("postgresql+psycopg://lab@db.example.org/lab")
