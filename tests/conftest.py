"""Fixtures shared by the test files (helpers that are not fixtures live in test_api_support.py)."""

from __future__ import annotations

import pytest

from app.store import Store

from test_api_support import fresh_schema, postgres_url_or_skip


@pytest.fixture(params=["sqlite", "postgresql"])
def backend(request, tmp_path):
    """(url, schema) of an empty database: a SQLite file, or a fresh PostgreSQL schema (dropped afterwards).

    PostgreSQL is the local server (127.0.0.1:5432, database test); unreachable, the test is skipped,
    except under CI=true, where it fails.
    """
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path}/store.db", None
        return
    url = postgres_url_or_skip()
    with fresh_schema(url) as schema:
        yield url, schema


@pytest.fixture
def store(backend):
    """A created, empty :class:`app.store.Store` on each backend; closed afterwards."""
    s = Store(*backend)
    s.create_all()
    yield s
    s.close()
