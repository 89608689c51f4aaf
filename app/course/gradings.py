"""Gradings: ``run`` and ``submit`` through the fair queue, and a queued grading's state.

Student code is graded by :mod:`app.grading` (its default runner is the sandbox, never this process)
on a few grading threads behind a fair queue (:mod:`app.course.queue`: signed-in work first and
round-robin across students, anonymous runs within a bounded share and a short time limit, one
grading in flight per student or anonymous client address), so the event loop keeps answering;
``?wait=false`` and ``GET /api/gradings/{id}`` show a grading's place in the queue and its progress.

* ``run``: anyone; the checks the caller may see, nothing recorded;
* ``submit``: a signed-in student; every check, recorded as a submission.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
import uuid
from concurrent.futures import CancelledError
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any, Callable, Optional

from app.course.assignments import assignment_of, check_submission_limit, past_due
from app.course.catalog import exercise_for, find_exercise
from app.course.context import CourseContext, CourseError, Principal, not_found
from app.course.queue import GradingJob, GradingQueue, ProgressFn, QueueRefused
from app.course.submissions import SubmissionService
from app.course.variants import variant_values
from app.course.visibility import display_names, shown_to_student, student_report
from app.grading import Exercise, GradingUnavailable, Report, default_runner, grade
from app.store.course_models import SubmissionRow

__all__ = ["GradingService", "Grader", "default_grader"]

log = logging.getLogger("app.course")

#: The grader: ``(exercise, source, only, *, time_limit=None, progress=None) -> Report``; tests inject a fake.
#: ``time_limit`` (the grading's budget [s], None: the exercise's) and ``progress`` (a
#: :data:`app.course.queue.ProgressFn`) are passed only to a grader whose signature takes them.
Grader = Callable[..., Report]


def default_grader(exercise: Exercise, source: str, only: Optional[list[str]],
                   time_limit: Optional[float] = None, progress: Optional[ProgressFn] = None) -> Report:
    """:func:`app.grading.grade` with its default runner: the sandbox (or its subprocess stand-in)."""
    return grade(exercise, source, only=only, time_limit=time_limit, progress=progress)


def _warm_default_runner() -> None:
    """Start the default runner's spare sandbox workers now, so the first grading does not wait for them."""
    try:
        runner = default_runner()
    except GradingUnavailable:
        return  # the health answer and every grading say why
    warm = getattr(runner, "warm", None)
    if warm is not None:
        warm()


def _keywords(fn: Callable[..., Any]) -> set[str]:
    """The keyword arguments ``fn`` takes (``{"*"}`` when it takes any)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return set()
    if any(q.kind is inspect.Parameter.VAR_KEYWORD for q in params):
        return {"*"}
    return {q.name for q in params if q.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                                  inspect.Parameter.KEYWORD_ONLY)}


def _error_view(exc: BaseException) -> dict[str, Any]:
    """A failed grading's error as the API's error body plus its status: ``{"status", "message", "detail"}``."""
    if not isinstance(exc, CourseError):
        exc = CourseError(503, (), f"the grading did not run: {exc or type(exc).__name__}", "unavailable")
    detail = [{"loc": list(loc), "msg": msg, "type": exc.type} for loc, msg in exc.errors]
    message = "; ".join(f"{'.'.join(str(x) for x in loc)}: {msg}" if loc else msg for loc, msg in exc.errors)
    return {"status": exc.status, "message": message, "detail": detail}


def _json_report(report: Report) -> dict[str, Any]:
    from app.store.store import _clean

    return _clean(report.to_dict())


def _grading_key(p: Principal, client: str) -> tuple[str, bool]:
    """Who a grading counts against (one in flight each) and whether it is anonymous."""
    if p.is_student:
        return f"student:{p.student_id}", False
    if p.is_instructor:
        return "instructor", False
    return f"client:{client}", True


def _grading_info(job: GradingJob) -> dict[str, Any]:
    """How a finished grading went through the queue (the ``grading`` member of its answer)."""
    return {"id": job.id, "position": job.position_at_submit, "estimated_wait_s": job.wait_estimate_at_submit,
            "waited_s": job.waited_s, "ran_s": job.ran_s, "time_limit_s": job.time_limit_s,
            "anonymous": job.anonymous, "note": job.note}


class GradingService:
    """The grader, the fair queue in front of it, and the gradings of ``run`` and ``submit``.

    Parameters
    ----------
    ctx
        The shared course state (settings for the queue and time limits, grading availability).
    submissions
        Where a recorded submission is read back (its answer is the owner's view of it).
    grader
        Grades one submission (see :data:`Grader`); default :func:`default_grader`.
    """

    def __init__(self, ctx: CourseContext, submissions: SubmissionService, grader: Grader | None = None):
        self.ctx = ctx
        self.submissions = submissions
        self.grader: Grader = grader or default_grader
        #: The fair queue in front of the grading threads (made in :meth:`start`).
        self.queue: Optional[GradingQueue] = None

    # -- life cycle ----------------------------------------------------------------------
    def new_queue(self) -> GradingQueue:
        """A new (not started) fair queue for the grading threads, as the settings say (one in flight per key)."""
        st = self.ctx.settings
        return GradingQueue(st.grading_threads, st.anonymous_grading_threads, queue_max=st.grading_queue_max,
                            anonymous_queue_max=st.anonymous_queue_max, per_key=1)

    def start(self) -> None:
        """Start the queue's grading threads (and the default runner's spare sandboxes)."""
        self.queue = self.new_queue()
        self.queue.start()
        if self.grader is default_grader:
            _warm_default_runner()

    def stop(self) -> None:
        """End the queue: waiting gradings are answered 503."""
        if self.queue is not None:
            self.queue.shutdown("the server is stopping; submit again when it is back")
            self.queue = None

    # -- grading ---------------------------------------------------------------------------
    def _call_grader(self, ex: Exercise, source: str, only: Optional[list[str]], time_limit: Optional[float],
                     progress: ProgressFn) -> Report:
        """The grader with the keyword arguments its signature takes (an injected fake may take neither)."""
        accepts = _keywords(self.grader)
        kwargs: dict[str, Any] = {}
        if time_limit is not None and ("time_limit" in accepts or "*" in accepts):
            kwargs["time_limit"] = time_limit
        if "progress" in accepts or "*" in accepts:
            kwargs["progress"] = progress
        try:
            return self.grader(ex, source, only, **kwargs)
        except GradingUnavailable as exc:
            raise CourseError(503, (), f"grading is unavailable: {exc.reason}", "grading_unavailable") from None

    async def _queue_grading(self, kind: str, ex: Exercise, source: str, names: Optional[list[str]], due: bool,
                             p: Principal, client: str, finish: Callable[[Report], dict[str, Any]],
                             wait: bool) -> dict[str, Any]:
        """Queue one grading; with ``wait`` its answer (``finish(report)`` plus ``grading``), else its state.

        Anonymous gradings get LAB_ANONYMOUS_TIME_LIMIT_S (at most the exercise's limit) as the grader's
        time limit; signed-in ones the exercise's. Refusals of the queue become 429 / 503 with Retry-After.
        """
        queue = self.queue
        if queue is None:
            raise CourseError(503, (), "the server is starting or stopping; try again", "unavailable",
                              headers={"Retry-After": "5"})
        checks = [c for c in ex.checks if names is None or c.name in names]
        if checks:
            await asyncio.to_thread(self.ctx.require_grading)  # may probe the sandbox: off the event loop
        key, anonymous = _grading_key(p, client)
        own_limit = float(ex.meta.time_limit)
        limit = min(own_limit, self.ctx.settings.anonymous_time_limit_s) if anonymous else None
        note = None
        if anonymous and limit is not None and limit < own_limit:
            note = (f"anonymous runs get {limit:g} s; signed-in students get the exercise's {own_limit:g} s "
                    "and a place ahead of anonymous runs in the queue")
        shown = display_names(checks, due)

        def work(progress: ProgressFn) -> dict[str, Any]:
            def seen(done: int, total: int, current: Optional[str] = None) -> None:
                progress(done, total, shown.get(current, "a check") if current else None)

            try:
                report = (self._call_grader(ex, source, names, limit, seen) if checks
                          else Report(ex.id, ex.meta.title, ()))
                return finish(report)
            except CourseError:
                raise
            except Exception as exc:  # noqa: BLE001 - the grader's or the recording's fault: logged, then a 500
                log.exception("grading %s of %s failed", kind, ex.id)
                raise CourseError(500, (), "internal server error: the grading could not be completed; it has "
                                           "been logged", "internal_error") from exc

        try:
            job = queue.submit(kind=kind, exercise_id=ex.id, key=key, anonymous=anonymous,
                               time_limit_s=own_limit if limit is None else limit, checks_total=len(checks),
                               work=work, owner=None if anonymous else key, note=note)
        except QueueRefused as exc:
            raise CourseError(exc.status, (), exc.message, exc.type,
                              headers={"Retry-After": str(exc.retry_after)}) from None
        if not wait:
            return self._grading_view(job, queue)
        # Grading blocks for seconds (the sandboxed processes): a grading thread, not the loop. shield: a
        # client that goes away does not cancel the job (a submission is still recorded).
        try:
            body = await asyncio.shield(asyncio.wrap_future(job.future))
        except CourseError:
            raise
        except Exception as exc:  # noqa: BLE001 - e.g. the queue was shut down before the job ran
            err = _error_view(exc)
            raise CourseError(err["status"], (), err["message"], "unavailable") from None
        return {**body, "grading": _grading_info(job)}

    def _grading_view(self, job: GradingJob, queue: GradingQueue) -> dict[str, Any]:
        """A grading's state (``GET /api/gradings/{id}``): place in ``queue``, estimates, progress, outcome."""
        st = queue.status(job)
        out: dict[str, Any] = {"id": job.id, "kind": job.kind, "exercise_id": job.exercise_id, **st,
                               "status_url": f"/api/gradings/{job.id}", "note": job.note, "result": None,
                               "error": None}
        if st["state"] in ("done", "failed"):
            # the queue marks the job ended just before it settles the future: wait those microseconds
            try:
                exc = job.future.exception(timeout=10)
            except (CancelledError, FutureTimeout) as gone:
                exc = gone
            if exc is None:
                out["result"] = {**job.future.result(), "grading": _grading_info(job)}
            else:
                out["error"] = _error_view(exc)
        return out

    def grading(self, grading_id: str, p: Principal) -> dict[str, Any]:
        """The state of a grading queued by ``run``/``submit``: the caller's own (an anonymous one: whoever has
        its id, an unguessable 128-bit value); others and gradings ended long ago are "not found"."""
        queue = self.queue
        job = queue.get(grading_id) if queue is not None else None
        mine = job is not None and (job.owner is None or p.is_instructor
                                    or (p.is_student and job.owner == f"student:{p.student_id}"))
        if queue is None or job is None or not mine:
            keep = queue.keep_s if queue is not None else 0
            raise not_found(("path", "grading_id"), f"no grading {grading_id!r} (the outcome of a grading is "
                                                    f"kept for {keep:g} s after it ends)")
        return self._grading_view(job, queue)

    async def run(self, exercise_id: str, source: str, p: Principal, client: str = "unknown",
                  wait: bool = True) -> dict[str, Any]:
        """Run the checks the caller may see on ``source``; nothing is recorded.

        Parameters
        ----------
        exercise_id, source
            The exercise and the student's file.
        p
            The caller (anyone).
        client
            The caller's address (as the sign-in limits take it): anonymous callers get one run in flight each.
        wait
            True: the student view of the report (plus ``grading``); False: the grading's state at once.
        """
        find_exercise(exercise_id)
        with self.ctx.db()() as s:
            a = assignment_of(s, exercise_id)
        due = past_due(a, self.ctx.clock())
        # a student's visible checks run on their own numbers, as their submission will be graded
        ex = exercise_for(self.ctx, a, exercise_id, p.student_id if p.is_student else None)
        names = [c.name for c in ex.checks if shown_to_student(c.visibility, due)]
        return await self._queue_grading("run", ex, source, names, due, p, client,
                                         lambda report: student_report(report, due), wait)

    async def submit(self, exercise_id: str, source: str, p: Principal, client: str = "unknown",
                     wait: bool = True) -> dict[str, Any]:
        """Grade all checks and record the submission of a signed-in student; the student view is returned
        (``wait``; else the grading's state at once, the submission being recorded when it is graded).

        ``p`` is a student (the route's dependency answers anyone else with 401 or 403). The submission
        time is when it was sent, not when a grader became free: waiting in the queue at a deadline never
        makes a submission late.
        """
        find_exercise(exercise_id)
        with self.ctx.db()() as s:
            a = assignment_of(s, exercise_id)
            check_submission_limit(s, a, p.student_id, exercise_id)
            due = past_due(a, self.ctx.clock())
        submitted_at = self.ctx.clock()
        values = variant_values(self.ctx, a, exercise_id, p.student_id)
        ex = find_exercise(exercise_id, variant=values)

        def record(report: Report) -> dict[str, Any]:
            sub_id = uuid.uuid4().hex
            with self.ctx.db().begin() as s:
                a = assignment_of(s, exercise_id)
                check_submission_limit(s, a, p.student_id, exercise_id)  # again: a parallel one may have landed
                s.add(SubmissionRow(id=sub_id, exercise_id=ex.id, student_id=p.student_id,
                                    submitted_at=submitted_at, graded_at=self.ctx.clock(), score=report.score,
                                    max_score=report.max_score, source=source, report=_json_report(report),
                                    origin="web", variant=values))
            self.ctx.submission_recorded(submission_id=sub_id, student_id=p.student_id, exercise_id=ex.id,
                                         score=report.score, max_score=report.max_score, timestamp=self.ctx.clock())
            return self.submissions.get_submission(sub_id, p)

        return await self._queue_grading("submission", ex, source, None, due, p, client, record, wait)
