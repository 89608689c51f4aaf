"""X-Forwarded-For is believed only from the proxies the operator lists (LAB_TRUSTED_PROXIES, default none).

uvicorn's own default trusts it from 127.0.0.1, so a client behind any local proxy could rotate the header
and dodge the per-address sign-in limit. The real ``python -m app`` server is started both ways; the
per-address limit (3 failures here) shows which address the server took.
"""

from __future__ import annotations

import subprocess
import sys

import httpx

from test_api_support import ROOT, clean_env, free_port, stop_process, wait_for_server


def _start(tmp_path, **extra: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = clean_env(LAB_DATA_DIR=str(tmp_path), LAB_DATABASE_URL=f"sqlite:///{tmp_path}/lab.db", LAB_WORKERS="1",
                    LAB_LOGIN_MAX_FAILURES_PER_CLIENT="3", LAB_LOGIN_MAX_FAILURES="100", **extra)
    proc = subprocess.Popen([sys.executable, "-m", "app", "--port", str(port)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{port}"
    wait_for_server(proc, url)
    return proc, url


def _login(url: str, forwarded_for: str) -> int:
    return httpx.post(f"{url}/api/auth/login", json={"student_id": "nobody", "code": "guess"},
                      headers={"X-Forwarded-For": forwarded_for}, timeout=30).status_code


def test_forwarded_for_is_ignored_by_default(tmp_path):
    proc, url = _start(tmp_path / "a")
    try:
        assert [_login(url, f"10.9.9.{i}") for i in range(3)] == [401, 401, 401]
        assert _login(url, "10.9.9.99") == 429  # all from 127.0.0.1, whatever the header said
    finally:
        stop_process(proc)


def test_forwarded_for_is_believed_from_a_listed_proxy(tmp_path):
    proc, url = _start(tmp_path / "b", LAB_TRUSTED_PROXIES="127.0.0.1")
    try:
        assert [_login(url, f"10.9.9.{i}") for i in range(4)] == [401] * 4  # four clients behind the proxy
        assert [_login(url, "10.9.9.50") for _ in range(4)] == [401, 401, 401, 429]
    finally:
        stop_process(proc)


def test_https_from_a_listed_proxy_makes_the_session_cookie_secure(tmp_path):
    token = "proxy-test-instructor-token-0123456789"
    proc, url = _start(tmp_path / "c", LAB_TRUSTED_PROXIES="127.0.0.1", LAB_INSTRUCTOR_TOKEN=token)
    try:
        r = httpx.post(f"{url}/api/auth/login", json={"instructor_token": token},
                       headers={"X-Forwarded-Proto": "https", "X-Forwarded-For": "10.9.9.7"}, timeout=30)
        assert r.status_code == 200, r.text
        cookies = r.headers.get_list("set-cookie")
        assert cookies and all("secure" in c.lower() for c in cookies), cookies
    finally:
        stop_process(proc)
