"""Shared helpers of the API, job and store tests (this module holds no tests itself)."""

from __future__ import annotations

import contextlib
import copy
import json
import os
import socket
import subprocess
import threading
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterator

warnings.filterwarnings("ignore", message=".*httpx2.*")  # starlette's TestClient nudging towards httpx2

from fastapi.testclient import TestClient  # noqa: E402

from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXERCISE = json.loads((ROOT / "exercises" / "programming_exercise" / "scenario.json").read_text())
TERMINAL = ("done", "cancelled", "failed")


def exercise(**changes: Any) -> dict[str, Any]:
    """The programming exercise's scenario with top-level fields changed."""
    doc = copy.deepcopy(EXERCISE)
    doc.update(changes)
    return doc


def settings_for(tmp_path: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {"database_url": f"sqlite:///{tmp_path}/lab.db", "workers": 2,
                              "run_time_limit_s": 60.0, "data_dir": str(tmp_path)}
    values.update(overrides)
    return Settings(**values)


@contextlib.contextmanager
def client_for(settings: Settings) -> Iterator[TestClient]:
    """A TestClient whose app has started (store, pool, job runner) and stops on exit."""
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        yield client


def wait_status(client: TestClient, url: str, headers: dict | None = None, timeout: float = 60.0,
                until: tuple[str, ...] = TERMINAL, poll: float = 0.05) -> dict:
    """Poll ``url`` (a job or batch status) until its ``status`` is one of ``until``; the last answer."""
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(url, headers=headers or {})
        assert r.status_code == 200, r.text
        status = r.json()
        if status["status"] in until:
            return status
        assert time.monotonic() < deadline, f"{url} did not reach {until} in {timeout} s: {status}"
        time.sleep(poll)


def wait_job(client: TestClient, job_id: str, timeout: float = 60.0, until: tuple[str, ...] = TERMINAL) -> dict:
    return wait_status(client, f"/api/jobs/{job_id}", timeout=timeout, until=until)


def wait_until(predicate: Callable[[], Any], timeout: float = 60.0, what: str = "the condition",
               poll: float = 0.02) -> Any:
    """Poll ``predicate()`` until it is truthy and return its value; fail after ``timeout`` s.

    For synchronising on state (a job running, a worker busy, a row written) instead of sleeping
    and hoping: the deadline is generous because it only bounds a failure, never a pass.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        assert time.monotonic() < deadline, f"{what} did not happen within {timeout} s"
        time.sleep(poll)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def live_server(settings: Settings, app: Any = None) -> Iterator[str]:
    """A real uvicorn server on a free loopback port, in a thread; yields its base URL.

    ``app`` (default: a new ``create_app(settings)``) lets a test keep a handle on the served app,
    e.g. to watch its worker pool.
    """
    import uvicorn

    port = free_port()
    app = app if app is not None else create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(30)


def postgres_url() -> str | None:
    """A reachable PostgreSQL URL (LAB_TEST_POSTGRES_URL, else the local server as postgres or root), or None."""
    import sqlalchemy

    candidates = [os.environ["LAB_TEST_POSTGRES_URL"]] if os.environ.get("LAB_TEST_POSTGRES_URL") else [
        "postgresql+psycopg://postgres@127.0.0.1:5432/test", "postgresql+psycopg://root@127.0.0.1:5432/test"]
    for url in candidates:
        try:
            engine = sqlalchemy.create_engine(url, connect_args={"connect_timeout": 3})
            with engine.connect() as conn:
                conn.execute(sqlalchemy.text("select 1"))
            engine.dispose()
            return url
        except Exception:
            continue
    return None


def postgres_url_or_skip() -> str:
    """:func:`postgres_url`, else skip the test -- or fail it under CI=true, where the server must be there."""
    import pytest

    url = postgres_url()
    if url is None:
        reason = ("PostgreSQL is not reachable at 127.0.0.1:5432 (database test, user postgres or root; "
                  "or set LAB_TEST_POSTGRES_URL)")
        if os.environ.get("CI") == "true":
            pytest.fail(reason + " -- required under CI")
        pytest.skip(reason)
    return url


@contextlib.contextmanager
def fresh_schema(url: str, prefix: str = "lab_test") -> Iterator[str]:
    """The name of a PostgreSQL schema no other run uses, dropped with everything in it afterwards."""
    import uuid

    import sqlalchemy

    schema = f"{prefix}_{uuid.uuid4().hex[:12]}"
    try:
        yield schema
    finally:
        engine = sqlalchemy.create_engine(url)
        with engine.begin() as conn:
            conn.execute(sqlalchemy.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        engine.dispose()


def clean_env(**extra: str) -> dict[str, str]:
    """This process's environment without any LAB_* setting, plus ``extra``: for a child ``python -m app``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("LAB_")}
    env.update(extra)
    return env


def path_without_bwrap(bindir: Path) -> str:
    """A PATH (``bindir``, made here) with what the sandbox's rlimits level may use, but no bubblewrap."""
    import shutil

    bindir.mkdir(parents=True, exist_ok=True)
    for tool in ("prlimit", "kill"):
        found = shutil.which(tool)
        if found and not (bindir / tool).exists():
            os.symlink(found, bindir / tool)
    return str(bindir)


def wait_for_server(proc: "subprocess.Popen", url: str, timeout: float = 120.0) -> None:
    """Poll ``url``/api/health until the child server answers (any status); fail if it exits first."""
    import httpx

    deadline = time.monotonic() + timeout
    while True:
        assert proc.poll() is None, (proc.stderr.read()[-2000:] if proc.stderr else "the server exited")
        try:
            httpx.get(f"{url}/api/health", timeout=5)
            return
        except httpx.TransportError:
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.1)


def stop_process(proc: "subprocess.Popen") -> None:
    """SIGTERM, then SIGKILL after 30 s."""
    proc.terminate()
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)
