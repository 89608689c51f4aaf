"""Course operations behind the API: identities, exercises, submissions, assignments, gradebook, batches.

:class:`CourseService` is started with the app (after the job store) and
holds no HTTP code: the routers in ``app/api`` translate requests into its
calls and its :class:`CourseError` into error responses. Every method that
returns data takes the caller's :class:`Principal` and checks on the server
what that caller may see:

* anonymous: the exercise list and pages, and the visible checks of ``run``;
* a student: the above plus their OWN submissions (another student's id is
  answered "not found", so ids cannot be probed);
* the instructor: everything, including full reports.

Student code is graded by :mod:`app.grading` (its default runner is the
sandbox, never this process) on a few grading threads behind a fair queue
(:mod:`app.course.queue`: signed-in work first and round-robin across
students, anonymous runs within a bounded share and a short time limit, one
grading in flight per student or anonymous client address), so the event
loop keeps answering; ``?wait=false`` and ``GET /api/gradings/{id}`` show a
grading's place in the queue and its progress.

Late penalties and due-date visibility are computed when read,
from the stored submission time and the assignment's current settings, with
an injectable clock (``service.clock``), so an instructor who moves a due
date changes every affected grade consistently.

Late policy: a submission ``d`` days after the due date (``d`` rounded up to
whole days) loses ``per_day x min(d, max_days)`` of the exercise's maximum
score (``max_days`` null: no cap), never more than its raw score.
"""

from __future__ import annotations

import asyncio
import hmac
import inspect
import logging
import math
import re
import sys
import time
import uuid
from concurrent.futures import CancelledError
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from sqlalchemy import delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import sessionmaker

from app.course.auth import (LimitStorage, RateLimitUnavailable, RosterError, hash_code, instructor_token,
                             new_access_code, new_token, parse_roster, token_digest, verify_code)
from app.course.queue import GradingJob, GradingQueue, ProgressFn, QueueRefused
from app.course.render import render_statement
from app.grading import (Exercise, ExerciseNotFound, GradingUnavailable, Report, default_runner, grade,
                         grading_availability, list_exercises, load_exercise)
from app.grading.export import GRADEBOOK_FIELDS, to_gradescope, to_prairielearn, write_gradebook
from app.settings import Settings
from app.spreadsheet import write_csv
from app.store.course_models import (ApiTokenRow, AssignmentRow, CourseJobRow, SessionRow, StudentRow,
                                     SubmissionRow)

__all__ = ["CourseService", "CourseError", "Principal", "ANONYMOUS", "SECTION_TITLES", "first_start_message",
           "error_line", "late_penalty", "Grader", "student_report"]

log = logging.getLogger("app.course")

#: Titles of the chapter's sections (Craig, ch. 10), for grouping the exercise list.
SECTION_TITLES = {
    "10.1": "Introduction", "10.2": "Nonlinear and time-varying systems",
    "10.3": "Multi-input, multi-output control systems", "10.4": "The control problem for manipulators",
    "10.5": "Practical considerations", "10.6": "Current industrial-robot control systems",
    "10.7": "Lyapunov stability analysis", "10.8": "Cartesian-based control systems", "10.9": "Adaptive control",
}

DAY_S = 86_400.0
#: The grader: ``(exercise, source, only, *, time_limit=None, progress=None) -> Report``; tests inject a fake.
#: ``time_limit`` (the grading's budget [s], None: the exercise's) and ``progress`` (a
#: :data:`app.course.queue.ProgressFn`) are passed only to a grader whose signature takes them.
Grader = Callable[..., Report]
_LINE = re.compile(r"\bline (\d+)\b")


class CourseError(Exception):
    """An error for the client: HTTP status, ``(loc, message)`` pairs and a type."""

    def __init__(self, status: int, loc: tuple[Any, ...], message: str, type_: str = "value_error",
                 headers: dict[str, str] | None = None):
        self.status, self.errors, self.type, self.headers = status, [(loc, message)], type_, headers
        super().__init__(message)


def _not_found(loc: tuple[Any, ...], what: str) -> CourseError:
    return CourseError(404, loc, what, "not_found")


@dataclass(frozen=True)
class Principal:
    """Who is calling: ``role`` anonymous | student | instructor, and how they authenticated."""

    role: str
    student_id: Optional[str] = None
    name: Optional[str] = None
    csrf_token: Optional[str] = None
    session_id: Optional[str] = None
    via: str = "none"  # "none" | "cookie" | "bearer"

    @property
    def is_instructor(self) -> bool:
        return self.role == "instructor"

    @property
    def is_student(self) -> bool:
        return self.role == "student"

    def public(self) -> dict[str, Any]:
        return {"role": self.role, "student_id": self.student_id, "name": self.name, "csrf_token": self.csrf_token}


ANONYMOUS = Principal("anonymous")


def error_line(message: str) -> Optional[int]:
    """The line of the student's file a check message refers to ("... (line 12)"), else None."""
    m = _LINE.search(message or "")
    return int(m.group(1)) if m else None


def _with_lines(report: dict[str, Any]) -> dict[str, Any]:
    for c in report.get("checks", []):
        c["error_line"] = error_line(c.get("message", ""))
    return report


def student_report(report: Report, after_due_date: bool) -> dict[str, Any]:
    """The student's view of a report as a dict, with ``error_line`` per check.

    On top of :meth:`Report.for_student` (hidden checks lose message, plot and
    details), a check the student may not know yet also loses its name and type
    ("hidden check 2"): names such as "closed loop on another trajectory" hint at
    the hidden scenario, and the exercise page lists hidden checks only by count.
    """
    d = report.for_student(after_due_date=after_due_date).to_dict()
    n = 0
    for c in d["checks"]:
        if c["visibility"] == "hidden" or (c["visibility"] == "after_due_date" and not after_due_date):
            n += 1
            c["name"] = (f"hidden check {n}" if c["visibility"] == "hidden"
                         else f"check shown after the due date ({n})")
            c["type"], c["elapsed"] = "hidden", 0.0
    return _with_lines(d)




def late_penalty(submitted_at: float, score: float, max_score: float, assignment: Optional[AssignmentRow]
                 ) -> tuple[bool, float, int]:
    """``(late, penalty points, days late counted)`` of a submission under an assignment's policy."""
    if assignment is None or submitted_at <= assignment.due_at:
        return False, 0.0, 0
    days = math.ceil((submitted_at - assignment.due_at) / DAY_S)
    counted = days if assignment.late_max_days is None else min(days, assignment.late_max_days)
    penalty = min(max(score, 0.0), assignment.late_per_day * counted * max_score)
    return True, round(penalty, 6), counted


def first_start_message(token_file: Optional[Path], new: bool) -> str:
    """What the server prints about the instructor's credential: a few short lines, never the token itself
    (a log is read by more people than the instructor)."""
    if token_file is None:
        return "instructor: the credential is LAB_INSTRUCTOR_TOKEN; sign in at /instructor"
    lines = [f"instructor: {'a new credential was generated' if new else 'credential'} in {token_file}",
             f"  show it:  cat {token_file}",
             "  sign in at /instructor with it (scripts: 'Authorization: Bearer <token>')"]
    return "\n".join(lines)


def _default_grader(exercise: Exercise, source: str, only: Optional[list[str]],
                    time_limit: Optional[float] = None, progress: Optional[ProgressFn] = None) -> Report:
    # app.grading's default runner: the sandbox (or its subprocess stand-in), never this process.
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


def _display_names(checks: list[Any], after_due_date: bool) -> dict[str, str]:
    """Check name -> the name the student may see (as :func:`student_report` renames hidden checks)."""
    out, n = {}, 0
    for c in checks:
        if c.visibility == "hidden" or (c.visibility == "after_due_date" and not after_due_date):
            n += 1
            out[c.name] = (f"hidden check {n}" if c.visibility == "hidden"
                           else f"check shown after the due date ({n})")
        else:
            out[c.name] = c.name
    return out


def _error_view(exc: BaseException) -> dict[str, Any]:
    """A failed grading's error as the API's error body plus its status: ``{"status", "message", "detail"}``."""
    if not isinstance(exc, CourseError):
        exc = CourseError(503, (), f"the grading did not run: {exc or type(exc).__name__}", "unavailable")
    detail = [{"loc": list(loc), "msg": msg, "type": exc.type} for loc, msg in exc.errors]
    message = "; ".join(f"{'.'.join(str(x) for x in loc)}: {msg}" if loc else msg for loc, msg in exc.errors)
    return {"status": exc.status, "message": message, "detail": detail}


def _storage_answers(limiter: Any) -> bool:
    """Whether a shared limiter's storage answers a ping (limits' ``Storage.check``); False on any error."""
    try:
        return bool(limiter.storage.check())
    except Exception:  # noqa: BLE001 - a health probe reports, it never raises
        return False


def _iso(t: float) -> str:
    from datetime import datetime, timezone

    return datetime.fromtimestamp(t, timezone.utc).isoformat().replace("+00:00", "Z")


def _examples_module() -> Any:
    try:
        from app.grading import examples
    except ImportError:
        return None
    return examples


class CourseService:
    """Course state and rules (see the module docstring).

    Parameters
    ----------
    settings
        Server settings (instructor token, data dir, lifetimes, rate limits).
    clock
        POSIX time source for deadlines, sessions and submission times (tests inject one).
    grader
        Grades one submission; default :func:`app.grading.grade` with the sandboxed runner.
    availability
        ``() -> {"available", "level", "required", "reason"}``: may student code run now? Default:
        :func:`app.grading.grading_availability` for the default grader; an injected grader is taken
        to be available unless this says otherwise.
    """

    def __init__(self, settings: Settings, clock: Callable[[], float] = time.time, grader: Grader | None = None,
                 availability: Callable[[], dict[str, Any]] | None = None):
        self.settings = settings
        self.clock = clock
        self.grader: Grader = grader or _default_grader
        if availability is None:
            # refresh: a failed probe is tried again after a minute (installing bubblewrap needs no restart)
            availability = ((lambda: grading_availability(refresh=True)) if grader is None else
                            (lambda: {"available": True, "level": "injected", "required": "injected",
                                      "reason": "a grader given by the caller"}))
        self.availability = availability
        self.store: Any = None
        self.executor: Any = None
        self._session: Any = None
        self._instructor_token: Optional[str] = None
        self.instructor_token_file: Optional[Path] = None
        #: The fair queue in front of the grading threads (made in :meth:`start`).
        self.queue: Optional[GradingQueue] = None
        # Sign-in limits an attacker cannot turn against a user: failures count per (id, address) pair and
        # per address; per id alone (an attacker spread over addresses) they only add a short, growing delay.
        # LAB_RATE_LIMIT_STORAGE: in this process (memory://) or shared by every process using one Redis.
        limits = self._limits = LimitStorage(settings.rate_limit_storage, settings.rate_limit_key_prefix)
        self.pair_limiter = limits.rate_limiter("pair", settings.login_max_failures, settings.login_window_s)
        self.client_limiter = limits.rate_limiter("client", settings.login_max_failures_per_client,
                                                  settings.login_window_s)
        self.id_delay = limits.failure_delay("id", settings.login_max_failures, settings.login_window_s)

    # -- life cycle -----------------------------------------------------------------
    def data_dir(self) -> Path:
        return self.settings.resolved_data_dir()

    def start(self, store: Any, executor: Any = None) -> None:
        """Attach to the started job store (same engine and tables) and settle the instructor credential."""
        self.store, self.executor = store, executor
        self._own_executor = None
        if self.settings.grading_backend == "celery":
            # Batch and regrade jobs go to Celery workers (several machines, one PostgreSQL database).
            from app.jobs import CeleryJobExecutor

            self.executor = self._own_executor = CeleryJobExecutor(store)
            self.executor.start()
        self._session = sessionmaker(store.engine, expire_on_commit=False)
        token, path, new = instructor_token(self.settings.instructor_token, self.data_dir())
        self._instructor_token, self.instructor_token_file = token, path
        self.queue = self.grading_queue()
        self.queue.start()
        if self.grader is _default_grader:
            _warm_default_runner()
        print(first_start_message(path, new), file=sys.stderr, flush=True)

    def grading_queue(self) -> GradingQueue:
        """A new (not started) fair queue for the grading threads, as the settings say (one in flight per key)."""
        st = self.settings
        return GradingQueue(st.grading_threads, st.anonymous_grading_threads, queue_max=st.grading_queue_max,
                            anonymous_queue_max=st.anonymous_queue_max, per_key=1)

    def stop(self) -> None:
        if getattr(self, "_own_executor", None) is not None:
            self._own_executor.shutdown()
            self._own_executor = None
        if self.queue is not None:
            self.queue.shutdown("the server is stopping; submit again when it is back")
            self.queue = None

    def _db(self) -> Any:
        if self._session is None:
            raise CourseError(503, (), "the server is starting or stopping; try again", "unavailable")
        return self._session

    # -- identity -------------------------------------------------------------------
    def resolve(self, cookie: Optional[str], authorization: Optional[str]) -> Principal:
        """The caller from a bearer token (wins) or the session cookie; anonymous if neither.

        A bearer token that is not valid is an error (401), not anonymity: a
        script with a stale token must learn it.
        """
        if authorization:
            scheme, _, value = authorization.partition(" ")
            value = value.strip()
            if scheme.lower() != "bearer" or not value:
                raise CourseError(401, ("header", "Authorization"), "expected 'Bearer <token>'", "unauthorized")
            return self._bearer(value)
        if cookie:
            now = self.clock()
            with self._db()() as s:
                row = s.get(SessionRow, token_digest(cookie))
                if row is not None and row.expires_at > now:
                    return Principal(row.role, row.student_id, self._name(s, row.student_id), row.csrf_token,
                                     row.id, "cookie")
        return ANONYMOUS

    def _bearer(self, token: str) -> Principal:
        if self._instructor_token and hmac.compare_digest(token.encode(), self._instructor_token.encode()):
            return Principal("instructor", via="bearer")
        with self._db()() as s:
            row = s.get(ApiTokenRow, token_digest(token))
            if row is None or row.expires_at <= self.clock():
                raise CourseError(401, ("header", "Authorization"), "the bearer token is not valid or has expired",
                                  "unauthorized")
            return Principal(row.role, row.student_id, self._name(s, row.student_id), via="bearer")

    @staticmethod
    def _name(s: Any, student_id: Optional[str]) -> Optional[str]:
        if student_id is None:
            return None
        row = s.get(StudentRow, student_id)
        return row.name if row is not None else None

    def _limited(self, keys: list[tuple[Any, str]]) -> None:
        wait = max(lim.retry_after(k) for lim, k in keys)
        if wait > 0:
            raise CourseError(429, (), f"too many failed sign-in attempts; try again in {math.ceil(wait)} s",
                              "rate_limited", headers={"Retry-After": str(math.ceil(wait))})

    def login(self, student_id: Optional[str], code: Optional[str], token: Optional[str], client: str
              ) -> tuple[Principal, str]:
        """Check credentials and open a session: ``(principal, cookie value)``.

        Failed attempts are counted per (student id or "instructor", client address) pair and per client
        address: over either limit that pair or address gets 429 for the window, so failures from one
        address never lock out the same id elsewhere. Per student id across addresses, failures beyond
        the free ones add a growing delay (at most a minute), not a lockout. The instructor has no
        per-id delay: an attacker can only block their own address.

        If the shared storage of these limits (LAB_RATE_LIMIT_STORAGE) cannot be reached, sign-in fails
        closed: 503 with the reason, before any credential is checked (and when a failure cannot be counted).
        """
        who = "instructor" if token is not None else f"student:{student_id}"
        keys: list[tuple[Any, str]] = [(self.pair_limiter, f"{who}|{client}"), (self.client_limiter, client)]
        if token is None:
            keys.append((self.id_delay, who))
        try:
            self._limited(keys)
        except RateLimitUnavailable as exc:
            raise CourseError(503, (), str(exc), "unavailable", headers={"Retry-After": "30"}) from None
        if token is not None:
            ok = bool(self._instructor_token) and hmac.compare_digest(token.encode(), self._instructor_token.encode())
            role, sid = "instructor", None
        else:
            with self._db()() as s:
                row = s.get(StudentRow, student_id) if student_id else None
                # Verify against a dummy hash for unknown ids too, so timing does not reveal the roster.
                ok = verify_code(code or "", row.code_hash if row is not None else _DUMMY_HASH) and row is not None
            role, sid = "student", student_id
        if not ok:
            try:
                for lim, k in keys:
                    lim.fail(k)
            except RateLimitUnavailable as exc:  # an uncounted failure must not pass as an ordinary 401
                raise CourseError(503, (), str(exc), "unavailable", headers={"Retry-After": "30"}) from None
            raise CourseError(401, ("body",), "the credentials are not valid", "unauthorized")
        try:
            self.pair_limiter.reset(f"{who}|{client}")
            self.id_delay.reset(who)
        except RateLimitUnavailable:  # the credentials are right: sign in; the old failures expire on their own
            log.warning("signed in without resetting the sign-in limits of %s (their storage failed)", who)
        cookie, csrf = new_token(), new_token()
        now = self.clock()
        with self._db().begin() as s:
            s.execute(delete(SessionRow).where(SessionRow.expires_at <= now))
            s.add(SessionRow(id=token_digest(cookie), role=role, student_id=sid, csrf_token=csrf, created_at=now,
                             expires_at=now + self.settings.session_lifetime_s))
            name = self._name(s, sid)
        return Principal(role, sid, name, csrf, token_digest(cookie), "cookie"), cookie

    def logout(self, p: Principal) -> None:
        if p.session_id:
            with self._db().begin() as s:
                s.execute(delete(SessionRow).where(SessionRow.id == p.session_id))

    def create_api_token(self, p: Principal) -> dict[str, Any]:
        if p.role == "anonymous":
            raise CourseError(401, (), "sign in first", "unauthorized")
        token, now = new_token(), self.clock()
        expires = now + self.settings.api_token_lifetime_s
        with self._db().begin() as s:
            s.add(ApiTokenRow(id=token_digest(token), role=p.role, student_id=p.student_id, created_at=now,
                              expires_at=expires))
        return {"token": token, "expires_at": _iso(expires)}

    @staticmethod
    def require_instructor(p: Principal) -> None:
        if p.role == "anonymous":
            raise CourseError(401, (), "sign in as the instructor", "unauthorized")
        if not p.is_instructor:
            raise CourseError(403, (), "this endpoint is for the instructor", "forbidden")

    # -- roster ---------------------------------------------------------------------
    def import_roster(self, text: str, reset_codes: bool = False) -> dict[str, Any]:
        """Add or update the students of a roster CSV; new students (or all, with ``reset_codes``) get a code.

        The codes are returned once, here, and stored hashed. Hashing is slow on purpose (scrypt, ~50 ms a
        code): it is done before the write transaction, so the database's write lock is held for
        milliseconds, not seconds; the route runs this method in a thread (never on the event loop).
        """
        try:
            entries = parse_roster(text)
        except RosterError as exc:
            raise CourseError(422, ("body",), f"roster: {exc}") from None
        with self._db()() as s:
            known = set(s.scalars(select(StudentRow.student_id)))
        fresh: dict[str, tuple[str, str]] = {}  # student id -> (code, its hash)

        def code_for(student_id: str) -> tuple[str, str]:
            if student_id not in fresh:
                c = new_access_code()
                fresh[student_id] = (c, hash_code(c))
            return fresh[student_id]

        # the CPU work, outside any transaction: a code and its hash for each student who gets one (one
        # added or removed by another request meanwhile is hashed inside the transaction: rare)
        for e in entries:
            if reset_codes or e.student_id not in known:
                code_for(e.student_id)

        created = updated = 0
        out = []
        now = self.clock()
        with self._db().begin() as s:
            for e in entries:
                row = s.get(StudentRow, e.student_id)
                code = None
                if row is None:
                    code, digest = code_for(e.student_id)
                    s.add(StudentRow(student_id=e.student_id, name=e.name, last_name=e.last_name,
                                     first_name=e.first_name, email=e.email, code_hash=digest,
                                     created_at=now))
                    created += 1
                else:
                    row.name, row.last_name, row.first_name, row.email = e.name, e.last_name, e.first_name, e.email
                    if reset_codes:
                        code, digest = code_for(e.student_id)
                        row.code_hash = digest
                        # A new code ends what the old one opened: sessions and API tokens.
                        s.execute(delete(SessionRow).where(SessionRow.student_id == e.student_id))
                        s.execute(delete(ApiTokenRow).where(ApiTokenRow.student_id == e.student_id))
                    updated += 1
                item = {"student_id": e.student_id, "name": e.name, "last_name": e.last_name,
                        "first_name": e.first_name, "email": e.email}
                if code is not None:
                    item["code"] = code
                    # a fragment: browsers never send it, so the code stays out of every access log
                    item["signin_link"] = f"/signin#student={e.student_id}&code={code}"
                out.append(item)
        return {"created": created, "updated": updated, "students": out}

    def list_students(self) -> list[dict[str, Any]]:
        with self._db()() as s:
            rows = s.scalars(select(StudentRow).order_by(StudentRow.student_id)).all()
            return [_student_dict(r) for r in rows]

    # -- exercises ------------------------------------------------------------------
    def _exercise(self, exercise_id: str, loc: tuple[Any, ...] = ("path", "exercise_id")) -> Exercise:
        try:
            return load_exercise(exercise_id) if _SAFE_ID.match(exercise_id) else _raise_unknown(exercise_id)
        except ExerciseNotFound:
            raise _not_found(loc, f"no exercise {exercise_id!r}; known: {', '.join(self._all_ids())}") from None

    def _all_ids(self) -> list[str]:
        ex = _examples_module()
        return list_exercises() + (ex.list_examples() if ex is not None else [])

    def _assignments(self, s: Any) -> list[AssignmentRow]:
        return list(s.scalars(select(AssignmentRow).order_by(AssignmentRow.created_at, AssignmentRow.id)))

    def _assignment_of(self, s: Any, exercise_id: str) -> Optional[AssignmentRow]:
        """The (first) assignment an exercise belongs to, or None."""
        for a in self._assignments(s):
            if exercise_id in (a.exercises or []):
                return a
        return None

    def _past_due(self, a: Optional[AssignmentRow]) -> bool:
        return a is not None and self.clock() >= a.due_at

    def catalog(self, p: Principal) -> dict[str, Any]:
        """The exercise list grouped by section; a student's own status per item."""
        items: list[dict[str, Any]] = []
        for eid in list_exercises():
            ex = load_exercise(eid)
            kind = "programming" if eid == "programming_exercise" else ex.meta.kind
            items.append({"id": eid, "number": ex.meta.number, "title": ex.meta.title, "section": ex.meta.section,
                          "kind": kind, "max_score": ex.max_score, "status": None})
        exm = _examples_module()
        if exm is not None:
            for eid in exm.list_examples():
                try:
                    meta = exm.load_example(eid).meta
                except Exception:  # noqa: BLE001 - a broken example must not hide the list
                    log.exception("example %s could not be loaded", eid)
                    continue
                items.append({"id": eid, "number": meta.number, "title": meta.title, "section": meta.section,
                              "kind": "example", "max_score": None, "status": None})
        if p.is_student:
            with self._db()() as s:
                rows = s.execute(select(SubmissionRow.exercise_id, SubmissionRow.score, SubmissionRow.submitted_at)
                                 .where(SubmissionRow.student_id == p.student_id)
                                 .order_by(SubmissionRow.submitted_at)).all()
            by_ex: dict[str, list[float]] = {}
            for eid, score, _ in rows:
                by_ex.setdefault(eid, []).append(score)
            for it in items:
                scores = by_ex.get(it["id"])
                if scores:
                    it["status"] = {"attempts": len(scores), "best_score": max(scores), "last_score": scores[-1]}
        sections: dict[str, list[dict[str, Any]]] = {}
        kind_order = {"example": 0, "exercise": 1, "programming": 2}
        for it in sorted(items, key=lambda i: (_num_key(i["section"]), kind_order.get(i["kind"], 1),
                                               _num_key(i["number"]))):
            sections.setdefault(it.pop("section"), []).append(it)
        return {"sections": [{"number": sec, "title": SECTION_TITLES.get(sec, ""), "items": its}
                             for sec, its in sorted(sections.items(), key=lambda kv: _num_key(kv[0]))]}

    def exercise_detail(self, exercise_id: str, p: Principal) -> dict[str, Any]:
        """Statement (HTML + MathML), starter, required functions and the checks the caller may know about."""
        exm = _examples_module()
        if exm is not None and _SAFE_ID.match(exercise_id) and exercise_id in exm.list_examples():
            e = exm.load_example(exercise_id)
            m = e.meta
            return {"id": m.id, "number": m.number, "title": m.title, "section": m.section, "kind": "example",
                    "statement_html": render_statement(e.statement()), "starter": "", "functions": [],
                    "checks": [], "hidden": {"count": 0, "points": 0.0}, "max_score": 0.0,
                    "scenario": e.scenario(), "assignment": None,
                    "diagram_svg": _diagram(getattr(e, "folder", None))}
        ex = self._exercise(exercise_id)
        with self._db()() as s:
            a = self._assignment_of(s, exercise_id)
            assignment = self._assignment_view(s, a, exercise_id, p) if a is not None else None
        due = self._past_due(a) or p.is_instructor
        shown, hidden_n, hidden_pts = [], 0, 0.0
        for c in ex.checks:
            if c.visibility == "visible" or (c.visibility == "after_due_date" and due) or p.is_instructor:
                shown.append({"name": c.name, "points": float(c.points), "visibility": c.visibility})
            else:
                hidden_n += 1
                hidden_pts += float(c.points)
        return {"id": ex.id, "number": ex.meta.number, "title": ex.meta.title, "section": ex.meta.section,
                "kind": "programming" if ex.id == "programming_exercise" else ex.meta.kind,
                "statement_html": render_statement(ex.statement()), "starter": ex.starter(),
                "functions": [{"name": f.name, "signature": f.signature, "doc": f.doc} for f in ex.functions],
                "checks": shown, "hidden": {"count": hidden_n, "points": hidden_pts}, "max_score": ex.max_score,
                "scenario": None, "assignment": assignment, "diagram_svg": _diagram(ex.folder)}

    def _assignment_view(self, s: Any, a: AssignmentRow, exercise_id: str, p: Principal) -> dict[str, Any]:
        left = None
        if a.submission_limit is not None:
            used = self._count(s, p.student_id, exercise_id) if p.is_student else 0
            left = max(0, a.submission_limit - used)
        return {"id": a.id, "title": a.title, "due_at": _iso(a.due_at),
                "late_policy": {"per_day": a.late_per_day, "max_days": a.late_max_days},
                "submission_limit": a.submission_limit, "submissions_left": left, "counts": a.counts}

    @staticmethod
    def _count(s: Any, student_id: Optional[str], exercise_id: str) -> int:
        return s.scalar(select(func.count()).select_from(SubmissionRow).where(
            SubmissionRow.student_id == student_id, SubmissionRow.exercise_id == exercise_id)) or 0

    def require_grading(self) -> None:
        """503 with the reason when student code cannot be confined here (nothing is graded or counted)."""
        status = self.grading_status()
        if not status["available"]:
            raise CourseError(503, (), f"grading is unavailable: {status['reason']}", "grading_unavailable")

    def grading_status(self) -> dict[str, Any]:
        """The grader's availability (``available``, ``level``, ``required``, ``reason``) for /api/health."""
        return self.availability()

    def sign_in_status(self) -> dict[str, Any]:
        """Where the sign-in limits count (``shared``: one Redis for every process) and whether that store
        answers now; sign-in fails closed (503) while it does not, so /api/health says so."""
        shared = self._limits.shared
        ok = not shared or all(_storage_answers(lim) for lim in (self.pair_limiter, self.client_limiter,
                                                                 self.id_delay))
        reason = ("counted in this process (LAB_RATE_LIMIT_STORAGE=memory://)" if not shared
                  else "counted in the shared Redis of LAB_RATE_LIMIT_STORAGE" if ok
                  else "the Redis of LAB_RATE_LIMIT_STORAGE does not answer: sign-in is refused (503) until it does")
        return {"shared": shared, "available": ok, "reason": reason}

    # -- grading: the fair queue (app/course/queue.py) ------------------------------------
    @staticmethod
    def _grading_key(p: Principal, client: str) -> tuple[str, bool]:
        """Who a grading counts against (one in flight each) and whether it is anonymous."""
        if p.is_student:
            return f"student:{p.student_id}", False
        if p.is_instructor:
            return "instructor", False
        return f"client:{client}", True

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
            await asyncio.to_thread(self.require_grading)  # may probe the sandbox: off the event loop
        key, anonymous = self._grading_key(p, client)
        own_limit = float(ex.meta.time_limit)
        limit = min(own_limit, self.settings.anonymous_time_limit_s) if anonymous else None
        note = None
        if anonymous and limit is not None and limit < own_limit:
            note = (f"anonymous runs get {limit:g} s; signed-in students get the exercise's {own_limit:g} s "
                    "and a place ahead of anonymous runs in the queue")
        shown = _display_names(checks, due)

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
        return {**body, "grading": self._grading_info(job)}

    @staticmethod
    def _grading_info(job: GradingJob) -> dict[str, Any]:
        """How a finished grading went through the queue (the ``grading`` member of its answer)."""
        return {"id": job.id, "position": job.position_at_submit, "estimated_wait_s": job.wait_estimate_at_submit,
                "waited_s": job.waited_s, "ran_s": job.ran_s, "time_limit_s": job.time_limit_s,
                "anonymous": job.anonymous, "note": job.note}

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
                out["result"] = {**job.future.result(), "grading": self._grading_info(job)}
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
            raise _not_found(("path", "grading_id"), f"no grading {grading_id!r} (the outcome of a grading is "
                                                     f"kept for {keep:g} s after it ends)")
        return self._grading_view(job, queue)

    async def run(self, exercise_id: str, source: str, p: Principal, client: str = "unknown",
                  wait: bool = True) -> dict[str, Any]:
        """Run the checks the caller may see on ``source``; nothing is recorded.

        Parameters
        ----------
        client
            The caller's address (as the sign-in limits take it): anonymous callers get one run in flight each.
        wait
            True: the student view of the report (plus ``grading``); False: the grading's state at once.
        """
        ex = self._exercise(exercise_id)
        with self._db()() as s:
            due = self._past_due(self._assignment_of(s, exercise_id))
        names = [c.name for c in ex.checks if c.visibility == "visible" or (c.visibility == "after_due_date" and due)]
        return await self._queue_grading("run", ex, source, names, due, p, client,
                                         lambda report: student_report(report, due), wait)

    async def submit(self, exercise_id: str, source: str, p: Principal, client: str = "unknown",
                     wait: bool = True) -> dict[str, Any]:
        """Grade all checks and record the submission of a signed-in student; the student view is returned
        (``wait``; else the grading's state at once, the submission being recorded when it is graded).

        The submission time is when it was sent, not when a grader became free: waiting in the queue at a
        deadline never makes a submission late.
        """
        if p.role == "anonymous":
            raise CourseError(401, (), "sign in to submit; anonymous runs are not recorded (use .../run)",
                              "unauthorized")
        if not p.is_student:
            raise CourseError(403, (), "only students submit; the instructor can use .../run", "forbidden")
        ex = self._exercise(exercise_id)
        with self._db()() as s:
            a = self._assignment_of(s, exercise_id)
            self._check_limit(s, a, p.student_id, exercise_id)
            due = self._past_due(a)
        submitted_at = self.clock()

        def record(report: Report) -> dict[str, Any]:
            sub_id = uuid.uuid4().hex
            with self._db().begin() as s:
                a = self._assignment_of(s, exercise_id)
                self._check_limit(s, a, p.student_id, exercise_id)  # again: a parallel submission may have landed
                s.add(SubmissionRow(id=sub_id, exercise_id=ex.id, student_id=p.student_id,
                                    submitted_at=submitted_at, graded_at=self.clock(), score=report.score,
                                    max_score=report.max_score, source=source, report=_json_report(report),
                                    origin="web"))
            return self.get_submission(sub_id, p)

        return await self._queue_grading("submission", ex, source, None, due, p, client, record, wait)

    @staticmethod
    def _check_limit(s: Any, a: Optional[AssignmentRow], student_id: Optional[str], exercise_id: str) -> None:
        if a is not None and a.submission_limit is not None:
            used = CourseService._count(s, student_id, exercise_id)
            if used >= a.submission_limit:
                raise CourseError(409, ("path", "exercise_id"),
                                  f"the submission limit of {a.submission_limit} for {exercise_id} in assignment "
                                  f"{a.id!r} has been reached", "conflict")

    def _submission_view(self, s: Any, row: SubmissionRow, full: bool, with_source: bool = True) -> dict[str, Any]:
        a = self._assignment_of(s, row.exercise_id)
        late, penalty, days = late_penalty(row.submitted_at, row.score, row.max_score, a)
        out = {"id": row.id, "exercise_id": row.exercise_id, "student_id": row.student_id,
               "submitted_at": _iso(row.submitted_at), "late": late, "days_late": days, "penalty": penalty,
               "raw_score": row.score, "score": round(max(0.0, row.score - penalty), 6),
               "max_score": row.max_score, "origin": row.origin, "assignment_id": a.id if a is not None else None}
        if with_source:
            report = Report.from_dict(row.report)
            out["source"] = row.source
            out["report"] = (_with_lines(report.to_dict()) if full
                             else student_report(report, self._past_due(a)))
        return out

    def get_submission(self, submission_id: str, p: Principal) -> dict[str, Any]:
        """One submission: its owner sees the student view, the instructor the full report; others 404."""
        if p.role == "anonymous":
            raise CourseError(401, (), "sign in to see submissions", "unauthorized")
        with self._db()() as s:
            row = s.get(SubmissionRow, submission_id)
            if row is None or not (p.is_instructor or row.student_id == p.student_id):
                # The same answer for "not yours" and "does not exist": ids cannot be probed.
                raise _not_found(("path", "submission_id"), f"no submission {submission_id!r}")
            return self._submission_view(s, row, full=p.is_instructor)

    def own_submissions(self, exercise_id: str, p: Principal) -> list[dict[str, Any]]:
        if p.role == "anonymous":
            raise CourseError(401, (), "sign in to see your submissions", "unauthorized")
        self._exercise(exercise_id)
        if not p.is_student:
            return []
        with self._db()() as s:
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.student_id == p.student_id,
                                                         SubmissionRow.exercise_id == exercise_id)
                             .order_by(SubmissionRow.submitted_at.desc())).all()
            return [self._submission_view(s, r, full=False, with_source=False) for r in rows]

    # -- instructor: submissions and exports ------------------------------------------
    def student_submissions(self, student_id: str) -> list[dict[str, Any]]:
        with self._db()() as s:
            if s.get(StudentRow, student_id) is None and not self._count_any(s, student_id):
                raise _not_found(("path", "student_id"), f"no student {student_id!r}")
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.student_id == student_id)
                             .order_by(SubmissionRow.submitted_at.desc())).all()
            return [self._submission_view(s, r, full=True) for r in rows]

    @staticmethod
    def _count_any(s: Any, student_id: str) -> int:
        return s.scalar(select(func.count()).select_from(SubmissionRow)
                        .where(SubmissionRow.student_id == student_id)) or 0

    def export_submission(self, submission_id: str, fmt: str) -> dict[str, Any]:
        with self._db()() as s:
            row = s.get(SubmissionRow, submission_id)
            if row is None:
                raise _not_found(("path", "submission_id"), f"no submission {submission_id!r}")
            report = Report.from_dict(row.report)
        if fmt == "gradescope":
            return to_gradescope(report)
        if fmt == "prairielearn":
            return to_prairielearn(report)
        raise CourseError(422, ("query", "format"), f"format must be gradescope or prairielearn, got {fmt!r}")

    # -- assignments --------------------------------------------------------------------
    def list_assignments(self) -> list[dict[str, Any]]:
        with self._db()() as s:
            return [_assignment_dict(a) for a in self._assignments(s)]

    def _validate_exercises(self, ids: list[str]) -> None:
        known = set(list_exercises())
        bad = [e for e in ids if e not in known]
        if bad:
            raise CourseError(422, ("body", "exercises"),
                              f"unknown exercise(s) {bad}; gradable exercises: {', '.join(sorted(known))}")

    def create_assignment(self, data: dict[str, Any]) -> dict[str, Any]:
        self._validate_exercises(data["exercises"])
        with self._db()() as s:
            if s.get(AssignmentRow, data["id"]) is not None:
                raise CourseError(409, ("body", "id"), f"assignment {data['id']!r} exists; PATCH it", "conflict")
        row = AssignmentRow(id=data["id"], title=data["title"], exercises=list(data["exercises"]),
                            due_at=data["due_at"], late_per_day=data["late_per_day"],
                            late_max_days=data["late_max_days"], submission_limit=data["submission_limit"],
                            counts=data["counts"], created_at=self.clock())
        try:
            with self._db().begin() as s:
                s.add(row)
        except IntegrityError:
            raise CourseError(409, ("body", "id"), f"assignment {data['id']!r} exists; PATCH it", "conflict") from None
        return _assignment_dict(row)

    def update_assignment(self, assignment_id: str, changes: dict[str, Any]) -> dict[str, Any]:
        if "exercises" in changes:
            self._validate_exercises(changes["exercises"])
        with self._db().begin() as s:
            row = s.get(AssignmentRow, assignment_id)
            if row is None:
                raise _not_found(("path", "assignment_id"), f"no assignment {assignment_id!r}")
            for k, v in changes.items():
                setattr(row, k, list(v) if k == "exercises" else v)
            s.flush()
            return _assignment_dict(row)

    def delete_assignment(self, assignment_id: str) -> None:
        with self._db().begin() as s:
            if s.execute(delete(AssignmentRow).where(AssignmentRow.id == assignment_id)).rowcount != 1:
                raise _not_found(("path", "assignment_id"), f"no assignment {assignment_id!r}")

    # -- gradebook ----------------------------------------------------------------------
    def _counted(self, subs: list[Any], a: Optional[AssignmentRow]) -> Optional[tuple[Any, float]]:
        """The submission that counts (best or last under ``a``) and its penalty; None if there is none."""
        if not subs:
            return None
        scored = [(r, late_penalty(r.submitted_at, r.score, r.max_score, a)[1]) for r in subs]
        if a is not None and a.counts == "last":
            return max(scored, key=lambda rp: (rp[0].submitted_at, rp[0].id))
        # Best: the highest score after penalty; the earliest of equals.
        return max(scored, key=lambda rp: (rp[0].score - rp[1], -rp[0].submitted_at))

    def gradebook(self) -> dict[str, Any]:
        """One row per student: per assignment raw_score, late_submission_penalty, score, max_score; per
        exercise the counted score; and the total."""
        self.sync_jobs()
        with self._db()() as s:
            assignments = self._assignments(s)
            students = {r.student_id: r for r in s.scalars(select(StudentRow))}
            subs: dict[tuple[str, str], list[Any]] = {}
            # Only the columns the grades need: sources and reports stay in the database.
            for r in s.execute(select(SubmissionRow.id, SubmissionRow.student_id, SubmissionRow.exercise_id,
                                      SubmissionRow.submitted_at, SubmissionRow.score, SubmissionRow.max_score)):
                subs.setdefault((r.student_id, r.exercise_id), []).append(r)
        max_of = {e: load_exercise(e).max_score for e in list_exercises()}
        exercises: list[str] = []
        for a in assignments:
            exercises += [e for e in a.exercises if e not in exercises]
        exercises += sorted({e for _, e in subs} - set(exercises))
        primary = {}
        for a in assignments:
            for e in a.exercises:
                primary.setdefault(e, a)
        ids = sorted(set(students) | {sid for sid, _ in subs})
        columns = list(GRADEBOOK_FIELDS[:4])
        for a in assignments:
            columns += [f"{a.id}:{f}" for f in GRADEBOOK_FIELDS[4:]]
        columns += exercises + ["total"]
        rows = []
        for sid in ids:
            st = students.get(sid)
            row: dict[str, Any] = {"student_id": sid, "last_name": st.last_name if st else "",
                                   "first_name": st.first_name if st else "", "email": st.email if st else ""}
            for a in assignments:
                raw = pen = mx = 0.0
                for e in a.exercises:
                    got = self._counted(subs.get((sid, e), []), a)
                    if got is None:
                        mx += max_of.get(e, 0.0)
                    else:
                        raw, pen, mx = raw + got[0].score, pen + got[1], mx + got[0].max_score
                row[f"{a.id}:raw_score"] = round(raw, 6)
                row[f"{a.id}:late_submission_penalty"] = round(pen, 6)
                row[f"{a.id}:score"] = round(max(0.0, raw - pen), 6)
                row[f"{a.id}:max_score"] = round(mx, 6)
            total = 0.0
            for e in exercises:
                got = self._counted(subs.get((sid, e), []), primary.get(e))
                val = 0.0 if got is None else round(max(0.0, got[0].score - got[1]), 6)
                row[e] = val
                total += val
            row["total"] = round(total, 6)
            rows.append(row)
        return {"columns": columns, "rows": rows}

    def gradebook_csv(self, assignment_id: Optional[str] = None) -> str:
        """The gradebook as CSV; with ``assignment_id`` exactly the columns of :data:`GRADEBOOK_FIELDS`."""
        book = self.gradebook()
        if assignment_id is not None:
            if f"{assignment_id}:score" not in book["columns"]:
                raise _not_found(("query", "assignment"), f"no assignment {assignment_id!r}")
            return write_gradebook({**{k: r[k] for k in GRADEBOOK_FIELDS[:4]},
                                    **{f: r[f"{assignment_id}:{f}"] for f in GRADEBOOK_FIELDS[4:]}}
                                   for r in book["rows"])
        cols = book["columns"]
        return write_csv(cols, ([r.get(c, "") for c in cols] for r in book["rows"]))

    # -- batches, regrades, similarity (functions of app.course.batch / similarity) -------
    def _need_executor(self) -> Any:
        if self.executor is None:
            raise CourseError(503, (), "the job machinery is not running", "unavailable")
        return self.executor

    def create_batch(self, data: bytes, exercise_id: Optional[str]) -> dict[str, Any]:
        from app.course import batch

        if exercise_id is not None:
            self._exercise(exercise_id, ("query", "exercise"))
        try:
            entries = batch.parse_zip(data, exercise_id)
        except ValueError as exc:
            raise CourseError(422, ("body", "file"), str(exc)) from None
        if not entries:
            raise CourseError(422, ("body", "file"), "the zip holds no submissions")
        # parse_zip has already refused unknown exercises and invalid student ids, naming the files
        return self._start_job("batch", exercise_id, ("body", "file"), lambda executor: batch.submit_batch(
            executor, entries, label=f"batch upload ({len(entries)} files)"), len(entries))

    def _start_job(self, kind: str, exercise_id: Optional[str], loc: tuple[Any, ...],
                   submit: Callable[[Any], str], total: int) -> dict[str, Any]:
        """Queue a batch or regrade job on the grading executor and remember it as a course job."""
        if self.settings.grading_backend == "local":
            self.require_grading()  # Celery workers check their own sandbox (a failing item is not scored)
        try:
            job_id = submit(self._need_executor())
        except ValueError as exc:
            raise CourseError(422, loc, str(exc)) from None
        except RuntimeError as exc:  # e.g. the Celery broker is down
            raise CourseError(503, (), f"the grading workers are not reachable: {exc}", "unavailable") from None
        with self._db().begin() as s:
            s.add(CourseJobRow(job_id=job_id, kind=kind, exercise_id=exercise_id, created_at=self.clock()))
        return {"job_id": job_id, "total": total, "status_url": f"/api/instructor/batches/{job_id}"}

    def regrade(self, exercise_id: str) -> dict[str, Any]:
        from app.course import batch

        self._exercise(exercise_id)
        with self._db()() as s:
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.exercise_id == exercise_id)
                             .order_by(SubmissionRow.submitted_at)).all()
        if not rows:
            raise CourseError(409, ("path", "exercise_id"), f"{exercise_id} has no submissions to regrade",
                              "conflict")
        entries = [batch.BatchEntry(student_id=r.student_id, exercise_id=r.exercise_id, filename=f"{r.id}.py",
                                    source=r.source, submitted_at=r.submitted_at, submission_id=r.id) for r in rows]
        return self._start_job("regrade", exercise_id, ("path", "exercise_id"), lambda executor: batch.regrade(
            executor, entries, label=f"regrade {exercise_id}"), len(entries))

    def _course_job(self, job_id: str) -> CourseJobRow:
        with self._db()() as s:
            row = s.get(CourseJobRow, job_id)
        if row is None:
            raise _not_found(("path", "job_id"), f"no batch or regrade job {job_id!r}")
        return row

    def batch_status(self, job_id: str) -> dict[str, Any]:
        cj = self._course_job(job_id)
        prog = self._need_executor().progress(job_id)
        if prog is None:
            raise _not_found(("path", "job_id"), f"no batch or regrade job {job_id!r}")
        out = {"job_id": job_id, "kind": cj.kind, "exercise_id": cj.exercise_id, "status": prog.status,
               "done": prog.done, "failed": prog.failed, "total": prog.total, "elapsed_s": prog.elapsed_s,
               "remaining_s": prog.remaining_s, "error": prog.error, "stalled": self._stalled_items(job_id)}
        if prog.status in ("done", "cancelled", "failed"):
            out["recorded"] = self._record_job(cj)
            out["results"] = self._job_results(job_id)
        return out

    def _stalled_items(self, job_id: str) -> list[dict[str, Any]]:
        """The job's running items that look stuck, with the worker holding each: under an expired lease (the
        worker is gone; a sweep queues the item again soon) or claimed more than LAB_STALL_S ago."""
        now, stall_s = time.time(), self.settings.stall_s  # the store's times are POSIX time, not self.clock
        out = []
        for it in self.store.stalled_items(job_id, stall_s, now):
            e = it.params if isinstance(it.params, dict) else {}
            running_s = now - it.started_at if it.started_at is not None else None
            expired = it.lease_expires is not None and it.lease_expires < now
            if expired:
                why = f"lease expired {now - it.lease_expires:.0f} s ago: its worker is gone, it is queued again soon"
            else:
                why = f"running for {running_s:.0f} s, longer than LAB_STALL_S ({stall_s:g} s)"
            out.append({"index": it.idx, "student_id": e.get("student_id"), "exercise_id": e.get("exercise_id"),
                        "filename": e.get("filename"), "lease_owner": it.lease_owner,
                        "lease_expires": it.lease_expires, "lease_expired": expired, "started_at": it.started_at,
                        "running_s": running_s, "attempts": it.attempts, "reason": why})
        return out

    def cancel_batch(self, job_id: str) -> dict[str, Any]:
        self._course_job(job_id)
        if not self._need_executor().cancel(job_id):
            raise CourseError(409, ("path", "job_id"), f"job {job_id} has already ended", "conflict")
        return self.batch_status(job_id)

    def retry_batch(self, job_id: str, items: Optional[list[int]] = None) -> dict[str, Any]:
        """Grade a batch's or regrade's failed items again (all, or those of ``items``), not the whole job.

        404 for an unknown job, 409 when none of the items asked for has failed (or the job was cancelled),
        422 for an index the job does not have, 503 when the executor cannot take them."""
        self._course_job(job_id)
        executor = self._need_executor()
        prog = executor.progress(job_id)
        if prog is None:
            raise _not_found(("path", "job_id"), f"no batch or regrade job {job_id!r}")
        if items is not None:
            bad = sorted({i for i in items if i < 0 or i >= prog.total})
            if bad:
                raise CourseError(422, ("body", "items"), f"job {job_id} has items 0..{prog.total - 1}; "
                                  f"no item {', '.join(map(str, bad[:10]))}")
        if self.settings.grading_backend == "local":
            self.require_grading()
        retry = getattr(executor, "retry", None)
        if retry is None:
            raise CourseError(503, (), "this job backend cannot retry items", "unavailable")
        try:
            idxs = retry(job_id, items)
        except ValueError as exc:  # cancelled
            raise CourseError(409, ("path", "job_id"), str(exc), "conflict") from None
        except RuntimeError as exc:  # the Celery broker is down (the items stay pending)
            raise CourseError(503, (), f"the grading workers are not reachable: {exc}", "unavailable") from None
        if idxs is None:
            raise _not_found(("path", "job_id"), f"no batch or regrade job {job_id!r}")
        if not idxs:
            which = "none of the items asked for" if items is not None else "no item"
            raise CourseError(409, ("path", "job_id"), f"{which} of job {job_id} has failed: nothing to retry",
                              "conflict")
        rec = executor.progress(job_id)
        return {"job_id": job_id, "requeued": len(idxs), "items": idxs,
                "status": rec.status if rec is not None else "queued",
                "status_url": f"/api/instructor/batches/{job_id}"}

    def _job_results(self, job_id: str) -> list[dict[str, Any]]:
        from app.course import batch

        out = []
        for entry, report, status, message in batch.batch_results(self.store, job_id):
            e = _entry_dict(entry)
            out.append({"student_id": e.get("student_id"), "exercise_id": e.get("exercise_id"),
                        "filename": e.get("filename"), "status": status, "message": message,
                        "score": report.get("score") if report else None,
                        "max_score": report.get("max_score") if report else None})
        return out

    def _record_job(self, cj: CourseJobRow) -> int:
        """Record a finished job's graded items: new submissions (batch) or updated ones (regrade).

        Idempotent: a batch item becomes at most one submission (unique
        ``(batch_job_id, batch_idx)``), a regrade rewrites the same rows.
        """
        from app.course import batch

        results = batch.batch_results(self.store, cj.job_id)
        n = 0
        now = self.clock()
        for idx, (entry, report, status, message) in enumerate(results):
            if not report:
                continue
            e = _entry_dict(entry)
            if cj.kind == "regrade":
                sub_id = str(e.get("submission_id") or "")
                with self._db().begin() as s:
                    s.execute(update(SubmissionRow).where(SubmissionRow.id == sub_id).values(
                        report=report, score=float(report["score"]), max_score=float(report["max_score"]),
                        graded_at=now, regraded=True))
                n += 1
                continue
            try:
                with self._db().begin() as s:
                    exists = s.scalar(select(func.count()).select_from(SubmissionRow).where(
                        SubmissionRow.batch_job_id == cj.job_id, SubmissionRow.batch_idx == idx))
                    if exists:
                        continue
                    s.add(SubmissionRow(id=uuid.uuid4().hex, exercise_id=e["exercise_id"],
                                        student_id=e["student_id"],
                                        submitted_at=float(e.get("submitted_at") or cj.created_at), graded_at=now,
                                        score=float(report["score"]), max_score=float(report["max_score"]),
                                        source=e.get("source", ""), report=report, origin="batch",
                                        batch_job_id=cj.job_id, batch_idx=idx))
                n += 1
            except IntegrityError:  # recorded meanwhile by a parallel request
                continue
        with self._db().begin() as s:
            row = s.get(CourseJobRow, cj.job_id)
            if row is not None:
                row.recorded = max(row.recorded or 0, n)
        return n

    def sync_jobs(self) -> None:
        """Record every finished course job (called before the gradebook is computed)."""
        if self.executor is None or self._session is None:
            return
        with self._db()() as s:
            jobs = list(s.scalars(select(CourseJobRow)))
        for cj in jobs:
            prog = self.executor.progress(cj.job_id)
            if prog is not None and prog.status in ("done", "cancelled", "failed"):
                try:
                    self._record_job(cj)
                except ImportError:
                    return

    def similarity(self, exercise_id: str, threshold: float) -> dict[str, Any]:
        """Near-identical pairs among the students' latest submissions of an exercise."""
        from app.course import similarity

        self._exercise(exercise_id, ("query", "exercise"))
        self.sync_jobs()
        with self._db()() as s:
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.exercise_id == exercise_id)
                             .order_by(SubmissionRow.submitted_at)).all()
        latest = {r.student_id: r for r in rows}  # the last one per student wins
        sources = {r.id: r.source for r in latest.values()}
        who = {r.id: r.student_id for r in latest.values()}
        starter = self._exercise(exercise_id, ("query", "exercise")).starter()
        pairs = similarity.similarity_pairs(sources, threshold=threshold, starter=starter)
        return {"exercise_id": exercise_id, "threshold": threshold, "compared": len(sources),
                "pairs": [{"a": {"submission_id": a, "student_id": who[a]},
                           "b": {"submission_id": b, "student_id": who[b]}, "similarity": round(float(sim), 4)}
                          for a, b, sim in pairs]}


# -- helpers -----------------------------------------------------------------------------
_SAFE_ID = re.compile(r"^[A-Za-z0-9_]{1,64}$")
_DUMMY_HASH = hash_code(new_access_code())


def _raise_unknown(exercise_id: str) -> Exercise:
    raise ExerciseNotFound(exercise_id)


def _num_key(number: str) -> tuple:
    parts = re.findall(r"\d+", number or "")
    return tuple(int(x) for x in parts) if parts else (10_000,)


def _diagram(folder: Any) -> Optional[str]:
    if folder is None:
        return None
    path = Path(folder) / "diagram.svg"
    return path.read_text() if path.is_file() else None


def _json_report(report: Report) -> dict[str, Any]:
    from app.store.store import _clean

    return _clean(report.to_dict())


def _entry_dict(entry: Any) -> dict[str, Any]:
    if isinstance(entry, dict):
        return entry
    return {k: getattr(entry, k, None) for k in ("student_id", "exercise_id", "filename", "source", "submitted_at")}


def _student_dict(r: StudentRow) -> dict[str, Any]:
    return {"student_id": r.student_id, "name": r.name, "last_name": r.last_name, "first_name": r.first_name,
            "email": r.email}


def _assignment_dict(a: AssignmentRow) -> dict[str, Any]:
    return {"id": a.id, "title": a.title, "exercises": list(a.exercises or []), "due_at": _iso(a.due_at),
            "late_policy": {"per_day": a.late_per_day, "max_days": a.late_max_days},
            "submission_limit": a.submission_limit, "counts": a.counts}
