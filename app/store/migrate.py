"""Schema migrations of the store (Alembic): every start brings the database to this code's head revision.

The migration scripts live in ``app/store/migrations/`` (shipped with the package; no ``alembic.ini``: the
:class:`alembic.config.Config` is built here, with paths taken from this file). :func:`upgrade` is what
:meth:`app.store.Store.create_all` runs, so the server's start-up check, the CLI and the tests all go
through it:

* **at head already** (every start but the first after an upgrade): one read of ``alembic_version``,
  compared with the head revisions cached for the process; nothing else is imported or locked;
* **a fresh database**: the migrations run from nothing (the baseline revision creates every table);
* **a database made before migrations** (the store's tables, no ``alembic_version``): the baseline revision
  adopts it -- creates the tables that are missing and adds the columns of later releases that
  ``create_all`` used to add by hand -- and records itself, then the later revisions run; no row is touched;
* **a revision this code does not know** (the database was upgraded by a newer version): a
  :class:`SchemaVersionError`, one line naming the revision, and nothing is changed.

Two processes starting at once on one database migrate one after the other: the migration runs in one
transaction that first takes a lock (SQLite: ``BEGIN IMMEDIATE``, the database's write lock; PostgreSQL: a
transaction-level advisory lock for the schema), and reads the version again once it holds it, so the second
finds the work done. Both databases have transactional DDL, so a migration that fails leaves nothing behind.
"""

from __future__ import annotations

import ast
import hashlib
import logging
import re
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Optional

from sqlalchemy import Column, Connection, MetaData, String, Table, inspect, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError

from app.store.preflight import StorageError

if TYPE_CHECKING:  # alembic is imported only when a migration or a command needs it (see head_revisions)
    from alembic.config import Config
    from alembic.script import ScriptDirectory

    from app.store.store import Store

__all__ = ["MIGRATIONS_DIR", "VERSION_TABLE", "SchemaVersionError", "SchemaState", "Upgrade", "alembic_config",
           "context_options", "head_revisions", "known_revisions", "state", "upgrade", "model_differences",
           "new_revision", "migration_connection", "lock_key"]

log = logging.getLogger("app.store")

#: The Alembic script directory (``env.py``, ``script.py.mako``, ``versions/``), found from this file so that
#: it works from any working directory and from an installed package.
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
#: Alembic's default name; the table lives in the store's schema (PostgreSQL) next to the others.
VERSION_TABLE = "alembic_version"
#: The store's tables of the first release: one of them without ``alembic_version`` is a database made
#: before migrations (adopted by the baseline), rather than an empty one.
_LEGACY_MARKERS = ("jobs", "job_items")

# The fast path reads the version with plain SQLAlchemy: a Table without a schema, which the store's engine
# maps into its PostgreSQL schema (schema_translate_map), like the store's own tables.
_version = Table(VERSION_TABLE, MetaData(), Column("version_num", String(32), primary_key=True))


class SchemaVersionError(StorageError):
    """The database's schema revision is unknown to this code; ``str(exc)`` is one line naming it."""


@dataclass(frozen=True)
class SchemaState:
    """Where a database stands.

    Attributes
    ----------
    revisions
        The revisions recorded in ``alembic_version`` (sorted); None when there is no such table.
    has_tables
        Whether the store's tables of the first release exist (without a version table: made before migrations).
    heads
        This code's head revisions.
    """

    revisions: Optional[tuple[str, ...]]
    has_tables: bool
    heads: tuple[str, ...]

    @property
    def unknown(self) -> tuple[str, ...]:
        """Recorded revisions this code has no script for (a newer version upgraded the database)."""
        known = known_revisions()
        return tuple(r for r in self.revisions or () if r not in known)

    @property
    def at_head(self) -> bool:
        return self.revisions is not None and set(self.revisions) == set(self.heads)

    def describe(self) -> str:
        """One line for ``python -m app db current``."""
        heads = ", ".join(self.heads)
        if self.unknown:
            return _unknown_message(self.unknown, self.heads)
        if self.at_head:
            return f"{', '.join(self.revisions or ())} (head)"
        if self.revisions is None and self.has_tables:
            return (f"none: the tables were made before migrations (no {VERSION_TABLE} table); an upgrade adopts "
                    f"them, keeping every row, and brings them to {heads}")
        if self.revisions is None or not self.revisions:
            return f"none: an empty database; an upgrade creates the tables at {heads}"
        return f"{', '.join(self.revisions)}; this code's head is {heads}: an upgrade is pending"


@dataclass(frozen=True)
class Upgrade:
    """What :func:`upgrade` did: the revisions before (None: no version table) and after, and whether the
    database was one made before migrations (adopted by the baseline)."""

    before: Optional[tuple[str, ...]]
    after: tuple[str, ...]
    adopted: bool = False

    @property
    def changed(self) -> bool:
        return self.before is None or set(self.before) != set(self.after)


def alembic_config(connection: Connection | None = None) -> "Config":
    """The Alembic configuration of the store, built in code (no ``alembic.ini``).

    ``connection`` (an open connection, in the migration transaction) is what ``env.py`` migrates;
    ``python -m app db ...`` and :func:`upgrade` always pass one.
    """
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    # New revisions (python -m app db revision) are numbered 0002, 0003, ...: file 0002_<message>.py.
    cfg.set_main_option("file_template", "%%(rev)s_%%(slug)s")
    cfg.attributes["connection"] = connection
    return cfg


@lru_cache(maxsize=1)
def _script() -> "ScriptDirectory":
    """Alembic's parsed script directory, once per process (only when a migration or a command runs)."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory(str(MIGRATIONS_DIR))


_ASSIGNMENT = re.compile(r"^(revision|down_revision)\s*(?::[^=]*)?=\s*(.+?)\s*$", re.MULTILINE)


@lru_cache(maxsize=1)
def _graph() -> dict[str, tuple[str, ...]]:
    """{revision: the revisions it follows}, read from the ``revision = ...`` and ``down_revision = ...``
    lines of ``versions/*.py``.

    Not Alembic's parser on purpose: importing alembic costs about 0.4 s, which every process would pay on
    its first :func:`upgrade`, although almost every start finds the database at head and needs only the
    head's name. (``tests/test_migrations.py`` checks that this agrees with Alembic's own graph.)
    """
    graph: dict[str, tuple[str, ...]] = {}
    for path in sorted((MIGRATIONS_DIR / "versions").glob("*.py")):
        if path.name.startswith("__"):
            continue
        found = dict(_ASSIGNMENT.findall(path.read_text(encoding="utf-8")))
        if "revision" not in found:
            continue
        down = ast.literal_eval(found.get("down_revision", "None"))
        graph[ast.literal_eval(found["revision"])] = tuple(down) if isinstance(down, (list, tuple)) else (
            (down,) if down else ())
    return graph


def head_revisions() -> tuple[str, ...]:
    """This code's head revision(s), sorted (one, unless two branches were left unmerged)."""
    graph = _graph()
    parents = {p for ps in graph.values() for p in ps}
    return tuple(sorted(r for r in graph if r not in parents))


def known_revisions() -> frozenset[str]:
    """Every revision this code has a script for."""
    return frozenset(_graph())


def _unknown_message(unknown: tuple[str, ...], heads: tuple[str, ...], where: str = "") -> str:
    where = f"{where} " if where else ""
    return (f"the database {where}is at schema revision {', '.join(unknown)}, which this version of the app does "
            f"not know (its newest is {', '.join(heads)}): it was upgraded by a newer version; run that version, "
            f"or restore a backup made before the upgrade")


def _where(store: "Store") -> str:
    u = make_url(store.url)
    if u.get_backend_name() == "sqlite":
        return f"(SQLite {Path(u.database or ':memory:').expanduser()})"
    at = f"{u.host or 'localhost'}{f':{u.port}' if u.port else ''}/{u.database or ''}"
    return f"({at}{f', schema {store.schema}' if store.schema else ''})"


def _read(conn: Connection, schema: str | None) -> tuple[Optional[tuple[str, ...]], bool]:
    """(recorded revisions or None without a version table, whether the first release's tables exist)."""
    names = set(inspect(conn).get_table_names(schema=schema))
    has_tables = all(t in names for t in _LEGACY_MARKERS)
    if VERSION_TABLE not in names:
        return None, has_tables
    return tuple(sorted(conn.execute(select(_version.c.version_num)).scalars())), has_tables


def state(store: "Store") -> SchemaState:
    """Where ``store``'s database stands (reads only; takes no lock)."""
    with store.engine.connect() as conn:
        revisions, has_tables = _read(conn, store.schema)
    return SchemaState(revisions, has_tables, head_revisions())


def lock_key(schema: str | None) -> int:
    """The advisory lock of one schema's migrations: a signed 64-bit number from its name (advisory locks
    are per database already; per schema, so that tests migrating their own schemas do not queue)."""
    digest = hashlib.sha256(f"nonlinear-control-lab/migrations/{schema or ''}".encode()).digest()
    return int.from_bytes(digest[:8], "big", signed=True)


@contextmanager
def migration_connection(store: "Store") -> Iterator[Connection]:
    """A connection inside one transaction that holds the migration lock; committed on success.

    SQLite: Python's driver does not open a transaction before DDL, so the connection is put in autocommit
    mode and ``BEGIN IMMEDIATE`` is sent by hand: it takes the database's write lock at once (a second
    process waits for it, up to the store's busy timeout) and makes the DDL transactional. Foreign keys are
    switched off for the transaction, as SQLite's ALTER TABLE procedure requires: a table rebuilt by a batch
    migration is dropped, and with foreign keys on, dropping ``jobs`` would cascade into ``job_items``; they
    are checked before the commit and switched on again afterwards (the connection goes back to the pool).

    PostgreSQL: ``pg_advisory_xact_lock`` (released at commit or rollback), and ``SET LOCAL search_path`` to
    the store's schema, so that the migrations' plain table names, the inspector and ``alembic_version`` all
    mean the schema's tables (the setting ends with the transaction).
    """
    with store.engine.connect() as conn:
        if conn.dialect.name == "sqlite":
            conn.execution_options(isolation_level="AUTOCOMMIT")
            conn.exec_driver_sql("PRAGMA foreign_keys=OFF")  # a no-op inside a transaction: before BEGIN
            try:
                conn.exec_driver_sql("BEGIN IMMEDIATE")
                try:
                    yield conn
                    bad = conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                    if bad:
                        raise StorageError(f"a migration left rows whose foreign keys point nowhere "
                                           f"(table {bad[0][0]}, {len(bad)} row(s)); nothing was changed")
                except BaseException:
                    conn.rollback()  # the driver's rollback ends the hand-opened transaction
                    raise
                conn.commit()
            finally:
                if not conn.invalidated:
                    conn.exec_driver_sql("PRAGMA foreign_keys=ON")
            return
        with conn.begin():
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": lock_key(store.schema)})
            if store.schema:  # (make_engine created the schema)
                conn.exec_driver_sql("SET LOCAL search_path TO " + conn.dialect.identifier_preparer.quote(store.schema))
            yield conn


def context_options(conn: Connection) -> dict[str, Any]:
    """The options of Alembic's migration context: ``env.py``'s and :func:`model_differences`' (the same, so
    that the test comparing the models with the migrations sees what a real upgrade does)."""
    from app.store.models import Base

    return {
        "target_metadata": Base.metadata,
        # SQLite alters little in place (no ALTER COLUMN, no added constraint): autogenerate writes "batch"
        # operations, which rebuild the table there and are plain ALTER TABLE statements on PostgreSQL.
        "render_as_batch": True,
        "compare_type": True,
        # Unqualified: on PostgreSQL the search path is the store's schema (migration_connection).
        "version_table": VERSION_TABLE,
        "version_table_schema": None,
    }


def upgrade(store: "Store", target: str = "heads") -> Upgrade:
    """Bring ``store``'s database to ``target`` (default: this code's head), migrating in place.

    Returns
    -------
    Upgrade
        The revisions before and after; ``changed`` is False for a database already at head (the common
        case: one query, no lock).

    Raises
    ------
    SchemaVersionError
        The database is at a revision this code does not know (one line; nothing changed).
    sqlalchemy.exc.SQLAlchemyError
        The database refused (the callers turn it into a one-line :class:`StorageError`).
    """
    heads = head_revisions()
    # The fast path: one query, no inspector (which costs a few catalogue queries on PostgreSQL). A failure
    # means no version table (a fresh database, or one made before migrations), or a database that cannot
    # be read at all; the locked path below finds out which, and raises in the second case.
    with store.engine.connect() as conn:
        try:
            before: Optional[tuple[str, ...]] = tuple(sorted(conn.execute(select(_version.c.version_num)).scalars()))
        except DBAPIError:
            before = None
    if target == "heads" and before is not None and set(before) == set(heads):
        return Upgrade(before, before)
    _check_known(before, heads, store)  # before the lock: a newer database fails at once
    from alembic.runtime.environment import EnvironmentContext

    script = _script()
    with migration_connection(store) as conn:
        before, has_tables = _read(conn, store.schema)  # again, under the lock: another process may have done it
        _check_known(before, heads, store)
        # alembic.command.upgrade, with the script directory parsed once per process rather than per call
        # (a fresh database is made for nearly every test).
        with EnvironmentContext(alembic_config(conn), script, destination_rev=target,
                                fn=lambda rev, _context: script._upgrade_revs(target, rev)):
            script.run_env()
        after, _ = _read(conn, store.schema)
    result = Upgrade(before, after or (), adopted=before is None and has_tables)
    if result.changed:
        how = ("adopted a database made before migrations, " if result.adopted
               else "created the tables, " if before is None else "")
        log.info("database %s: %supgraded from %s to %s", _where(store), how,
                 ", ".join(before) if before else "nothing", ", ".join(result.after))
    return result


def _check_known(revisions: Optional[tuple[str, ...]], heads: tuple[str, ...], store: "Store") -> None:
    unknown = tuple(r for r in revisions or () if r not in known_revisions())
    if unknown:
        raise SchemaVersionError(_unknown_message(unknown, heads, _where(store)))


def model_differences(store: "Store") -> list[Any]:
    """What Alembic's autogenerate finds between the models (``app.store.models``, ``course_models``) and
    ``store``'s database; empty when they agree (``alembic check``). The database should be at head."""
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    from app.store.models import Base

    with migration_connection(store) as conn:
        ctx = MigrationContext.configure(conn, opts=context_options(conn))
        return list(compare_metadata(ctx, Base.metadata))


def new_revision(store: "Store", message: str) -> Path | None:
    """Write the next revision (``versions/NNNN_<message>.py``) from what the models have and ``store``'s
    database (upgraded to head first) lacks; returns its path, None when there is no difference."""
    from alembic import command

    upgrade(store)
    if not model_differences(store):
        return None
    number = max((int(r) for r in known_revisions() if r.isdigit()), default=0) + 1
    with migration_connection(store) as conn:
        script = command.revision(alembic_config(conn), message=message, autogenerate=True, rev_id=f"{number:04d}")
    _script.cache_clear()
    _graph.cache_clear()
    return Path(script.path) if script is not None and not isinstance(script, list) else None
