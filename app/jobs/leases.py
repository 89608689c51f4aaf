"""Leases on job items: who is grading an item, renewed while it runs, given up when its owner dies.

A claimed item carries ``lease_owner`` and ``lease_expires`` in the store
(:meth:`app.store.Store.claim_items`, :meth:`~app.store.Store.claim_item`).
Its owner -- the local executor's runner thread, or a Celery worker process --
renews the lease every third of its length (:class:`Heartbeat`,
:meth:`~app.store.Store.renew_leases`). When the owner dies (SIGKILL, OOM,
a power cut), the renewals stop and the lease expires; a *sweep*
(:meth:`~app.store.Store.sweep_expired`, run by the server and by every
Celery worker) puts the item back to pending, once, whoever sweeps, and the
backend runs it again. A result arriving late from a worker thought dead is
still stored if the item has none yet, and ignored otherwise: an item is
stored once (:meth:`~app.store.Store.finish_item`).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from typing import Callable, Iterable

__all__ = ["owner_id", "Heartbeat", "Periodic", "DEFAULT_LEASE_S", "lease_settings"]

log = logging.getLogger(__name__)

#: Lease length when no setting says otherwise [s] (LAB_LEASE_S).
DEFAULT_LEASE_S = 60.0


def owner_id(kind: str) -> str:
    """A lease owner's id, unique per process and call: ``kind:host:pid:random``."""
    return f"{kind}:{socket.gethostname()[:40]}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def lease_settings() -> tuple[float, int]:
    """(LAB_LEASE_S, LAB_LEASE_MAX_ATTEMPTS)."""
    from app.settings import Settings

    s = Settings()
    return s.lease_s, s.lease_max_attempts


class Periodic:
    """Call ``fn`` every ``interval`` seconds on a daemon thread until :meth:`stop` (exceptions are logged)."""

    def __init__(self, fn: Callable[[], object], interval: float, name: str):
        self.fn, self.interval = fn, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> "Periodic":
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.fn()
            except Exception:  # noqa: BLE001 -- a database hiccup must not stop the renewals for good
                log.warning("%s failed", self._thread.name, exc_info=True)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(5)


class Heartbeat(Periodic):
    """Renew ``owner``'s leases on ``keys`` (job id, index) every ``lease_s / 3`` while the work runs."""

    def __init__(self, store, owner: str, keys: Iterable[tuple[str, int]], lease_s: float):
        keys = list(keys)
        super().__init__(lambda: store.renew_leases(owner, keys, lease_s), lease_s / 3.0, "lab-lease-heartbeat")

    def __enter__(self) -> "Heartbeat":
        return self.start()  # type: ignore[return-value]

    def __exit__(self, *exc: object) -> None:
        self.stop()
