"""Browser tests: the real server (uvicorn, temporary database) and Debian's Chromium driven by Playwright.

Without Chromium (/usr/bin/chromium) or the ``playwright`` package the tests
are skipped, except under CI (``CI=true``), where a missing browser is a
failure. Screenshots go to ``tests/browser/artifacts/`` (git-ignored).
"""

from __future__ import annotations

import json
import urllib.request
from typing import Iterator

import pytest

from browser_support import (ARTIFACTS, CHROMIUM, CHROMIUM_ARGS, INSTRUCTOR_TOKEN, REPO,  # noqa: F401
                             _require_browser, painted, run_server)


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
