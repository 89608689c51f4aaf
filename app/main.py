"""The web application: ``create_app(settings)``, and ``app`` for ``uvicorn app.main:app``.

The module-level ``app`` is built on first access (with settings from the
``LAB_`` environment variables), so importing this module has no side effects.
"""

from __future__ import annotations

import logging
import sys
import textwrap
from contextlib import asynccontextmanager
from typing import Any, AsyncIterator

from fastapi import FastAPI
from fastapi.middleware.gzip import GZipMiddleware
from fastapi_offline import FastAPIOffline

from app.api.errors import install_error_handlers
from app.api.exercise_routes import install_course
from app.api.lti_routes import install_lti
from app.api.middleware import BodyGuard, SecurityHeaders
from app.api.pages import install_pages
from app.api.routes import router
from app.api.service import Services, _version
from app.settings import Settings
from app.store import writer_lock
from app.store.preflight import StorageError

__all__ = ["create_app"]

_DESCRIPTION = """Simulate the control laws of *Nonlinear control of manipulators* (Craig, ch. 10).

* `GET /api/models`, `/api/controllers`, `/api/trajectories`: what a scenario may use;
* `POST /api/simulations`: run one scenario document;
* `POST /api/sweeps`, then `GET /api/jobs/{id}` and `/api/jobs/{id}/results`: parameter sweeps.

Errors are JSON `{"message", "detail"}`; the message names the field.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the FastAPI application; the store, worker pool and job runner start with its lifespan.

    Parameters
    ----------
    settings
        Server settings; default: read from the ``LAB_*`` environment variables.
    """
    settings = settings or Settings()
    services = Services(settings)
    refusal: dict[str, str] = {}  # the one line of a StorageError that stopped the start-up

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # One server process per SQLite file, first (app/store/writer_lock.py): a second server, or a
        # second `uvicorn --workers N` worker, stops here before it resumes the other one's job items.
        refusal.clear()
        try:
            lock = writer_lock.acquire(settings.database_url)
        except StorageError as exc:
            refusal["line"] = f"cannot start: {exc}"
            raise
        try:
            _announce_sandbox()
            try:
                services.start()
            except StorageError as exc:
                refusal["line"] = f"cannot start: {exc}"
                raise
            course.start(services.store, services.executor)
            lti.start()  # the score passback worker, and its hook on recorded submissions
            try:
                yield
            finally:
                lti.stop()
                course.stop()
                services.stop()
        finally:
            if lock is not None:
                lock.release()

    # FastAPIOffline: the /docs and /redoc pages with Swagger UI / ReDoc served from the installed package,
    # not from a CDN (a classroom may be offline).
    app = FastAPIOffline(title="Nonlinear Control Lab", version=_version(), description=_DESCRIPTION,
                         lifespan=lifespan)
    app.state.settings = settings
    app.state.services = services
    install_error_handlers(app)
    app.include_router(router)
    course = install_course(app, settings)
    lti = install_lti(app, course)
    install_pages(app)
    # Compressed answers for clients that ask (every browser): plotly's bundle is 4.7 MB, 1.7 MB gzipped,
    # which matters on a classroom's shared Wi-Fi. Level 1 costs a 150 kB simulation response 1.5 ms (to
    # 59 kB) and the PUMA's 305 kB one 2.8 ms (to 107 kB); level 3 took twice that for 3-5 % less.
    app.add_middleware(GZipMiddleware, minimum_size=2048, compresslevel=1)
    app.add_middleware(BodyGuard, max_bytes=settings.max_request_bytes)
    app.add_middleware(SecurityHeaders, frame_ancestors=settings.frame_ancestors)
    app.add_middleware(_OneLineStartupRefusal, refusal=refusal)
    logging.getLogger("app").setLevel(logging.INFO)
    return app


class _OneLineStartupRefusal:
    """ASGI: a start-up stopped by a :class:`StorageError` is reported as its one line, not a traceback.

    (Starlette sends the lifespan's traceback as the ``lifespan.startup.failed`` message, which uvicorn
    logs; ``python -m app`` checks the storage before uvicorn starts, this covers ``uvicorn app.main:app``,
    its ``--workers N`` and a race between the preflight and the lifespan.) Uvicorn then exits with
    status 3; with ``--workers N`` its parent process stops too.
    """

    def __init__(self, app: Any, refusal: dict[str, str]):
        self.app, self.refusal = app, refusal

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "lifespan":
            await self.app(scope, receive, send)
            return

        async def send_one_line(message: Any) -> None:
            if message.get("type") == "lifespan.startup.failed" and "line" in self.refusal:
                message = {**message, "message": self.refusal["line"]}
            await send(message)

        await self.app(scope, receive, send_one_line)


def _announce_sandbox() -> None:
    """Say at start-up, in a few short lines, whether and how student code is confined (docs/security.md)."""
    from app.grading import grading_availability

    status = grading_availability(refresh=True)
    if status["available"]:
        head = f"grading: student code runs under {status['level']}"
        if status["level"] == "bubblewrap":
            head += " (own namespaces, no network, seccomp, rlimits)"
    else:
        head = "grading: UNAVAILABLE, nothing will be graded or recorded"
    lines = [head]
    if not status["available"] or status["level"] != "bubblewrap":
        lines += textwrap.wrap(status["reason"], 96, initial_indent="  ", subsequent_indent="  ")
    lines.append("  details: GET /api/health, docs/security.md")
    print("\n".join(lines), file=sys.stderr, flush=True)


def __getattr__(name: str) -> Any:
    # Lazy module attribute: `uvicorn app.main:app` builds the app on first access.
    if name == "app":
        global app
        app = create_app()
        return app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
