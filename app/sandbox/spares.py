"""Sandbox workers started ahead of demand.

Starting a worker (bubblewrap, a fresh interpreter, the seccomp filter, the
import of numpy) costs 0.1-0.3 s, paid again by every check that gets its
own process. A :class:`SparePool` keeps a few workers booted -- confined and
waiting for their source, no student code run yet -- so that a submission
only pays for sending its file. Each spare serves exactly one submission and
is never reused, so isolation is what it is without the pool: a spare is a
worker started a little earlier.

Spares are started from one long-lived thread per pool: the kernel's
parent-death signal (which bubblewrap's ``--die-with-parent`` and the
worker set) fires when the *thread* that started a process ends, so a
worker started by a short-lived grading thread would die with it. A process
forked from the pool's owner (a process-pool worker, Celery's prefork
children) starts its own pool; the spares it inherited belong to the parent.
"""

from __future__ import annotations

import collections
import os
import threading

from app.sandbox.errors import SandboxError
from app.sandbox.limits import Limits
from app.sandbox.runner import SandboxRunner

__all__ = ["SparePool", "shared_pool"]


class SparePool:
    """Keep ``size`` booted workers with ``limits`` at ``level`` ready for :meth:`take`.

    Parameters
    ----------
    limits
        Limits every spare is started with (``take`` may change only the
        start-up timeout).
    level
        Confinement level (``None``: the strongest available).
    size
        Spares kept ready (0 disables the pool: ``take`` always answers None).
    preload
        Modules each spare imports before it waits (``app.sandbox.protocol.PRELOADABLE``).
    """

    #: After a failed start, wait this long before the next [s] (the sandbox may be unavailable).
    RETRY_S = 5.0

    def __init__(self, limits: Limits | None = None, level: str | None = None, size: int = 2,
                 preload: tuple[str, ...] = ()):
        self.limits = limits if limits is not None else Limits()
        self.level = level
        self.size = max(0, int(size))
        self.preload = tuple(preload)
        self._ready: collections.deque[SandboxRunner] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None
        self.started = 0  # spares booted (for tests and benchmarks)
        self.taken = 0    # spares handed out

    def take(self, source: str, limits: Limits | None = None, level: str | None = None) -> SandboxRunner | None:
        """A booted worker given ``source`` (not yet executed: call ``start()``), or None when no live
        spare (at confinement ``level``, if given) is ready; either way the pool starts a replacement."""
        if self.size == 0:
            return None
        self._ensure_thread()
        while True:
            with self._cond:
                if self._closed or not self._ready:
                    self._cond.notify()
                    return None
                r = self._ready.popleft()
                self._cond.notify()
            if r.booted and (level is None or r.level == level):  # alive, and confined as required now
                r.attach(source, limits)
                self.taken += 1
                return r
            r.close()

    def close(self) -> None:
        """Stop refilling and kill the spares."""
        with self._cond:
            self._closed = True
            spares, self._ready = list(self._ready), collections.deque()
            self._cond.notify_all()
        for r in spares:
            r.close()

    def _ensure_thread(self) -> None:
        with self._cond:
            if self._thread is None and not self._closed:
                self._thread = threading.Thread(target=self._fill, name="sandbox-spares", daemon=True)
                self._thread.start()

    def warm(self) -> None:
        """Start filling now (e.g. when the server starts) instead of at the first ``take``."""
        if self.size:
            self._ensure_thread()

    def _fill(self) -> None:
        while True:
            with self._cond:
                while not self._closed and len(self._ready) >= self.size:
                    self._cond.wait()
                if self._closed:
                    return
            r = SandboxRunner("", self.limits, level=self.level, preload=self.preload)
            try:
                r.boot()
            except (SandboxError, OSError):
                r.close()
                with self._cond:  # the sandbox is not available now: grading reports it; try later
                    self._cond.wait(self.RETRY_S)
                continue
            with self._cond:
                if self._closed:
                    r.close()
                    return
                self._ready.append(r)
                self.started += 1


_pools: dict[tuple, SparePool] = {}
_pools_lock = threading.Lock()
_inherited: list[SparePool] = []  # pools of the parent of a forked process: never touched here


def shared_pool(limits: Limits | None = None, level: str | None = None, size: int = 2,
                preload: tuple[str, ...] = ()) -> SparePool:
    """This process's pool for (``limits``, ``level``, ``preload``), made on first use."""
    lim = limits if limits is not None else Limits()
    key = (lim.model_dump_json(), level, int(size), tuple(preload))
    with _pools_lock:
        pool = _pools.get(key)
        if pool is None:
            pool = _pools[key] = SparePool(lim, level, size, preload)
        return pool


def _forget_after_fork() -> None:
    # The child must not hand out (or, through garbage collection, kill) its parent's workers.
    global _pools_lock
    _inherited.extend(_pools.values())
    _pools.clear()
    _pools_lock = threading.Lock()


os.register_at_fork(after_in_child=_forget_after_fork)
