"""Alembic scripts of the store: ``env.py``, ``script.py.mako`` and ``versions/`` (run by :mod:`app.store.migrate`)."""
