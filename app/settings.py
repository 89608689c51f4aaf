"""Server settings, read from the environment with the prefix ``LAB_``.

=====================  ==================================  ===========================================
environment variable   default                             meaning
=====================  ==================================  ===========================================
LAB_DATABASE_URL       ``sqlite:///./data/lab.db``          SQLAlchemy URL of the job database; the
                                                           SQLite file's directory is created on start.
                                                           PostgreSQL: ``postgresql+psycopg://user@host/db``
LAB_WORKERS            ``os.cpu_count()``                  simulation worker processes
LAB_MAX_TICKS          200 000 (``app.sim.scenario``)      most integration steps (duration x rate x
                                                           substeps) one run may take
LAB_MAX_SWEEP_RUNS     10 000                              most runs one sweep may generate
LAB_MAX_REQUEST_BYTES  2 000 000                           largest request body; larger ones get 413
LAB_RUN_TIME_LIMIT_S   120                                 wall-clock limit of one run; a run over it
                                                           is stopped and reported failed ("time limit")
LAB_MAX_POINTS         10 000                              most samples a simulation response may ask for
LAB_RESUME_JOBS        true                                resume interrupted jobs on start-up
LAB_HOST / LAB_PORT    127.0.0.1 / 8000                    where ``python -m app serve`` listens
LAB_INSTRUCTOR_TOKEN   (none: generated at first start)    the instructor's credential; when unset, one is
                                                           generated into ``<data dir>/instructor_token``
LAB_DATA_DIR           the SQLite file's folder, or        where generated secrets are kept
                       ``./data``
LAB_SESSION_LIFETIME_S 43 200 (12 h)                       lifetime of a browser session
LAB_API_TOKEN_LIFETIME_S 7 776 000 (90 days)               lifetime of an API token
LAB_LOGIN_MAX_FAILURES 5 per id, 20 per client address     failed sign-ins allowed per window (then 429)
LAB_LOGIN_WINDOW_S     900                                 the window of the sign-in rate limit [s]
LAB_GRADING_THREADS    2                                   submissions graded at the same time
LAB_GRADING_BACKEND    ``local``                           batch/regrade jobs: ``local`` process pool or
                                                           ``celery`` workers (docs/course-operations.md)
=====================  ==================================  ===========================================
"""

from __future__ import annotations

import os
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.sim.scenario import MAX_TICKS

__all__ = ["Settings", "DEFAULT_DATABASE_URL"]

#: Relative to the working directory the server is started from.
DEFAULT_DATABASE_URL = "sqlite:///./data/lab.db"


class Settings(BaseSettings):
    """Everything the server can be configured with (see the module docstring)."""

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
    instructor_token: str | None = Field(None, min_length=16, repr=False,
                                         description="instructor credential (generated into the data dir if unset)")
    data_dir: str | None = Field(None, description="folder for generated secrets (default: the SQLite file's "
                                                   "folder, else ./data)")
    session_lifetime_s: float = Field(43_200.0, gt=0, description="lifetime of a browser session [s]")
    api_token_lifetime_s: float = Field(7_776_000.0, gt=0, description="lifetime of an API token [s]")
    login_max_failures: int = Field(5, ge=1, description="failed sign-ins per student id per window")
    login_max_failures_per_client: int = Field(20, ge=1, description="failed sign-ins per client address per window")
    login_window_s: float = Field(900.0, gt=0, description="window of the sign-in rate limit [s]")
    grading_threads: int = Field(2, ge=1, le=64, description="submissions graded at the same time")
    grading_backend: Literal["local", "celery"] = Field(
        "local", description="where batch and regrade jobs run: the server's process pool, or Celery workers "
                             "(app.jobs.CeleryJobExecutor; broker LAB_CELERY_BROKER_URL)")

    @field_validator("database_url")
    @classmethod
    def _not_empty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("database_url must not be empty")
        return v
