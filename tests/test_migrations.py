"""Schema changes go through Alembic migrations (app/store/migrate.py, app/store/migrations/; issue 20).

Every test runs on SQLite (a file under tmp_path) and on the local PostgreSQL server (127.0.0.1:5432,
database ``test``) in a schema of its own (``backend`` fixture, conftest.py; skipped without the server,
failed under CI=true). What is checked:

* a fresh database upgraded from nothing has exactly the tables, columns, indexes and constraints that
  ``Base.metadata.create_all`` makes (compared through SQLAlchemy's inspector);
* a database made by the code before migrations (tables, rows, no ``alembic_version``; from the first
  release, without the late columns and tables, or from the last one) is adopted: rows kept, late columns
  and tables added, stamped at head; a second start changes nothing and sends one query;
* a revision this code does not know stops the start with one line naming it, and changes nothing;
* the models and the head migration agree (autogenerate finds no difference), and a model change without
  a migration is caught; ``python -m app db revision`` writes the missing migration;
* several processes starting at once on one database all succeed and migrate it once;
* a failing migration leaves nothing behind (transactional DDL), and a rebuilt parent table on SQLite does
  not cascade into its children's rows.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Column, Integer, String, Table, create_engine, event, func, insert, inspect, select, text

import app.store.migrate as migrate
from app.store import Store
from app.store.course_models import StudentRow, SubmissionRow
from app.store.models import Base, JobItemRow, JobRow
from test_api_support import ROOT, clean_env, fresh_schema

HEAD = migrate.head_revisions()
#: The revision a test adds after the real head (in a copy of the scripts: ``scripts`` fixture).
NEXT = f"{int(HEAD[-1]) + 1:04d}"
#: The tables of the code before migrations: the baseline's, in its order (later revisions add others).
BASELINE_TABLES = tuple(name for name, _ in migrate._script().get_revision("0001").module.TABLES)


# -- helpers ----------------------------------------------------------------------------------

def _q(store: Store, table: str) -> str:
    return f'"{store.schema}"."{table}"' if store.schema else f'"{table}"'


def snapshot(store: Store) -> dict[str, Any]:
    """The store's tables as the inspector sees them, without ``alembic_version``: per table, its columns
    (type, nullability, default), primary key, foreign keys, indexes and unique constraints."""
    out: dict[str, Any] = {}
    with store.engine.connect() as conn:
        insp = inspect(conn)
        for t in sorted(insp.get_table_names(schema=store.schema)):
            if t == migrate.VERSION_TABLE:
                continue
            out[t] = {
                "columns": {c["name"]: (str(c["type"]), c["nullable"], c.get("default")) for c in
                            insp.get_columns(t, schema=store.schema)},
                "pk": insp.get_pk_constraint(t, schema=store.schema)["constrained_columns"],
                "fks": sorted((tuple(f["constrained_columns"]), f["referred_table"], tuple(f["referred_columns"]),
                               (f.get("options") or {}).get("ondelete")) for f in
                              insp.get_foreign_keys(t, schema=store.schema)),
                "indexes": sorted((i["name"], tuple(i["column_names"]), bool(i["unique"])) for i in
                                  insp.get_indexes(t, schema=store.schema)
                                  if not i.get("duplicates_constraint")),
                "uniques": sorted((u["name"], tuple(u["column_names"])) for u in
                                  insp.get_unique_constraints(t, schema=store.schema)),
            }
    return out


def versions(store: Store) -> list[str]:
    with store.engine.connect() as conn:
        return sorted(conn.execute(text(f"SELECT version_num FROM {_q(store, migrate.VERSION_TABLE)}")).scalars())


@pytest.fixture
def reference(backend, tmp_path):
    """A store made the old way, ``Base.metadata.create_all``, on the same server (another file or schema)."""
    url, schema = backend
    if schema is None:
        s = Store(f"sqlite:///{tmp_path}/reference.db")
        Base.metadata.create_all(s.engine)
        yield s
        s.close()
        return
    with fresh_schema(url) as other:
        s = Store(url, other)
        Base.metadata.create_all(s.engine)
        yield s
        s.close()


def make_legacy(url: str, schema: str | None, release: str = "first") -> None:
    """A database as the code before migrations left it, with rows: ``create_all``, no ``alembic_version``.

    ``release="first"``: as the first release made it and later ones left it (``create_all`` only creates
    missing tables): without the columns added afterwards (``Store.ADDED_COLUMNS``) and without the tables
    of later releases. ``"last"``: as the last release before migrations made it (the full schema).
    """
    s = Store(url, schema)
    Base.metadata.create_all(s.engine, tables=[Base.metadata.tables[t] for t in BASELINE_TABLES])
    with s.engine.begin() as conn:
        if release == "first":
            for table, column, _ in Store.ADDED_COLUMNS:
                conn.execute(text(f'ALTER TABLE {_q(s, table)} DROP COLUMN "{column}"'))
            for table in ("job_capabilities", "store_probe"):
                conn.execute(text(f"DROP TABLE {_q(s, table)}"))
        # Core inserts of the columns the first release had (JobRow's table would name the late ones)
        conn.execute(insert(JobRow.__table__), [
            {"id": f"job{i}", "kind": "grading", "task": "builtins:dict", "status": "done", "spec": {"n": i},
             "total": 2, "done": 2, "failed": 0, "created_at": 100.0 + i, "updated_at": 101.0 + i,
             "elapsed_s": 1.5} for i in range(3)])
        conn.execute(insert(JobItemRow.__table__), [
            {"job_id": f"job{i}", "idx": k, "params": {"k": k}, "payload": {"p": [1, 2]}, "status": "ok",
             "message": "", "metrics": {"rms": 0.5}, "attempts": 1} for i in range(3) for k in range(2)])
        conn.execute(insert(StudentRow.__table__), [
            {"student_id": f"s{i}", "name": f"Student {i}", "last_name": "L", "first_name": "F",
             "email": f"s{i}@example.edu", "code_hash": "scrypt$x", "created_at": 5.0} for i in range(4)])
        conn.execute(insert(SubmissionRow.__table__), [
            {"id": f"sub{i}", "exercise_id": "exercise_10_10", "student_id": f"s{i}", "submitted_at": 7.0,
             "graded_at": 8.0, "score": 0.5 * i, "max_score": 2.0, "source": f"print({i})",
             "report": {"checks": [i]}, "origin": "web", "regraded": False} for i in range(4)])
    with s.engine.connect() as conn:
        assert migrate.VERSION_TABLE not in inspect(conn).get_table_names(schema=schema)
    s.close()


def count_statements(store: Store) -> list[str]:
    """The SQL statements ``store``'s engine sends from now on (a list filled by an event listener)."""
    sent: list[str] = []
    event.listen(store.engine, "before_cursor_execute",
                 lambda conn, cursor, statement, *a: sent.append(statement))
    return sent


@pytest.fixture
def scripts(tmp_path, monkeypatch):
    """A copy of the migrations directory that the test may add revisions to (the caches follow it)."""
    copy = tmp_path / "migrations"
    shutil.copytree(migrate.MIGRATIONS_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(migrate, "MIGRATIONS_DIR", copy)
    migrate._graph.cache_clear()
    migrate._script.cache_clear()
    yield copy / "versions"
    monkeypatch.undo()
    migrate._graph.cache_clear()
    migrate._script.cache_clear()


def add_revision(versions_dir: Path, rev: str, down: str, body: str) -> None:
    # The body is indented on its own: substituted into a template that is dedented afterwards, its
    # second and later lines would set the common margin and break the file.
    head = textwrap.dedent(f'''\
        """A revision made by a test."""
        import sqlalchemy as sa
        from alembic import op

        revision = "{rev}"
        down_revision = "{down}"
        branch_labels = None
        depends_on = None


        def upgrade() -> None:
        ''')
    tail = "\n\ndef downgrade() -> None:\n    pass\n"
    (versions_dir / f"{rev}_test.py").write_text(head + textwrap.indent(textwrap.dedent(body).strip("\n"), "    ")
                                                 + "\n" + tail)
    migrate._graph.cache_clear()
    migrate._script.cache_clear()


# -- (a) a fresh database -----------------------------------------------------------------------

def test_a_fresh_database_gets_what_create_all_makes(backend, reference):
    store = Store(*backend)
    result = migrate.upgrade(store)
    assert result.before is None and result.after == HEAD and not result.adopted
    assert versions(store) == list(HEAD)
    got, want = snapshot(store), snapshot(reference)
    assert sorted(got) == sorted(want) == sorted(Base.metadata.tables)
    for table in want:
        assert got[table] == want[table], table
    store.close()


def test_the_tables_live_in_the_store_schema(backend):
    """PostgreSQL: every table, alembic_version included, is in the store's schema and nothing is in public."""
    url, schema = backend
    if schema is None:
        pytest.skip("SQLite has no schemas")
    engine = create_engine(url)
    with engine.connect() as conn:
        before = set(inspect(conn).get_table_names(schema="public"))
    store = Store(url, schema)
    store.create_all()
    with engine.connect() as conn:
        assert set(inspect(conn).get_table_names(schema=schema)) == {*Base.metadata.tables, migrate.VERSION_TABLE}
        assert set(inspect(conn).get_table_names(schema="public")) == before
    engine.dispose()
    store.close()


# -- (b) a database made before migrations ------------------------------------------------------

@pytest.mark.parametrize("release", ["first", "last"])
def test_a_database_made_before_migrations_is_adopted_with_every_row(backend, reference, release):
    url, schema = backend
    make_legacy(url, schema, release)
    store = Store(url, schema)
    assert migrate.state(store).describe().startswith("none: the tables were made before migrations")
    store.create_all()  # what the server's start-up check runs
    assert versions(store) == list(HEAD)
    assert snapshot(store) == snapshot(reference)  # late columns, late tables and indexes all there
    # every row, with its values
    jobs = store.list_jobs()
    assert sorted(j.id for j in jobs) == ["job0", "job1", "job2"]
    assert store.get_job("job1").spec == {"n": 1} and store.get_job("job1").backend is None
    assert [(it.idx, it.params, it.metrics, it.lease_owner) for it in store.items("job2")] == [
        (0, {"k": 0}, {"rms": 0.5}, None), (1, {"k": 1}, {"rms": 0.5}, None)]
    with store.engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(StudentRow.__table__)).scalar() == 4
        reports = dict(conn.execute(select(SubmissionRow.id, SubmissionRow.report)).all())
    assert reports == {f"sub{i}": {"checks": [i]} for i in range(4)}
    # and the new columns and tables work
    job = store.create_job("grading", "builtins:dict", [({}, {})], backend="celery")
    assert store.claim_item(job, 0, "w", 5.0).lease_owner == "w" and store.get_job(job).backend == "celery"
    store.set_capability(job, "d" * 64)
    assert store.capability_digest(job) == "d" * 64
    store.close()


# -- (c) a second start ------------------------------------------------------------------------

def test_a_second_start_is_a_no_op_of_one_query(backend):
    store = Store(*backend)
    store.create_all()
    before = snapshot(store)
    sent = count_statements(store)
    result = migrate.upgrade(store)
    assert not result.changed and result.after == HEAD
    store.create_all()
    assert len(sent) == 2, sent  # one SELECT of alembic_version per check, no DDL, no lock
    assert all(s.lstrip().upper().startswith("SELECT") for s in sent), sent
    assert snapshot(store) == before and versions(store) == list(HEAD)
    store.close()


@pytest.mark.timing
def test_the_no_op_check_costs_milliseconds(backend):
    store = Store(*backend)
    store.create_all()
    store.create_all()
    n = 50
    t = time.perf_counter()
    for _ in range(n):
        store.create_all()
    per_check = (time.perf_counter() - t) / n
    assert per_check < 0.02, f"{per_check * 1e3:.1f} ms per no-op check"
    store.close()


def test_the_revision_graph_read_without_alembic_is_alembics():
    """The fast path's heads (read from the files, no alembic import) are what Alembic itself finds."""
    script = migrate._script()
    assert migrate.head_revisions() == tuple(sorted(script.get_heads()))
    assert migrate.known_revisions() == {s.revision for s in script.walk_revisions()}
    assert len(migrate.head_revisions()) == 1, "two heads: merge them (alembic merge) before release"


# -- (d) a database newer than the code ----------------------------------------------------------

def _from_the_future(store: Store) -> None:
    store.create_all()
    with store.engine.begin() as conn:
        conn.execute(text(f"UPDATE {_q(store, migrate.VERSION_TABLE)} SET version_num = '9999_future'"))


def test_an_unknown_revision_stops_with_one_line_naming_it(backend):
    store = Store(*backend)
    _from_the_future(store)
    before = snapshot(store)
    with pytest.raises(migrate.SchemaVersionError) as exc:
        store.create_all()
    line = str(exc.value)
    assert "\n" not in line and "9999_future" in line and HEAD[-1] in line, line
    assert "newer version" in line
    assert snapshot(store) == before and versions(store) == ["9999_future"]
    st = migrate.state(store)
    assert st.unknown == ("9999_future",) and not st.at_head
    store.close()


def test_the_server_refuses_a_newer_database_in_one_line(backend, tmp_path):
    url, schema = backend
    store = Store(url, schema)
    _from_the_future(store)
    store.close()
    env = clean_env(LAB_DATA_DIR=str(tmp_path), LAB_DATABASE_URL=url, LAB_WORKERS="1",
                    **({"LAB_DATABASE_SCHEMA": schema} if schema else {}))
    r = subprocess.run([sys.executable, "-m", "app", "--port", "1"], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 3 and len(lines) == 1, (r.returncode, r.stderr[-2000:])
    assert lines[0].startswith("cannot start: the database (") and "9999_future" in lines[0], lines[0]


# -- (e) the models and the migrations agree -------------------------------------------------------

def test_the_models_and_the_head_migration_agree(backend):
    """``alembic check``: autogenerate finds nothing to do between the models and a database at head.

    Fails when a model changes without a migration: ``python -m app db revision -m "what changed"``
    writes it (docs/course-operations.md, "Upgrading the database")."""
    store = Store(*backend)
    store.create_all()
    assert migrate.model_differences(store) == []
    store.close()


def test_a_model_change_without_a_migration_is_caught(backend):
    store = Store(*backend)
    store.create_all()
    extra = Table("widgets", Base.metadata, Column("id", Integer, primary_key=True))
    try:
        diff = migrate.model_differences(store)
    finally:
        Base.metadata.remove(extra)
    assert [d[0] for d in diff] == ["add_table"] and diff[0][1].name == "widgets", diff
    store.close()


def test_db_revision_writes_the_missing_migration(scripts, tmp_path, capsys):
    from app.cli import main

    assert main(["db", "revision", "-m", "nothing"]) == 0  # the models and the migrations agree: no file
    assert "nothing to write" in capsys.readouterr().err and not list(scripts.glob("*_nothing.py"))
    extra = Table("widgets", Base.metadata, Column("id", Integer, primary_key=True), Column("name", String(40)))
    try:
        assert main(["db", "revision", "-m", "add widgets"]) == 0
        written = scripts / f"{NEXT}_add_widgets.py"
        assert written.exists(), capsys.readouterr().err
        source = written.read_text()
        assert f"revision: str = '{NEXT}'" in source and f"down_revision: Union[str, Sequence[str], None] = " \
            f"'{HEAD[-1]}'" in source and "'widgets'" in source
        assert migrate.head_revisions() == (NEXT,)
        store = Store(f"sqlite:///{tmp_path}/after.db")
        store.create_all()
        assert versions(store) == [NEXT] and "widgets" in snapshot(store)
        assert migrate.model_differences(store) == []
        store.close()
    finally:
        Base.metadata.remove(extra)


# -- later revisions --------------------------------------------------------------------------------

def test_a_later_revision_runs_on_an_adopted_database(backend, scripts):
    """First release -> baseline (adopted) -> a later revision, in one start; the rows stay."""
    url, schema = backend
    add_revision(scripts, NEXT, HEAD[-1], '''
        with op.batch_alter_table("jobs") as batch:
            batch.add_column(sa.Column("priority", sa.Integer(), nullable=True))
        op.execute("UPDATE jobs SET priority = 7")
    ''')
    make_legacy(url, schema, "first")
    store = Store(url, schema)
    result = migrate.upgrade(store)
    assert result.adopted and result.before is None and result.after == (NEXT,)
    with store.engine.connect() as conn:
        assert dict(conn.execute(text(f"SELECT id, priority FROM {_q(store, 'jobs')}")).all()) == {
            "job0": 7, "job1": 7, "job2": 7}
    assert len(store.items("job1")) == 2
    store.close()


def test_a_failing_migration_leaves_nothing_behind(backend, scripts):
    store = Store(*backend)
    store.create_all()
    before = snapshot(store)
    add_revision(scripts, NEXT, HEAD[-1], '''
        op.create_table("half_done", sa.Column("id", sa.Integer(), primary_key=True))
        op.add_column("jobs", sa.Column("half", sa.Integer(), nullable=True))
        raise RuntimeError("the migration fails half-way")
    ''')
    with pytest.raises(RuntimeError, match="half-way"):
        store.create_all()
    assert snapshot(store) == before and versions(store) == list(HEAD)
    store.close()


def test_a_rebuilt_parent_table_keeps_its_children_on_sqlite(tmp_path, scripts):
    """SQLite rebuilds a table to alter a column; with foreign keys on, dropping the old ``jobs`` would
    delete every ``job_items`` row (ON DELETE CASCADE). Migrations run with them off, checked before commit."""
    store = Store(f"sqlite:///{tmp_path}/lab.db")
    store.create_all()
    job = store.create_job("sweep", "builtins:dict", [({"i": i}, {}) for i in range(5)])
    store.set_capability(job, "c" * 64)
    add_revision(scripts, NEXT, HEAD[-1], '''
        with op.batch_alter_table("jobs", recreate="always") as batch:
            batch.alter_column("task", type_=sa.String(300), existing_nullable=False)
    ''')
    store.create_all()
    assert versions(store) == [NEXT] and len(store.items(job)) == 5 and store.capability_digest(job) == "c" * 64
    with store.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1  # back on for the pool's connection
    store.close()


# -- several processes at once ------------------------------------------------------------------------

_STARTER = """
import sys, time
from app.store import Store
url, schema, at = sys.argv[1], sys.argv[2] or None, float(sys.argv[3])
store = Store(url, schema)
time.sleep(max(0.0, at - time.time()))
store.create_all()
print(len(store.list_jobs()))
"""


@pytest.mark.parametrize("start", ["fresh", "legacy"])
def test_processes_starting_at_once_migrate_once(backend, start):
    url, schema = backend
    if start == "legacy":
        make_legacy(url, schema, "first")
    at = time.time() + 4.0  # after every child has imported the app
    children = [subprocess.Popen([sys.executable, "-c", _STARTER, url, schema or "", str(at)], cwd=ROOT,
                                 env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                for _ in range(4)]
    outs = [c.communicate(timeout=120) for c in children]
    assert [c.returncode for c in children] == [0] * 4, [err[-1500:] for _, err in outs]
    jobs = "3" if start == "legacy" else "0"
    assert [out.strip() for out, _ in outs] == [jobs] * 4
    store = Store(url, schema)
    assert versions(store) == list(HEAD)  # one row: recorded once
    assert migrate.model_differences(store) == []
    store.close()


# -- python -m app db ------------------------------------------------------------------------------------

def _db(tmp_path: Path, url: str, schema: str | None, *args: str) -> subprocess.CompletedProcess:
    env = clean_env(LAB_DATA_DIR=str(tmp_path), LAB_DATABASE_URL=url, **({"LAB_DATABASE_SCHEMA": schema} if schema
                                                                          else {}))
    return subprocess.run([sys.executable, "-m", "app", "db", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)


def test_db_current_and_upgrade(backend, tmp_path):
    url, schema = backend
    make_legacy(url, schema, "first")
    r = _db(tmp_path, url, schema, "current")
    assert r.returncode == 1 and r.stdout.startswith("none: the tables were made before migrations"), r
    r = _db(tmp_path, url, schema, "upgrade")
    assert r.returncode == 0 and "adopted the tables made before migrations" in r.stderr, r
    assert f"to {HEAD[-1]}" in r.stderr
    r = _db(tmp_path, url, schema, "current")
    assert (r.returncode, r.stdout.strip()) == (0, f"{HEAD[-1]} (head)"), r
    r = _db(tmp_path, url, schema, "upgrade")
    assert r.returncode == 0 and "nothing to do" in r.stderr, r
    store = Store(url, schema)
    with store.engine.begin() as conn:
        conn.execute(text(f"UPDATE {_q(store, migrate.VERSION_TABLE)} SET version_num = '9999_future'"))
    store.close()
    for action in ("current", "upgrade"):
        r = _db(tmp_path, url, schema, action)
        lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
        assert r.returncode == 3 and len(lines) == 1 and "9999_future" in lines[0], r


def test_db_upgrade_refuses_a_sqlite_file_a_server_holds(tmp_path):
    """A SQLite file is migrated only by the process that may write it: not while a server holds it."""
    from app.store import writer_lock

    url = f"sqlite:///{tmp_path}/lab.db"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom app.store import writer_lock\n"
                               f"writer_lock.acquire({url!r}); print('held', flush=True); time.sleep(60)"],
                              cwd=ROOT, env=clean_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        r = _db(tmp_path, url, None, "upgrade")
        assert r.returncode == 3 and "in use by another server" in r.stderr, r
    finally:
        holder.kill()
        holder.wait()
    writer_lock.check_free(url)
    assert _db(tmp_path, url, None, "upgrade").returncode == 0

