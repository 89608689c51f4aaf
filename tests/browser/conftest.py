"""Browser tests: the real server (uvicorn, temporary database) and Debian's Chromium driven by Playwright.

Without Chromium (/usr/bin/chromium) or the ``playwright`` package the tests
are skipped, except under CI (``CI=true``), where a missing browser is a
failure. Screenshots go to ``tests/browser/artifacts/`` (git-ignored).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Iterator

import pytest

CHROMIUM = os.environ.get("LAB_CHROMIUM", "/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
REPO = Path(__file__).resolve().parents[2]
#: Flags for Debian's Chromium headless as root, with no network (see docs / stack notes):
#: SwiftShader for WebGL, and no background traffic to unreachable Google services.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader"]


#: The instructor credential of the test server (random per test session).
INSTRUCTOR_TOKEN = "browser-test-" + secrets.token_hex(16)


def _missing_browser() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is not installed (pip install playwright; never `playwright install`)"
    if not (os.path.exists(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        return f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    return None


def _require_browser() -> None:
    why = _missing_browser()
    if why is None:
        return
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"browser tests cannot run in CI: {why}")
    pytest.skip(why)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def run_server(**extra_env: str) -> Iterator[str]:
    """A real server (uvicorn in a subprocess) with a temporary SQLite database; yields its base URL.

    ``extra_env`` is added to the server's environment (e.g. a PATH without bubblewrap)."""
    tmp = tempfile.mkdtemp(prefix="lab-browser-")
    port = _free_port()
    env = dict(os.environ, LAB_DATABASE_URL=f"sqlite:///{tmp}/lab.db", LAB_WORKERS="2", LAB_RESUME_JOBS="false",
               LAB_INSTRUCTOR_TOKEN=INSTRUCTOR_TOKEN, LAB_DATA_DIR=tmp, **extra_env)
    log = open(Path(tmp) / "server.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(port),
                             "--log-level", "warning"], cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            with urllib.request.urlopen(f"{url}/api/health", timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            log.close()
            raise RuntimeError(f"the server did not start: {(Path(tmp) / 'server.log').read_text()[-2000:]}")
        time.sleep(0.2)
    try:
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture(scope="session")
def server() -> Iterator[str]:
    """Base URL of a real server (uvicorn in a subprocess) with a temporary SQLite database."""
    _require_browser()
    with run_server() as url:
        # Warm up: the worker processes start (and import numpy, scipy ...) right after the server does;
        # one tiny simulation waits for a worker, so page timings do not measure that start-up.
        tiny = {"model": {"name": "one_link_arm"}, "controller": {"name": "computed_torque"},
                "trajectory": {"type": "setpoint", "q": [0.1]}, "duration": 0.05, "servo_rate": 100}
        req = urllib.request.Request(f"{url}/api/simulations", json.dumps(tiny).encode(),
                                     {"content-type": "application/json"})
        for path in ("/api/chapter", "/api/presets"):
            urllib.request.urlopen(f"{url}{path}", timeout=30).read()
        try:  # numba may be compiling its kernels (minutes on a busy machine): not fatal here
            urllib.request.urlopen(req, timeout=150).read()
        except OSError:
            pass
        yield url


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    _require_browser()
    from playwright.sync_api import sync_playwright

    # Playwright gives each launch a fresh temporary profile (the --user-data-dir of the notes)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture()
def page(browser: object) -> Iterator[object]:
    """A fresh 1280x800 page; ``page.console_errors`` collects console errors and page errors."""
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.console_errors = errors
    try:
        yield pg
    finally:
        ctx.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def instructor_token() -> str:
    return INSTRUCTOR_TOKEN


@pytest.fixture(scope="session")
def api_call():
    """:func:`api` (a plain request to the test server) for tests."""
    return api


def api(server: str, method: str, path: str, body: object = None, *, token: str | None = None,
        content_type: str = "application/json") -> object:
    """One request to the test server (Bearer token: no session, no CSRF); the parsed JSON answer."""
    data = None
    headers = {"accept": "application/json"}
    if body is not None:
        data = body if isinstance(body, bytes) else body.encode() if isinstance(body, str) else json.dumps(body).encode()
        headers["content-type"] = content_type
    if token:
        headers["authorization"] = f"Bearer {token}"
    req = urllib.request.Request(f"{server}{path}", data=data, headers=headers, method=method)
    with urllib.request.urlopen(req, timeout=120) as r:
        text = r.read().decode()
    return json.loads(text) if text else None
