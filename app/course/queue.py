"""The fair grading queue: interactive gradings (runs and submissions) wait here for a grading thread.

:class:`GradingQueue` replaces a plain thread pool in front of the
``LAB_GRADING_THREADS`` grading threads of :class:`app.course.gradings.GradingService`.
It knows nothing about HTTP or the database: a job is a callable, a key (who
it counts against) and whether it is anonymous. The rules:

* **Order.** Signed-in work (students' submissions and runs, the
  instructor's runs) always goes first, round-robin across keys (students):
  the key that waited longest gives up its oldest job, then goes to the back,
  so one student with several queued items cannot starve the others. Anonymous
  runs come after all signed-in work, round-robin across client addresses.
* **The anonymous share.** At most ``anonymous_threads`` anonymous jobs run at
  once; with two or more threads that is never all of them, so a signed-in
  submission never waits behind anonymous code (with one thread it waits at
  most one anonymous grading, which the service cuts short with its own time
  limit). At most ``anonymous_queue_max`` anonymous jobs wait; one more is
  refused (429).
* **In flight per key.** A key has at most ``per_key`` jobs queued or running
  (the service uses 1: one grading at a time per student, per anonymous client
  address); one more is refused (429).
* **Bound.** At most ``queue_max`` jobs wait in all; one more is refused (503).

Refusals are :class:`QueueRefused` with the HTTP status, a message naming the
limit and a ``retry_after`` in whole seconds, estimated like the waits below.

**Estimates.** Each finished job updates an exponential moving average of the
grading time of its ``(exercise, kind)`` (``alpha`` = :data:`ALPHA`); an
exercise not graded yet uses the average of its kind, else :data:`PRIOR_S`.
A job's expected wait comes from replaying the queue on the threads in the
order above: running jobs free their thread after their expected remaining
time, each waiting job takes the thread that frees first (anonymous ones also
a free anonymous share). Anonymous estimates are lower bounds: signed-in work
that arrives later goes ahead of them.

**Progress.** A job's callable gets ``progress(done, total, current)``
(checks finished, checks in all, the name of a check running now or None)
and may call it from its thread; :meth:`GradingQueue.status` reports the last
call.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections import OrderedDict, deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Optional

__all__ = ["GradingQueue", "GradingJob", "QueueRefused", "Progress", "ProgressFn", "anonymous_threads_for",
           "PRIOR_S", "ALPHA"]

log = logging.getLogger("app.course.queue")

#: Expected grading time of a kind nothing has been measured for yet [s].
PRIOR_S = 5.0
#: Weight of the newest measurement in the moving average of grading times.
ALPHA = 0.3
#: A running job past its expected time is still expected to take at least this much more [s].
MIN_LEFT_S = 1.0
#: Ended jobs whose outcome is kept at most (the oldest go first).
MAX_KEPT = 2000

Kind = Literal["run", "submission"]
State = Literal["queued", "running", "done", "failed"]
#: ``progress(done, total, current)``: checks finished, checks in all, the check running now (or None).
ProgressFn = Callable[[int, int, Optional[str]], None]


@dataclass(frozen=True)
class Progress:
    """The last progress a job reported: ``done`` of ``total`` checks finished, ``current`` running now."""

    done: int
    total: int
    current: Optional[str] = None


class QueueRefused(Exception):
    """A job the queue does not take: ``status`` (429 or 503), ``message``, ``retry_after`` [whole s], ``type``."""

    def __init__(self, status: int, message: str, retry_after: int, type_: str):
        self.status, self.message, self.retry_after, self.type = status, message, max(1, int(retry_after)), type_
        super().__init__(message)


@dataclass(eq=False)
class GradingJob:
    """One grading in the queue (see :meth:`GradingQueue.submit` for the fields given by the caller).

    ``future`` holds the callable's value or exception once the job has ended;
    ``position_at_submit`` and ``wait_estimate_at_submit`` are what the caller
    was told when it queued (position 0: it started at once).
    """

    id: str
    kind: Kind
    exercise_id: str
    key: str
    anonymous: bool
    time_limit_s: float
    checks_total: int
    work: Callable[[ProgressFn], Any]
    owner: Optional[str] = None
    note: Optional[str] = None
    submitted_at: float = 0.0
    started_at: Optional[float] = None
    finished_at: Optional[float] = None
    state: State = "queued"
    progress: Optional[Progress] = None
    position_at_submit: int = 0
    wait_estimate_at_submit: float = 0.0
    future: Future = field(default_factory=Future)

    @property
    def waited_s(self) -> Optional[float]:
        """Seconds from queuing to the start (None while queued)."""
        return None if self.started_at is None else round(self.started_at - self.submitted_at, 3)

    @property
    def ran_s(self) -> Optional[float]:
        """Seconds from the start to the end (None until it has ended)."""
        if self.started_at is None or self.finished_at is None:
            return None
        return round(self.finished_at - self.started_at, 3)


def anonymous_threads_for(threads: int, wanted: Optional[int] = None) -> int:
    """How many of ``threads`` grading threads anonymous jobs may hold at once.

    ``wanted`` (LAB_ANONYMOUS_GRADING_THREADS) or, when None, half of the
    threads rounded up; never all of them when there are two or more, never
    fewer than one (anonymous runs must be able to run at all).
    """
    share = math.ceil(threads / 2) if wanted is None else wanted
    return max(1, min(share, threads - 1 if threads > 1 else 1))


class GradingQueue:
    """A fair queue in front of ``threads`` grading threads (module docstring: rules and estimates).

    Parameters
    ----------
    threads
        Grading threads (LAB_GRADING_THREADS).
    anonymous_threads
        At most this many anonymous jobs run at once (see :func:`anonymous_threads_for`; clamped by it).
    queue_max
        Jobs waiting at most (all kinds); one more gets 503.
    anonymous_queue_max
        Anonymous jobs waiting at most; one more gets 429.
    per_key
        Jobs queued or running per key at most; one more gets 429.
    keep_s
        How long an ended job's outcome stays readable with :meth:`get` [s].
    clock
        Monotonic time source [s].
    """

    def __init__(self, threads: int, anonymous_threads: Optional[int] = None, queue_max: int = 100,
                 anonymous_queue_max: int = 10, per_key: int = 1, keep_s: float = 600.0,
                 clock: Callable[[], float] = time.monotonic):
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.threads = threads
        self.anonymous_threads = anonymous_threads_for(threads, anonymous_threads)
        self.queue_max = queue_max
        self.anonymous_queue_max = anonymous_queue_max
        self.per_key = per_key
        self.keep_s = keep_s
        self.clock = clock
        self._cond = threading.Condition()
        # anonymous? -> key -> its waiting jobs; a key's place in the OrderedDict is its turn
        self._waiting: dict[bool, "OrderedDict[str, deque[GradingJob]]"] = {False: OrderedDict(), True: OrderedDict()}
        self._running: dict[str, GradingJob] = {}
        self._jobs: dict[str, GradingJob] = {}  # every job still readable, by id
        self._per_key: dict[str, list[GradingJob]] = {}  # key -> its queued or running jobs
        self._avg: dict[tuple[str, str], float] = {}
        self._avg_kind: dict[str, float] = {}
        self._closed = False
        self._forgot_at = float("-inf")
        self._workers: list[threading.Thread] = []

    # -- life cycle ---------------------------------------------------------------
    def start(self) -> None:
        """Start the grading threads."""
        for i in range(self.threads):
            t = threading.Thread(target=self._work, name=f"grading-{i}", daemon=True)
            t.start()
            self._workers.append(t)

    def shutdown(self, message: str = "the server is stopping") -> None:
        """Refuse new jobs and end the waiting ones with ``RuntimeError(message)``; running jobs finish alone."""
        with self._cond:
            self._closed = True
            waiting = [j for od in self._waiting.values() for dq in od.values() for j in dq]
            for od in self._waiting.values():
                od.clear()
            for job in waiting:
                self._ended(job, "failed")
            self._cond.notify_all()
        for job in waiting:
            _settle(job.future, exc=RuntimeError(message))

    # -- submitting -----------------------------------------------------------------
    def submit(self, *, kind: Kind, exercise_id: str, key: str, anonymous: bool, time_limit_s: float,
               checks_total: int, work: Callable[[ProgressFn], Any], owner: Optional[str] = None,
               note: Optional[str] = None) -> GradingJob:
        """Queue a job; it is returned at once (its ``future`` ends with the value of ``work(progress)``).

        Parameters
        ----------
        kind
            ``"run"`` or ``"submission"`` (keeps separate moving averages).
        exercise_id
            For the moving average of grading times.
        key
            Who the job counts against (``student:<id>``, ``client:<address>``, ``instructor``).
        anonymous
            An anonymous job: after all signed-in work, within the anonymous share.
        time_limit_s
            The grading's time limit: no estimate exceeds it (plus a second).
        checks_total
            Checks the grading runs (for the progress line before the first report).
        work
            Called in a grading thread with a :data:`ProgressFn`.
        owner
            Who may read the job's state (None: whoever has its id).
        note
            A line for the student about this grading (e.g. its shorter time limit).

        Raises
        ------
        QueueRefused
            429: the key has ``per_key`` jobs in flight, or the anonymous queue is full;
            503: the queue is full or shut down.
        """
        with self._cond:
            now = self.clock()
            self._forget(now)
            if self._closed:
                raise QueueRefused(503, "the server is stopping; try again", 30, "unavailable")
            mine = self._per_key.get(key, [])
            if len(mine) >= self.per_key:
                raise QueueRefused(429, self._busy_message(key, anonymous, mine[0], now),
                                   self._left(mine[0], now), "rate_limited")
            waiting = self._waiting_count()
            if waiting >= self.queue_max:
                retry = self._retry_s(now, None)
                raise QueueRefused(503, f"the grading queue is full ({waiting} gradings waiting, at most "
                                        f"{self.queue_max}); try again in about {retry} s", retry, "queue_full")
            anon_waiting = sum(len(dq) for dq in self._waiting[True].values())
            if anonymous and anon_waiting >= self.anonymous_queue_max and not self._free_for_anonymous():
                retry = self._retry_s(now, True)
                raise QueueRefused(429, f"the anonymous share of the graders is full ({anon_waiting} anonymous "
                                        f"runs waiting, at most {self.anonymous_queue_max}; anonymous runs use at "
                                        f"most {self.anonymous_threads} of {self.threads} grading threads); try "
                                        f"again in about {retry} s, or sign in", retry, "rate_limited")
            job = GradingJob(id=uuid.uuid4().hex, kind=kind, exercise_id=exercise_id, key=key, anonymous=anonymous,
                             time_limit_s=float(time_limit_s), checks_total=int(checks_total), work=work, owner=owner,
                             note=note, submitted_at=now)
            self._waiting[anonymous].setdefault(key, deque()).append(job)
            self._jobs[job.id] = job
            self._per_key.setdefault(key, []).append(job)
            if not (self._free_thread() and self._next_job() is job):  # it waits: where, and for how long
                position, start, _ = self._plan(now)[job.id]
                job.position_at_submit, job.wait_estimate_at_submit = position, round(start, 1)
            self._cond.notify()
            return job

    # -- reading ----------------------------------------------------------------------
    def get(self, job_id: str) -> Optional[GradingJob]:
        """The job with this id, while it is queued, running or ended less than ``keep_s`` ago."""
        with self._cond:
            self._forget(self.clock())
            return self._jobs.get(job_id)

    def status(self, job: GradingJob) -> dict[str, Any]:
        """The job's state now: ``state``, ``position`` (1 = next; None unless queued), ``queue_length``,
        ``estimated_wait_s`` (until it starts), ``estimated_left_s`` (until it ends), ``elapsed_s``
        (since it was queued), ``time_limit_s``, ``checks`` (how many it runs), ``progress``
        (``{"done", "total", "current"}`` or None)."""
        with self._cond:
            now = self.clock()
            position = wait = None
            left: Optional[float] = 0.0
            if job.state == "queued":
                plan = self._plan(now)
                position, start, dur = plan.get(job.id, (None, 0.0, self._expected(job)))
                wait, left = round(start, 1), round(start + dur, 1)
            elif job.state == "running":
                wait, left = 0.0, round(self._left_running(job, now), 1)
            prog = job.progress
            return {"state": job.state, "position": position, "queue_length": self._waiting_count(),
                    "estimated_wait_s": wait, "estimated_left_s": left,
                    "elapsed_s": round((job.finished_at or now) - job.submitted_at, 2),
                    "time_limit_s": job.time_limit_s, "checks": job.checks_total,
                    "progress": None if prog is None else {"done": prog.done, "total": prog.total,
                                                           "current": prog.current}}

    def stats(self) -> dict[str, Any]:
        """Threads, running and waiting jobs (signed-in and anonymous), and the moving averages [s]."""
        with self._cond:
            return {"threads": self.threads, "anonymous_threads": self.anonymous_threads,
                    "running": len(self._running),
                    "running_anonymous": sum(j.anonymous for j in self._running.values()),
                    "waiting": sum(len(dq) for dq in self._waiting[False].values()),
                    "waiting_anonymous": sum(len(dq) for dq in self._waiting[True].values()),
                    "average_s": {f"{k[0]}:{k[1]}": round(v, 3) for k, v in sorted(self._avg.items())}}

    def expected_s(self, exercise_id: str, kind: Kind, time_limit_s: float) -> float:
        """The expected grading time of a job of this exercise and kind [s] (moving average, capped)."""
        with self._cond:
            return self._expected_for(exercise_id, kind, time_limit_s)

    # -- the threads --------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._cond:
                job = self._take()
                while job is None:
                    if self._closed:
                        return
                    self._cond.wait()
                    job = self._take()
            self._run(job)

    def _take(self) -> Optional[GradingJob]:
        if self._closed or len(self._running) >= self.threads:
            return None
        job = self._next_job()
        if job is None:
            return None
        od = self._waiting[job.anonymous]
        dq = od.pop(job.key)
        dq.popleft()
        if dq:
            od[job.key] = dq  # the key goes to the back: round-robin
        job.state, job.started_at = "running", self.clock()
        self._running[job.id] = job
        return job

    def _run(self, job: GradingJob) -> None:
        def progress(done: int, total: int, current: Optional[str] = None) -> None:
            job.progress = Progress(int(done), int(total), current)  # one reference assignment: no lock needed

        value: Any = None
        error: Optional[BaseException] = None
        try:
            value = job.work(progress)
        except BaseException as exc:  # noqa: BLE001 - handed to whoever waits for the job
            error = exc
        job.work = _done_work  # drop the closure (it holds the student's file) while the outcome is kept
        with self._cond:
            now = self.clock()
            self._running.pop(job.id, None)
            if error is None:
                self._measured(job, now - (job.started_at or now))
            self._ended(job, "failed" if error is not None else "done", now)
            self._cond.notify_all()
        _settle(job.future, value=value, exc=error)

    # -- helpers (called with the lock held) ------------------------------------------
    def _next_job(self) -> Optional[GradingJob]:
        """The job :meth:`_take` would start now (signed-in first; anonymous within its share)."""
        signed = self._waiting[False]
        if signed:
            return next(iter(signed.values()))[0]
        anon = self._waiting[True]
        if anon and sum(j.anonymous for j in self._running.values()) < self.anonymous_threads:
            return next(iter(anon.values()))[0]
        return None

    def _free_thread(self) -> bool:
        return len(self._running) < self.threads

    def _free_for_anonymous(self) -> bool:
        """Would an anonymous job start at once (a free thread and share, nobody waiting before it)?"""
        return (self._free_thread() and not self._waiting[False] and not self._waiting[True]
                and sum(j.anonymous for j in self._running.values()) < self.anonymous_threads)

    def _waiting_count(self) -> int:
        return sum(len(dq) for od in self._waiting.values() for dq in od.values())

    def _order(self) -> list[GradingJob]:
        """The waiting jobs in the order they would start: round-robin over keys, signed-in first."""
        out: list[GradingJob] = []
        for anonymous in (False, True):
            queues = [list(dq) for dq in self._waiting[anonymous].values()]
            i = 0
            while queues:
                i %= len(queues)
                out.append(queues[i].pop(0))
                if not queues[i]:
                    queues.pop(i)
                else:
                    i += 1
        return out

    def _expected_for(self, exercise_id: str, kind: str, time_limit_s: float) -> float:
        avg = self._avg.get((exercise_id, kind), self._avg_kind.get(kind, PRIOR_S))
        return max(0.1, min(avg, time_limit_s + 1.0))

    def _expected(self, job: GradingJob) -> float:
        return self._expected_for(job.exercise_id, job.kind, job.time_limit_s)

    def _left_running(self, job: GradingJob, now: float) -> float:
        elapsed = now - (job.started_at or now)
        left = max(MIN_LEFT_S, self._expected(job) - elapsed)
        return min(left, max(MIN_LEFT_S, job.time_limit_s + 1.0 - elapsed))

    def _plan(self, now: float) -> dict[str, tuple[int, float, float]]:
        """Waiting job id -> (position, expected start [s from now], expected duration [s])."""
        running = list(self._running.values())
        free = sorted([self._left_running(j, now) for j in running] + [0.0] * (self.threads - len(running)))
        anon = sorted([self._left_running(j, now) for j in running if j.anonymous]
                      + [0.0] * max(0, self.anonymous_threads - sum(j.anonymous for j in running)))
        out = {}
        for pos, job in enumerate(self._order(), 1):
            dur = self._expected(job)
            i = min(range(len(free)), key=free.__getitem__)
            start = free[i]
            if job.anonymous:
                k = min(range(len(anon)), key=anon.__getitem__)
                start = max(start, anon[k])
                anon[k] = start + dur
            free[i] = start + dur
            out[job.id] = (pos, start, dur)
        return out

    def _left(self, job: GradingJob, now: float) -> int:
        """Whole seconds until ``job`` is expected to end (at least 1)."""
        if job.state == "running":
            return math.ceil(self._left_running(job, now))
        pos, start, dur = self._plan(now).get(job.id, (0, 0.0, self._expected(job)))
        return max(1, math.ceil(start + dur))

    def _retry_s(self, now: float, anonymous: Optional[bool]) -> int:
        """Whole seconds until the queue (``anonymous``: its anonymous part) is expected to shrink by one."""
        plan = self._plan(now)
        starts = [s for jid, (_, s, _) in plan.items() if anonymous is None or self._jobs[jid].anonymous == anonymous]
        if not starts:  # nothing of that kind waits: when a thread (an anonymous share) frees
            running = [j for j in self._running.values() if anonymous is None or j.anonymous == anonymous]
            starts = [self._left_running(j, now) for j in running] or [MIN_LEFT_S]
        return max(1, math.ceil(min(starts)))

    def _busy_message(self, key: str, anonymous: bool, job: GradingJob, now: float) -> str:
        left = self._left(job, now)
        if anonymous:
            return (f"one anonymous run at a time per client address: a run from this address is still "
                    f"{job.state}; try again in about {left} s (signed-in students are not limited by address)")
        where = "running" if job.state == "running" else "waiting in the queue"
        what = "submission" if job.kind == "submission" else "run"
        who = "for the instructor" if key == "instructor" else "per student"
        return (f"one grading at a time {who}: your {what} of {job.exercise_id} is still {where}; try again in "
                f"about {left} s (its state: GET /api/gradings/{job.id})")

    def _measured(self, job: GradingJob, seconds: float) -> None:
        seconds = max(0.0, min(seconds, job.time_limit_s + 1.0))
        k = (job.exercise_id, job.kind)
        self._avg[k] = seconds if k not in self._avg else (1 - ALPHA) * self._avg[k] + ALPHA * seconds
        prev = self._avg_kind.get(job.kind)
        self._avg_kind[job.kind] = seconds if prev is None else (1 - ALPHA) * prev + ALPHA * seconds

    def _ended(self, job: GradingJob, state: State, now: Optional[float] = None) -> None:
        job.state, job.finished_at = state, self.clock() if now is None else now
        mine = self._per_key.get(job.key, [])
        if job in mine:
            mine.remove(job)
        if not mine:
            self._per_key.pop(job.key, None)

    def _forget(self, now: float) -> None:
        if now - self._forgot_at < 1.0 and len(self._jobs) <= MAX_KEPT + self.queue_max + self.threads:
            return  # at most once a second (status is polled), unless the table has grown
        self._forgot_at = now
        ended = sorted((j for j in self._jobs.values() if j.finished_at is not None), key=lambda j: j.finished_at)
        kept = [j for j in ended if now - j.finished_at <= self.keep_s][-MAX_KEPT:]  # a flood: the newest
        for j in set(ended) - set(kept):
            del self._jobs[j.id]


def _done_work(progress: ProgressFn) -> Any:
    raise RuntimeError("this grading has already run")


def _settle(fut: Future, value: Any = None, exc: Optional[BaseException] = None) -> None:
    """Set a future's outcome unless it is already settled (a waiter may have cancelled it)."""
    if fut.done():
        return
    try:
        if exc is not None:
            fut.set_exception(exc)
        else:
            fut.set_result(value)
    except Exception:  # noqa: BLE001 - InvalidStateError: settled meanwhile
        log.debug("grading job future was settled meanwhile")
