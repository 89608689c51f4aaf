"""The database layer: jobs and their items (SQLAlchemy 2 ORM, SQLite or PostgreSQL)."""

from app.store.models import Base, JobItemRow, JobRow
from app.store import course_models  # noqa: F401  (registers the course tables on Base)
from app.store import lti_models  # noqa: F401  (registers the LTI tool's tables on Base)
from app.store.store import (ACTIVE_JOB_STATUSES, CANCELLED, FAILED, FINAL_JOB_STATUSES, JOB_STATUSES, PENDING,
                             RUNNING, ItemRecord, JobRecord, Store, make_engine)

__all__ = ["Base", "JobRow", "JobItemRow", "Store", "JobRecord", "ItemRecord", "JOB_STATUSES",
           "ACTIVE_JOB_STATUSES", "FINAL_JOB_STATUSES", "PENDING", "RUNNING", "CANCELLED", "FAILED", "make_engine"]
