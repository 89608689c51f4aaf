"""What the browser tests share besides fixtures: the Chromium to drive, the test servers, small waits.

Kept out of conftest.py so that test modules can import it by name (``from browser_support import ...``).
"""

from __future__ import annotations

import contextlib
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


def wait_js(page: object, expression: str, arg: object = None, timeout: float = 30_000,
            poll_ms: float = 50) -> object:
    """Wait until the JavaScript ``expression`` (or function of ``arg``) is truthy; its value.

    Instead of Playwright's ``wait_for_function``, whose predicate runs through eval inside the page and
    so is refused by the pages' Content-Security-Policy (no 'unsafe-eval'): this polls with
    ``page.evaluate``, which DevTools runs outside the page's policy."""
    deadline = time.monotonic() + timeout / 1000.0
    error = None
    while True:
        try:
            value = page.evaluate(expression) if arg is None else page.evaluate(expression, arg)
        except Exception as exc:  # noqa: BLE001 - e.g. an object the page has not made yet
            value, error = None, exc
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"{expression!r} did not become true within {timeout:g} ms"
                               + (f" (last error: {error})" if error else ""))
        page.wait_for_timeout(poll_ms)  # a polling interval on state, not a fixed wait for it


def painted(page: object) -> None:
    """Wait until the browser has drawn two more frames (what was just changed is on screen): for
    screenshots after a seek or a resize, instead of a fixed sleep."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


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
