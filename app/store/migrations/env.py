"""Alembic's environment script for the store, run by :mod:`app.store.migrate` and ``python -m app db ...``.

It never opens a database of its own: the caller passes a connection already inside the migration
transaction, holding the migration lock (``config.attributes["connection"]``, see
:func:`app.store.migrate.migration_connection`), so Alembic commits nothing itself and two processes
cannot migrate at once. Offline ``--sql`` mode is not supported.
"""

from __future__ import annotations

from alembic import context

from app.store.migrate import context_options

connection = context.config.attributes.get("connection")
if connection is None or context.is_offline_mode():
    raise RuntimeError("the store's migrations run through app.store.migrate (python -m app db upgrade), "
                       "with an open connection; offline --sql mode is not supported")

context.configure(connection=connection, **context_options(connection))
with context.begin_transaction():  # the caller's transaction: nothing is committed here
    context.run_migrations()
