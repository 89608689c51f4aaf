"""Job tasks for the Celery fault tests, imported by the test's workers (PYTHONPATH includes tests/)."""

from __future__ import annotations

import time
from typing import Any


def ignore_the_soft_limit(payload: dict[str, Any]) -> dict[str, Any]:
    """Sleep ``payload["seconds"]``, swallowing every exception on the way -- Celery's soft time limit
    (SoftTimeLimitExceeded) too -- so that only the hard limit, which kills the process, stops it."""
    end = time.monotonic() + float(payload["seconds"])
    while time.monotonic() < end:
        try:
            time.sleep(0.05)
        except BaseException:  # noqa: BLE001 - the point of this task
            pass
    return {"status": "done", "message": f"slept {payload['seconds']} s"}
