"""Every setting of the app, read from the environment with the prefix ``LAB_``.

This module is the one place where environment variables are declared: no
other module reads ``os.environ`` for a setting (``tests/test_settings.py``
fails when one does). ``docs/settings.md`` lists each variable with its
default and effect; it is generated from these fields
(``python -m app settings --markdown``) and a test keeps it equal to them.

:class:`SandboxSettings` holds what the confinement of student code needs
(the sandbox layer reads only these); :class:`Settings` adds the server's.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.sim.scenario import MAX_TICKS

__all__ = ["Settings", "SandboxSettings", "settings_markdown", "DEFAULT_DATABASE_URL", "SANDBOX_LEVELS", "UnconfinedRefused"]

#: Relative to the working directory the server is started from.
DEFAULT_DATABASE_URL = "sqlite:///./data/lab.db"


#: Values of LAB_SANDBOX_LEVEL: the confinement student code must get.
SANDBOX_LEVELS = ("bubblewrap", "auto", "rlimits")


class UnconfinedRefused(ValueError):
    """LAB_GRADER_RUNNER=unconfined without LAB_ALLOW_UNCONFINED_GRADING=true."""


class SandboxSettings(BaseSettings):
    """How student code is confined (``app.sandbox``, docs/security.md)."""

    model_config = SettingsConfigDict(env_prefix="LAB_", frozen=True, extra="ignore")

    sandbox_level: Literal["bubblewrap", "auto", "rlimits"] = Field(
        "bubblewrap",
        description="confinement student code needs: `bubblewrap` (namespaces; without them nothing is graded "
                    "and the API answers 503), `auto` (bubblewrap, else the weaker rlimits-only level: an "
                    "opt-in for development machines), `rlimits` (rlimits only: tests of that level)")
    sandbox_uid_base: int = Field(2_147_000_000, ge=1000, lt=2**32 - 1,
                                  description="first of the unprivileged uids sandbox workers get when the "
                                              "server runs as root")
    sandbox_uid_count: int = Field(1000, ge=1, le=1_000_000,
                                   description="how many such uids (at most this many workers at once)")
    sandbox_spares: int = Field(2, ge=0, le=64,
                                description="sandbox workers each grading process keeps started ahead of demand "
                                            "(confined, no student code yet; each serves one submission), so a "
                                            "check does not wait for a worker to start; 0 turns this off")
    grading_lanes: int = Field(2, ge=1, le=16,
                               description="sandbox processes one grading runs its checks in side by side, at most; "
                                           "a grading takes fewer while other gradings of the same process run "
                                           "(about one lane per core in all), and a batch or regrade item takes "
                                           "one (its neighbours keep the other cores busy)")
    grader_runner: Literal["sandbox", "unconfined"] = Field(
        "sandbox",
        description="`sandbox` (confined, the default) or `unconfined`: student code runs as a plain child "
                    "process WITHOUT ANY CONFINEMENT (it can read the solutions and the database); refused "
                    "unless LAB_ALLOW_UNCONFINED_GRADING=true")
    allow_unconfined_grading: bool = Field(
        False, description="allow LAB_GRADER_RUNNER=unconfined (only for trusted code, e.g. the "
                           "instructor's own reference solutions on a laptop)")

    def unconfined(self) -> bool:
        """True when student code is to run unconfined; raises :class:`UnconfinedRefused` if not allowed."""
        if self.grader_runner != "unconfined":
            return False
        if not self.allow_unconfined_grading:
            raise UnconfinedRefused("LAB_GRADER_RUNNER=unconfined turns off the confinement of student code; "
                                    "it is refused unless LAB_ALLOW_UNCONFINED_GRADING=true is set too")
        return True


class Settings(SandboxSettings):
    """Everything the server can be configured with (docs/settings.md)."""

    model_config = SettingsConfigDict(env_prefix="LAB_", frozen=True, extra="ignore")

    database_url: str = Field(DEFAULT_DATABASE_URL, description="SQLAlchemy database URL (SQLite or PostgreSQL)")
    database_schema: str | None = Field(None, description="PostgreSQL schema for the tables (default: the search path)")
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=256,
                         description="number of simulation worker processes")
    max_ticks: int = Field(MAX_TICKS, ge=1, le=MAX_TICKS,
                           description=f"most integration steps per run (at most the library's {MAX_TICKS})")
    max_sweep_runs: int = Field(10_000, ge=1, le=1_000_000, description="most runs per sweep")
    max_request_bytes: int = Field(2_000_000, ge=1_000, description="largest accepted request body [bytes]")
    run_time_limit_s: float = Field(120.0, gt=0, description="wall-clock limit of one simulation run [s]")
    max_points: int = Field(10_000, ge=2, description="most samples a simulation response may ask for")
    resume_jobs: bool = Field(True, description="re-queue the unfinished items of interrupted jobs on start-up")
    host: str = Field("127.0.0.1", description="address `python -m app serve` binds to")
    port: int = Field(8000, ge=0, le=65535, description="port `python -m app serve` listens on")
    frame_ancestors: str = Field(
        "'none'", description="who may show the pages in a frame (CSP frame-ancestors): `'none'` (the "
                              "default), or space-separated origins, e.g. an LMS's `https://canvas.example.edu`")
    trusted_proxies: str = Field(
        "", description="comma-separated addresses (or CIDR ranges) of reverse proxies whose X-Forwarded-For "
                        "and X-Forwarded-Proto `python -m app` believes; empty (the default): none, the "
                        "client address is the TCP peer's")
    instructor_token: str | None = Field(None, min_length=16, repr=False,
                                         description="instructor credential (generated into the data dir if unset)")
    data_dir: str | None = Field(None, description="folder for generated secrets (default: the SQLite file's "
                                                   "folder, else ./data)")
    session_lifetime_s: float = Field(43_200.0, gt=0, description="lifetime of a browser session [s]")
    api_token_lifetime_s: float = Field(7_776_000.0, gt=0, description="lifetime of an API token [s]")
    login_max_failures: int = Field(5, ge=1, description="failed sign-ins per (student id or instructor, client address) pair "
                                                   "per window, then 429 for that pair; beyond it, failures for a "
                                                   "student id from any address add a growing delay (at most 60 s)")
    login_max_failures_per_client: int = Field(20, ge=1, description="failed sign-ins per client address per window")
    login_window_s: float = Field(900.0, gt=0, description="window of the sign-in rate limit [s] (with a Redis "
                                                           "LAB_RATE_LIMIT_STORAGE: rounded up to whole seconds)")
    rate_limit_storage: str = Field(
        "memory://", repr=False,
        description="where the sign-in limits count failures: `memory://` (each server process on its own: "
                    "with several processes or hosts an attacker gets as many attempts per process) or a Redis "
                    "URL, `redis://[:password@]host:port/db` (also `rediss://`, `redis+unix:///path`): every "
                    "process and host using it shares the counts and delays. If that Redis cannot be reached, "
                    "sign-in answers 503 (fails closed); nothing else depends on it")
    rate_limit_key_prefix: str = Field(
        "lab-signin", description="prefix of the sign-in limits' keys in that Redis (letters, digits, `.`, `_`, "
                                  "`-`): servers of one course share it; another course on the same Redis needs "
                                  "its own")
    grading_threads: int = Field(2, ge=1, le=64, description="interactive gradings (submissions and runs from "
                                                             "the exercise page or the API) at the same time; "
                                                             "batch and regrade jobs use the LAB_WORKERS processes "
                                                             "instead, never these threads (docs/performance.md)")
    anonymous_grading_threads: int | None = Field(
        None, ge=1, le=64,
        description="of those, how many anonymous runs may hold at once; with two or more grading threads never "
                    "all of them (larger values are lowered to LAB_GRADING_THREADS - 1), so a signed-in "
                    "submission never waits behind anonymous code; with one thread it waits at most one "
                    "anonymous run (at most LAB_ANONYMOUS_TIME_LIMIT_S)")
    anonymous_time_limit_s: float = Field(
        10.0, gt=0, le=600,
        description="time budget of an anonymous run of the visible checks [s] (the grader's time_limit; at most "
                    "the exercise's own); signed-in runs and submissions get the exercise's limit")
    anonymous_queue_max: int = Field(10, ge=0, le=10_000,
                                     description="anonymous runs waiting for a grader at most; one more gets 429 "
                                                 "(the anonymous share is full) with Retry-After")
    grading_queue_max: int = Field(100, ge=1, le=100_000,
                                   description="gradings waiting for a grader at most (all kinds; one in flight "
                                               "per student and per anonymous client address); one more gets 503 "
                                               "with Retry-After")
    grading_backend: Literal["local", "celery"] = Field(
        "local", description="where batch and regrade jobs run: the server's process pool, or Celery workers "
                             "(app.jobs.CeleryJobExecutor; broker LAB_CELERY_BROKER_URL)")

    celery_broker_url: str = Field("redis://127.0.0.1:6379/0",
                                   description="Celery broker of the grading workers (LAB_GRADING_BACKEND=celery)")
    celery_queue: str = Field("lab-jobs", min_length=1, description="queue the grading items are sent to and "
                                                                   "consumed from")
    celery_visibility_timeout_s: float = Field(
        360.0, gt=0, le=86_400,
        description="Redis visibility timeout of the grading messages [s]: a message a worker took but did not "
                    "acknowledge (the worker died) is delivered again after this long; keep it above the longest "
                    "item's hard time limit (the longest exercise limit, 240 s, + 30 s margin + 15 s), so a "
                    "message is not delivered twice while its item is still being graded")
    celery_hard_limit_margin_s: float = Field(
        15.0, gt=0, le=3600,
        description="time a Celery item gets after its soft time limit (an exception in the task, which records "
                    "the item as failed) before its hard limit, when the worker kills the pool process [s]; an "
                    "item killed so is tried again when its lease expires, at most LAB_LEASE_MAX_ATTEMPTS times")
    lease_s: float = Field(
        60.0, gt=0, le=3600,
        description="lease of a job item being graded [s], renewed every third of it while the item runs; an "
                    "item whose worker (or server) died goes back to pending, and is sent again, at most this "
                    "long after, on every backend")
    lease_max_attempts: int = Field(3, ge=1, le=100,
                                    description="an item whose lease expired this many times (its worker lost "
                                                "each time) fails instead of being tried again")
    stall_s: float = Field(
        900.0, gt=0,
        description="`grade-batch` gives up (exit status 3, naming the unfinished items) after this long without "
                    "progress [s] (`--stall-timeout` overrides it); the job itself is left as it is; the "
                    "instructor page also lists a batch's items running longer than this as stalled")

    def resolved_data_dir(self) -> Path:
        """The folder for generated secrets: LAB_DATA_DIR, else the SQLite file's folder, else ./data."""
        if self.data_dir:
            return Path(self.data_dir).expanduser()
        from sqlalchemy.engine import make_url

        u = make_url(self.database_url)
        db = u.database or ""
        if u.get_backend_name() == "sqlite" and db and db != ":memory:" and not db.startswith("file:"):
            return Path(db).expanduser().resolve().parent
        return Path("data")

    @field_validator("frame_ancestors")
    @classmethod
    def _sources(cls, v: str) -> str:
        # it goes into a response header: only CSP source expressions, never ';' or a line break
        parts = v.split()
        ok = parts and all(p in ("'none'", "'self'") or re.fullmatch(r"https?://[A-Za-z0-9.*-]+(:[0-9]{1,5})?", p)
                           for p in parts)
        if not ok or ("'none'" in parts and len(parts) > 1):
            raise ValueError("frame_ancestors must be 'none', 'self' or space-separated origins such as "
                             "https://lms.example.edu")
        return " ".join(parts)

    @field_validator("rate_limit_storage")
    @classmethod
    def _limit_storage(cls, v: str) -> str:
        # only the form (nothing connects here); the messages never repeat the URL, which may hold a password
        v = v.strip()
        allowed = ("memory:// (each process counts on its own) or a Redis URL such as redis://127.0.0.1:6379/1 "
                   "(also rediss:// for TLS, redis+unix:///path/to/redis.sock)")
        scheme, sep, rest = v.partition("://")
        scheme = scheme.lower()
        if not sep or scheme not in ("memory", "redis", "rediss", "redis+unix"):
            got = f"scheme {scheme!r}" if sep else "no scheme://"
            raise ValueError(f"LAB_RATE_LIMIT_STORAGE must be {allowed}; got {got}")
        if scheme == "memory":
            if rest:
                raise ValueError("LAB_RATE_LIMIT_STORAGE=memory:// takes nothing after the scheme")
            return "memory://"
        u = urlsplit(v)
        if scheme == "redis+unix":
            if not u.path.strip("/"):
                raise ValueError("LAB_RATE_LIMIT_STORAGE: redis+unix:// needs the socket's path, e.g. "
                                 "redis+unix:///run/redis/redis.sock")
            return v
        try:
            u.port
        except ValueError:
            raise ValueError("LAB_RATE_LIMIT_STORAGE: the port of the Redis URL is not a number from 0 to 65535"
                             ) from None
        if not u.hostname:
            raise ValueError("LAB_RATE_LIMIT_STORAGE: the Redis URL needs a host, e.g. redis://127.0.0.1:6379/1")
        if u.path.strip("/") and not u.path.strip("/").isdigit():
            raise ValueError("LAB_RATE_LIMIT_STORAGE: the path of a Redis URL is the database number, e.g. "
                             "redis://127.0.0.1:6379/1")
        return v

    @field_validator("rate_limit_key_prefix")
    @classmethod
    def _key_prefix(cls, v: str) -> str:
        if not re.fullmatch(r"[A-Za-z0-9._-]{1,64}", v):
            raise ValueError("LAB_RATE_LIMIT_KEY_PREFIX must be 1 to 64 letters, digits, '.', '_' or '-'")
        return v

    @field_validator("database_url")
    @classmethod
    def _not_empty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("database_url must not be empty")
        return v


def _default_text(name: str, field: Any) -> str:
    if name == "workers":
        return "the number of CPUs"
    if name == "instructor_token":
        return "(none: generated at first start into `<data dir>/instructor_token`)"
    if name == "data_dir":
        return "the SQLite file's folder, else `./data`"
    if name == "database_schema":
        return "(none: the search path)"
    if name == "anonymous_grading_threads":
        return "half of LAB_GRADING_THREADS, rounded up (at most LAB_GRADING_THREADS - 1, at least 1)"
    d = field.default
    if isinstance(d, bool):
        return "true" if d else "false"
    return f"`{d}`" if d not in (None, "") else "(none)"


def settings_markdown() -> str:
    """The settings table of docs/settings.md: one row per LAB_* variable, from the fields above."""
    lines = ["| variable | default | meaning |", "|---|---|---|"]
    for name, field in Settings.model_fields.items():
        desc = (field.description or "").replace("|", "\\|")
        lines.append(f"| `LAB_{name.upper()}` | {_default_text(name, field)} | {desc} |")
    return "\n".join(lines) + "\n"
