"""Sign-in limits shared by several server processes through Redis (LAB_RATE_LIMIT_STORAGE).

With ``memory://`` (the default) each process counts failed sign-ins on its own, so N processes give an
attacker N times the attempts; with ``redis://...`` the (id, address) and per-address limits and the
per-id failure delay are counted once for all of them. An unreachable Redis fails closed: sign-in answers
503 with the reason, never 500 and never unlimited attempts.

The Redis tests use the local server (127.0.0.1:6379, or LAB_TEST_REDIS_URL) with a key prefix of their
own, deleted afterwards; without Redis they skip, under CI=true they fail.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from app.course.auth import (FailureDelay, LimitStorage, RateLimiter, RateLimitUnavailable, SharedFailureDelay,
                             SharedRateLimiter)
from app.settings import Settings
from test_api_support import ROOT, clean_env, client_for, free_port, settings_for, stop_process, wait_for_server

REDIS_URL = os.environ.get("LAB_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
#: Nothing listens on port 1: a Redis that cannot be reached.
DOWN = "redis://127.0.0.1:1/0"
ROSTER = "student_id,name,email\ns1,Ada Lovelace,ada@example.org\ns2,Alan Turing,alan@example.org\n"
TOKEN = "instructor-token-for-shared-limits"


def _redis_or_skip() -> str:
    import redis

    try:
        redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3).ping()
    except Exception as exc:  # noqa: BLE001 - any failure means: no usable Redis here
        reason = f"Redis is not reachable at {REDIS_URL} ({type(exc).__name__}: {exc}); set LAB_TEST_REDIS_URL"
        if os.environ.get("CI") == "true":
            pytest.fail(reason + " -- required under CI")
        pytest.skip(reason)
    return REDIS_URL


@pytest.fixture
def redis_prefix():
    """(Redis URL, a key prefix of this test's own); the prefix's keys are deleted afterwards."""
    import redis

    url = _redis_or_skip()
    prefix = f"test-signin-{uuid.uuid4().hex[:12]}"
    yield url, prefix
    r = redis.Redis.from_url(url)
    keys = list(r.scan_iter(match=f"{prefix}:*"))
    if keys:
        r.delete(*keys)
    r.close()


def _allowed_before_limited(limiters, key: str) -> int:
    """Failures an attacker gets counted for ``key`` sending each attempt to the next limiter (server) that
    still lets it try, until none does."""
    n = 0
    while True:
        open_ = [lim for lim in limiters if lim.retry_after(key) == 0]
        if not open_:
            return n
        open_[n % len(open_)].fail(key)
        n += 1
        assert n < 100, "never limited"


# -- the limiters themselves ------------------------------------------------------------------------------
def test_two_processes_on_one_redis_share_the_count(redis_prefix):
    """Failures spread over two processes (two LimitStorage objects, as two servers make) reach the limit at
    the same total as on one; with memory:// each process allows its own."""
    url, prefix = redis_prefix
    a, b = LimitStorage(url, prefix), LimitStorage(url, prefix)
    assert a.shared and b.shared
    pa, pb = a.rate_limiter("pair", 5, 900), b.rate_limiter("pair", 5, 900)
    assert isinstance(pa, SharedRateLimiter)
    assert _allowed_before_limited([pa], "one") == 5
    assert _allowed_before_limited([pa, pb], "spread") == 5
    assert 899 < pa.retry_after("spread") <= 900 and 899 < pb.retry_after("spread") <= 900
    assert pb.retry_after("other") == 0
    # another prefix (another course on the same Redis) has counts of its own
    assert LimitStorage(url, prefix + "-other").rate_limiter("pair", 5, 900).retry_after("spread") == 0
    # a success resets the pair on every process
    pb.reset("spread")
    assert pa.retry_after("spread") == 0
    # memory://: per process, so two processes let twice the failures through
    ma, mb = LimitStorage("memory://"), LimitStorage("memory://")
    assert not ma.shared
    la, lb = ma.rate_limiter("pair", 5, 900), mb.rate_limiter("pair", 5, 900)
    assert isinstance(la, RateLimiter) and isinstance(ma.failure_delay("id", 5, 900), FailureDelay)
    assert _allowed_before_limited([la, lb], "spread") == 10


def test_the_failure_delay_is_shared(redis_prefix):
    """Failures for a student id on process A make process B wait: 1 s after the free ones, then 2 s."""
    url, prefix = redis_prefix
    da = LimitStorage(url, prefix).failure_delay("id", 5, 900)
    db = LimitStorage(url, prefix).failure_delay("id", 5, 900)
    assert isinstance(db, SharedFailureDelay)
    for _ in range(4):
        da.fail("student:s1")
    assert db.retry_after("student:s1") == 0
    da.fail("student:s1")
    assert 0 < db.retry_after("student:s1") <= 1.0
    db.fail("student:s1")
    assert 1.0 < da.retry_after("student:s1") <= 2.0
    assert db.retry_after("student:s2") == 0
    db.reset("student:s1")
    assert da.retry_after("student:s1") == 0


def test_redis_holds_digests_not_ids_or_addresses(redis_prefix):
    import redis

    url, prefix = redis_prefix
    storage = LimitStorage(url, prefix)
    storage.rate_limiter("pair", 5, 900).fail("student:s1|203.0.113.7")
    storage.failure_delay("id", 5, 900).fail("student:s1")
    keys = [k.decode() for k in redis.Redis.from_url(url).scan_iter(match=f"{prefix}:*")]
    assert len(keys) == 3, keys  # the pair's failures; the id's failures and its newest failure
    assert not any("s1" in k or "203.0.113.7" in k for k in keys), keys


@pytest.mark.parametrize("backend", ["limits-memory", "redis"])
def test_shared_limits_slide_with_the_window(backend, request):
    """The moving window forgets a failure one window after it (checked in real time, window 1 s), on
    limits' MemoryStorage (no Redis needed) and on Redis."""
    from limits.storage import MemoryStorage

    if backend == "redis":
        url, prefix = request.getfixturevalue("redis_prefix")
        storage = LimitStorage(url, prefix).storage("pair")
    else:
        storage = MemoryStorage()
    lim = SharedRateLimiter(2, 0.4, storage)  # rounded up to 1 s
    assert lim.window_s == 1
    # Only lower bounds on elapsed time are asserted: a loaded machine makes every wait longer.
    t0 = time.monotonic()
    lim.fail("k")
    lim.fail("k")
    first = lim.retry_after("k")
    assert 0 < first <= 1.05, first  # limited until the failures leave the window
    time.sleep(first + 0.05)
    assert lim.retry_after("k") == 0  # forgotten ...
    assert time.monotonic() - t0 >= 0.95  # ... but not before one window had passed
    lim.fail("k")
    assert lim.retry_after("k") == 0  # one failure in the window is below the limit of 2
    lim.fail("k")
    assert 0 < lim.retry_after("k") <= 1.05
    lim.clear()
    assert lim.retry_after("k") == 0


def test_unreachable_redis_raises_rate_limit_unavailable():
    storage = LimitStorage(DOWN, "nowhere")
    for lim in (storage.rate_limiter("pair", 5, 900), storage.failure_delay("id", 5, 900)):
        with pytest.raises(RateLimitUnavailable, match="LAB_RATE_LIMIT_STORAGE"):
            lim.retry_after("k")
        with pytest.raises(RateLimitUnavailable):
            lim.fail("k")


# -- the settings -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("url", ["memcached://127.0.0.1:11211", "127.0.0.1:6379", "redis://:hunter2@h:99999/0",
                                 "redis://:hunter2@/0", "redis://h:6379/x", "memory://somewhere"])
def test_a_bad_storage_url_is_a_settings_error_naming_the_variable(url):
    with pytest.raises(ValidationError) as info:
        Settings(rate_limit_storage=url)
    msg = info.value.errors()[0]["msg"]  # what `python -m app` prints (never the value itself)
    assert "LAB_RATE_LIMIT_STORAGE" in msg and "hunter2" not in msg


def test_good_storage_urls_and_the_key_prefix():
    for url in ("memory://", "redis://127.0.0.1:6379/1", "rediss://:pw@redis.example.edu:6380/0",
                "redis+unix:///run/redis/redis.sock"):
        assert Settings(rate_limit_storage=url).rate_limit_storage == url
    assert "pw@" not in repr(Settings(rate_limit_storage="redis://:pw@h:6379/0"))
    with pytest.raises(ValidationError, match="LAB_RATE_LIMIT_KEY_PREFIX"):
        Settings(rate_limit_key_prefix="a*b")


def test_the_server_refuses_to_start_with_a_bad_storage_url():
    env = clean_env(LAB_RATE_LIMIT_STORAGE="memcached://user:hunter2@127.0.0.1:11211")
    r = subprocess.run([sys.executable, "-m", "app", "settings"], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("LAB_RATE_LIMIT_STORAGE: ") and "hunter2" not in r.stderr, r.stderr


# -- through the app --------------------------------------------------------------------------------------
def _roster(client: TestClient) -> dict[str, str]:
    r = client.post("/api/instructor/roster", content=ROSTER, headers={"content-type": "text/csv",
                                                                      "Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 200, r.text
    return {s["student_id"]: s["code"] for s in r.json()["students"]}


def _login(client: TestClient, **body) -> httpx.Response:
    return client.post("/api/auth/login", json=body)


def test_two_app_instances_share_limits_and_delay(tmp_path, redis_prefix):
    """Two apps (two servers sharing one database) on one Redis: an attacker alternating between them gets
    the limit once, not twice; the student, elsewhere, waits the shared per-id delay and then signs in."""
    url, prefix = redis_prefix
    settings = settings_for(tmp_path, workers=1, instructor_token=TOKEN, rate_limit_storage=url,
                            rate_limit_key_prefix=prefix)
    with client_for(settings) as c1, client_for(settings) as c2:
        codes = _roster(c1)
        servers = [c1, c2]
        limit = settings.login_max_failures
        for i in range(limit):
            assert _login(servers[i % 2], student_id="s1", code="guess").status_code == 401
        for c in servers:  # the attacker's (id, address) pair is blocked on both, even with the right code
            r = _login(c, student_id="s1", code=codes["s1"])
            assert r.status_code == 429 and 0 < int(r.headers["Retry-After"]) <= 900, r.text
        # the student from another address: the per-id delay (1 s after `limit` failures) holds on both
        students = [TestClient(c.app, client=("127.0.0.2", 40000), raise_server_exceptions=False) for c in servers]
        r = _login(students[1], student_id="s1", code=codes["s1"])
        assert r.status_code == 429 and int(r.headers["Retry-After"]) == 1, r.text
        time.sleep(1.05)
        assert _login(students[0], student_id="s1", code=codes["s1"]).status_code == 200
        # the success reset the per-id delay everywhere: another wrong guess is a plain 401
        assert _login(students[1], student_id="s1", code="guess").status_code == 401
        # the instructor: wrong tokens spread over both block only the attacker's address, on both
        for i in range(limit):
            assert _login(servers[i % 2], instructor_token="wrong-token-" * 2).status_code == 401
        assert [_login(c, instructor_token=TOKEN).status_code for c in servers] == [429, 429]
        assert _login(students[1], instructor_token=TOKEN).status_code == 200


def test_unreachable_redis_fails_closed_with_503(tmp_path):
    """Sign-in answers 503 with the reason for every attempt, right or wrong (no credential is checked, so
    no attempt is unlimited); the rest of the app, and the instructor's bearer token, keep working."""
    settings = settings_for(tmp_path, workers=1, instructor_token=TOKEN, rate_limit_storage=DOWN)
    with client_for(settings) as c:
        codes = _roster(c)  # a bearer token is not a sign-in: no rate limit involved
        answers = [_login(c, student_id="s1", code="guess") for _ in range(settings.login_max_failures * 3)]
        answers += [_login(c, student_id="s1", code=codes["s1"]), _login(c, instructor_token=TOKEN)]
        for r in answers:
            assert r.status_code == 503, r.text
            assert "LAB_RATE_LIMIT_STORAGE" in r.json()["message"] and int(r.headers["Retry-After"]) > 0
            assert r.json()["detail"][0]["type"] == "unavailable"
        assert "127.0.0.1:1" not in answers[0].text  # the reason names the setting, not the server's address
        assert c.get("/api/exercises").status_code == 200


def test_a_failure_that_cannot_be_counted_is_503_not_401(tmp_path):
    """Redis failing between the check and the count of a failure: 503, so no wrong guess goes uncounted
    as an ordinary 401; a right one still signs in (its reset is only logged)."""
    from limits.errors import StorageError
    from limits.storage import MemoryStorage

    class CountingFails(MemoryStorage):
        def acquire_entry(self, *args, **kwargs):
            raise StorageError(ConnectionError("Redis went away"))

        def clear(self, key):
            raise StorageError(ConnectionError("Redis went away"))

    settings = settings_for(tmp_path, workers=1, instructor_token=TOKEN)
    with client_for(settings) as c:
        codes = _roster(c)
        svc = c.app.state.course
        svc.sign_in.pair_limiter = SharedRateLimiter(5, 900, CountingFails())
        r = _login(c, student_id="s1", code="guess")
        assert r.status_code == 503 and "LAB_RATE_LIMIT_STORAGE" in r.json()["message"], r.text
        assert _login(c, student_id="s1", code=codes["s1"]).status_code == 200


def _server(tmp: Path, port: int, url: str, prefix: str) -> subprocess.Popen:
    tmp.mkdir(parents=True, exist_ok=True)
    env = clean_env(LAB_DATA_DIR=str(tmp), LAB_DATABASE_URL=f"sqlite:///{tmp}/lab.db", LAB_WORKERS="1",
                    LAB_INSTRUCTOR_TOKEN=TOKEN, LAB_RATE_LIMIT_STORAGE=url, LAB_RATE_LIMIT_KEY_PREFIX=prefix)
    return subprocess.Popen([sys.executable, "-m", "app", "--port", str(port)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_two_server_processes_share_the_limit(tmp_path, redis_prefix):
    """Two real `python -m app` processes with LAB_RATE_LIMIT_STORAGE=redis://...: wrong instructor tokens
    sent to each in turn are limited after LAB_LOGIN_MAX_FAILURES (5) in all, not 5 per process."""
    url, prefix = redis_prefix
    ports = [free_port(), free_port()]
    procs = [_server(tmp_path / f"host{i}", port, url, prefix) for i, port in enumerate(ports)]
    try:
        urls = [f"http://127.0.0.1:{port}" for port in ports]
        for proc, base in zip(procs, urls):
            wait_for_server(proc, base)

        def login(base: str, token: str) -> int:
            return httpx.post(f"{base}/api/auth/login", json={"instructor_token": token}, timeout=30).status_code

        assert [login(urls[i % 2], "wrong-token-" * 2) for i in range(5)] == [401] * 5
        assert [login(base, "wrong-token-" * 2) for base in urls] == [429, 429]
        assert [login(base, TOKEN) for base in urls] == [429, 429]  # the pair is blocked on both servers
    finally:
        for proc in procs:
            stop_process(proc)


def test_health_says_whether_the_sign_in_store_answers(tmp_path, redis_prefix):
    """/api/health: memory:// counts in the process; a shared Redis that answers is fine; one that does not
    puts the server in "degraded" (sign-in is refused meanwhile), without a 503 (the database is fine)."""
    url, prefix = redis_prefix
    for storage, shared, available in (("memory://", False, True), (url, True, True), (DOWN, True, False)):
        settings = settings_for(tmp_path / storage.split(":")[0] / str(available), workers=1,
                                instructor_token=TOKEN, rate_limit_storage=storage, rate_limit_key_prefix=prefix)
        with client_for(settings) as c:
            r = c.get("/api/health")
            assert r.status_code == 200, r.text
            body = r.json()
            assert body["sign_in"]["shared"] is shared and body["sign_in"]["available"] is available, body
            if not available:
                assert body["status"] == "degraded" and "LAB_RATE_LIMIT_STORAGE" in body["sign_in"]["reason"]
