"""The revisions, ``NNNN_<message>.py``, oldest first (Alembic reads the files, skipping this one)."""
