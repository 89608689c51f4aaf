"""Score passback (LTI Assignment and Grade Services): graded submissions of launched students go to the LMS.

**Enqueue.** :func:`submission_recorded` is called when a submission is recorded. For every resource link
the student launched that opens the submission's exercise (or an assignment holding it), has a line item and
was granted the score scope, it queues a row in ``lti_passback``; older rows of the same student and link
still waiting are marked ``superseded`` (the new row posts the newer score). A student who never launched
from an LMS costs one indexed query and nothing is queued.

**Send.** :class:`PassbackWorker` (a thread started with the app) takes the due rows, computes the score the
gradebook counts (best or last per the assignment, late penalty subtracted: for an exercise link the
exercise's column, for an assignment link the assignment's score), gets an access token from the platform's
``auth_token_url`` (client-credentials grant, a JWT client assertion signed with the tool's key, scope
``.../lti-ags/scope/score``; cached until it expires) and posts
``application/vnd.ims.lis.v1.score+json`` to ``<line item>/scores``.

**Retry.** A network error, a time-out, HTTP 408, 429 or 5xx is tried again after 1 s, 2 s, 4 s, ... (at
most 10 minutes apart), up to ``max_attempts`` tries, then the row is ``failed``; a 401 drops the cached
token first. Other 4xx answers fail at once (the platform refused this score). ``last_error`` keeps the
latest reason; ``GET /api/instructor/lti/passback`` shows every row.

Several server processes may run a worker on one database: a row is claimed by a conditional update of its
``next_try_at`` (a lease), so only one of them posts it.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
import weakref
from datetime import datetime, timezone
from typing import Any, Callable, Optional
from urllib.parse import urlsplit, urlunsplit

import httpx
import jwt
from sqlalchemy import select, update

from app.course.assignments import assignment_of
from app.course.context import CourseContext, iso_utc, not_found
from app.course.gradebook import counted_submission
from app.grading import ExerciseNotFound, load_exercise
from app.lti.claims import CLIENT_ASSERTION_TYPE, SCOPE_SCORE, SCORE_MEDIA_TYPE
from app.lti.keys import ALGORITHM, ToolKeys
from app.store.course_models import AssignmentRow, SubmissionRow
from app.store.lti_models import LtiContextRow, LtiLaunchRow, LtiPassbackRow, LtiPlatformRow

__all__ = ["submission_recorded", "counted_score", "scores_url", "score_body", "TokenClient", "PassbackWorker",
           "PassbackError", "passback_rows", "retry_row", "wake"]

log = logging.getLogger("app.lti")

#: This process's running workers (one per app; the tests make several).
_workers: "weakref.WeakSet[PassbackWorker]" = weakref.WeakSet()


def wake() -> None:
    """Tell this process's passback workers that a row was queued (they also look every few seconds)."""
    for worker in list(_workers):
        worker.wake()


class PassbackError(Exception):
    """A score that could not be posted; ``retry`` False when the platform refused it for good."""

    def __init__(self, message: str, retry: bool = True, drop_token: bool = False):
        self.retry, self.drop_token = retry, drop_token
        super().__init__(message)


# -- enqueue ------------------------------------------------------------------------------------------

def _opens(ctx_row: LtiContextRow, exercise_id: str, assignments: dict[str, list[str]]) -> bool:
    if ctx_row.target_kind == "exercise":
        return ctx_row.target_id == exercise_id
    if ctx_row.target_kind == "assignment":
        return exercise_id in assignments.get(ctx_row.target_id or "", [])
    return False


def submission_recorded(ctx: CourseContext, *, submission_id: Optional[str], student_id: str, exercise_id: str,
                        score: float, max_score: float, timestamp: float) -> int:
    """Queue the score passback of a recorded submission; returns how many rows were queued (0: the student
    has no LMS resource link for this exercise that takes scores).

    Call it after the submission's transaction committed (the score sent is the gradebook's counted score,
    read from the stored submissions when the row is sent). It never raises for a student without LTI
    launches and does no network I/O: the worker posts in the background.

    Parameters
    ----------
    ctx
        The course's shared state (``CourseService.context``).
    submission_id
        The recorded submission (shown in the passback list; may be None, e.g. for a regrade of several).
    student_id
        Whose submission it is.
    exercise_id
        Its exercise.
    score, max_score
        Its raw score and maximum: posted only if the counted score cannot be computed when the row is sent.
    timestamp
        POSIX time the score was produced (the grading time); the score's ``timestamp`` (platforms ignore a
        score older than one they have).
    """
    now = ctx.clock()
    with ctx.db().begin() as s:
        rows = s.execute(select(LtiContextRow, LtiLaunchRow.sub).join(
            LtiLaunchRow, LtiLaunchRow.context_pk == LtiContextRow.id).where(LtiLaunchRow.student_id == student_id)).all()
        if not rows:
            return 0
        assignments = {a.id: list(a.exercises or []) for a in s.scalars(select(AssignmentRow))}
        n = 0
        for link, sub in rows:
            if not (link.lineitem_url and SCOPE_SCORE in (link.scopes or []) and _opens(link, exercise_id, assignments)):
                continue
            s.execute(update(LtiPassbackRow).where(LtiPassbackRow.context_pk == link.id,
                                                   LtiPassbackRow.student_id == student_id,
                                                   LtiPassbackRow.status == "pending")
                      .values(status="superseded", updated_at=now))
            s.add(LtiPassbackRow(id=uuid.uuid4().hex, context_pk=link.id, submission_id=submission_id,
                                 student_id=student_id, exercise_id=exercise_id, sub=sub,
                                 lineitem_url=link.lineitem_url, score_given=float(score),
                                 score_maximum=float(max_score), submitted_at=float(timestamp), status="pending",
                                 attempts=0, next_try_at=now, created_at=now, updated_at=now))
            n += 1
    if n:
        wake()
    return n


# -- the counted score ------------------------------------------------------------------------------------

def _subs(s: Any, student_id: str, exercise_id: str) -> list[Any]:
    return list(s.execute(select(SubmissionRow.id, SubmissionRow.submitted_at, SubmissionRow.score,
                                 SubmissionRow.max_score).where(SubmissionRow.student_id == student_id,
                                                                SubmissionRow.exercise_id == exercise_id)))


def _max_of(exercise_id: str) -> float:
    try:
        return load_exercise(exercise_id).max_score
    except (ExerciseNotFound, ValueError):
        return 0.0


def counted_score(s: Any, student_id: str, kind: Optional[str], target_id: Optional[str]
                  ) -> Optional[tuple[float, float]]:
    """``(score given, score maximum)`` as the gradebook counts them, or None when nothing counts yet.

    ``kind`` ``"exercise"``: the exercise's gradebook column (its first assignment's best-or-last rule and
    late penalty); ``"assignment"``: the assignment's score (its exercises' counted scores after penalty,
    never below 0) and its maximum.
    """
    if kind == "exercise" and target_id:
        got = counted_submission(_subs(s, student_id, target_id), assignment_of(s, target_id))
        if got is None:
            return None
        return round(max(0.0, got[0].score - got[1]), 6), float(got[0].max_score)
    if kind == "assignment" and target_id:
        a = s.get(AssignmentRow, target_id)
        if a is None:
            return None
        raw = pen = mx = 0.0
        found = False
        for e in a.exercises or []:
            got = counted_submission(_subs(s, student_id, e), a)
            if got is None:
                mx += _max_of(e)
            else:
                found = True
                raw, pen, mx = raw + got[0].score, pen + got[1], mx + got[0].max_score
        return (round(max(0.0, raw - pen), 6), round(mx, 6)) if found else None
    return None


# -- the platform's endpoints ---------------------------------------------------------------------------------

def scores_url(lineitem_url: str) -> str:
    """``<line item>/scores``, the line item's query (some platforms put ids there) kept after the path."""
    p = urlsplit(lineitem_url)
    return urlunsplit((p.scheme, p.netloc, p.path.rstrip("/") + "/scores", p.query, ""))


def score_body(user_id: str, given: float, maximum: float, timestamp: float) -> dict[str, Any]:
    """The score document of AGS 2.0 (``application/vnd.ims.lis.v1.score+json``)."""
    ts = datetime.fromtimestamp(timestamp, timezone.utc).isoformat(timespec="milliseconds")
    return {"userId": user_id, "scoreGiven": given, "scoreMaximum": maximum, "activityProgress": "Completed",
            "gradingProgress": "FullyGraded", "timestamp": ts}


def _short(resp: httpx.Response) -> str:
    text = resp.text.strip().replace("\n", " ")
    return f"HTTP {resp.status_code}" + (f": {text[:300]}" if text else "")


class TokenClient:
    """Access tokens of the platforms' OAuth 2 token endpoints (client-credentials grant, JWT assertion).

    Parameters
    ----------
    keys
        The tool's key pair (signs the assertions).
    clock
        POSIX time source.
    """

    #: A token is renewed this long before it expires [s].
    margin_s = 30.0
    #: Lifetime of a client assertion [s].
    assertion_lifetime_s = 300

    def __init__(self, keys: ToolKeys, clock: Callable[[], float] = time.time):
        self.keys, self.clock = keys, clock
        self._lock = threading.Lock()
        self._cache: dict[tuple[str, str, str], tuple[str, float]] = {}  # (token url, client, scope) -> token, until

    def assertion(self, platform: LtiPlatformRow) -> str:
        """The signed client assertion for ``platform``'s token endpoint."""
        kid, private = self.keys.signing_key()
        now = int(self.clock())
        return jwt.encode({"iss": platform.client_id, "sub": platform.client_id, "aud": platform.auth_token_url,
                           "iat": now, "exp": now + self.assertion_lifetime_s, "jti": uuid.uuid4().hex},
                          private, algorithm=ALGORITHM, headers={"kid": kid})

    def token(self, client: httpx.Client, platform: LtiPlatformRow, scope: str = SCOPE_SCORE) -> str:
        """A valid access token for ``scope`` (from the cache, else a new one).

        Raises
        ------
        PassbackError
            The token endpoint could not be reached or refused.
        """
        key = (platform.auth_token_url, platform.client_id, scope)
        with self._lock:
            hit = self._cache.get(key)
        if hit is not None and hit[1] > self.clock():
            return hit[0]
        form = {"grant_type": "client_credentials", "client_assertion_type": CLIENT_ASSERTION_TYPE,
                "client_assertion": self.assertion(platform), "scope": scope}
        try:
            resp = client.post(platform.auth_token_url, data=form, headers={"Accept": "application/json"})
        except httpx.HTTPError as exc:
            raise PassbackError(f"token endpoint {platform.auth_token_url}: {exc.__class__.__name__}: {exc}") from None
        if resp.status_code != 200:
            retry = resp.status_code in (408, 429) or resp.status_code >= 500 or resp.status_code in (400, 401)
            raise PassbackError(f"token endpoint {platform.auth_token_url}: {_short(resp)}", retry=retry)
        try:
            doc = resp.json()
            access, expires_in = str(doc["access_token"]), float(doc.get("expires_in", 3600))
        except (ValueError, KeyError, TypeError):
            raise PassbackError(f"token endpoint {platform.auth_token_url}: no access_token in its answer") from None
        with self._lock:
            self._cache[key] = (access, self.clock() + max(0.0, expires_in - self.margin_s))
        return access

    def drop(self, platform: LtiPlatformRow, scope: str = SCOPE_SCORE) -> None:
        """Forget the cached token (the platform refused it)."""
        with self._lock:
            self._cache.pop((platform.auth_token_url, platform.client_id, scope), None)


# -- the worker ----------------------------------------------------------------------------------------------

class PassbackWorker:
    """Posts the queued scores in a background thread, with exponential backoff.

    Parameters
    ----------
    ctx
        The course's shared state (database, clock).
    tokens
        The token client.
    base_delay_s, max_delay_s
        The first retry delay and the largest one [s]: ``min(base * 2 ** (attempts - 1), max)``.
    max_attempts
        Tries before a row is ``failed``.
    poll_s
        How often the worker looks for due rows when nothing wakes it [s].
    timeout_s
        Time limit of one HTTP request to the platform [s].
    """

    #: How long a claimed row is kept from other workers while it is being sent [s].
    lease_s = 120.0

    def __init__(self, ctx: CourseContext, tokens: TokenClient, base_delay_s: float = 1.0, max_delay_s: float = 600.0,
                 max_attempts: int = 15, poll_s: float = 5.0, timeout_s: float = 15.0):
        self.ctx, self.tokens = ctx, tokens
        self.base_delay_s, self.max_delay_s, self.max_attempts = base_delay_s, max_delay_s, max_attempts
        self.poll_s, self.timeout_s = poll_s, timeout_s
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def delay(self, attempts: int) -> float:
        """The wait after the ``attempts``-th failed try [s]."""
        return min(self.base_delay_s * 2 ** max(0, attempts - 1), self.max_delay_s)

    def wake(self) -> None:
        """Look for due rows now."""
        self._wake.set()

    def start(self) -> None:
        """Start the thread (once)."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="lti-passback", daemon=True)
            self._thread.start()
            _workers.add(self)

    def stop(self) -> None:
        """Stop the thread; a row being posted finishes first (at most one request's time-out)."""
        _workers.discard(self)
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(self.timeout_s + 5)
            self._thread = None

    def _run(self) -> None:
        with httpx.Client(timeout=self.timeout_s) as client:
            while not self._stop.is_set():
                self._wake.clear()
                try:
                    busy = self.run_due(client)
                except Exception:  # noqa: BLE001 - the thread must outlive a database hiccup
                    log.exception("lti passback: the worker's round failed; trying again")
                    busy = 0
                if not busy:
                    self._wake.wait(self._wait_s())

    def _wait_s(self) -> float:
        """Until the next due row, at most ``poll_s``."""
        try:
            with self.ctx.db()() as s:
                nxt = s.scalar(select(LtiPassbackRow.next_try_at).where(LtiPassbackRow.status == "pending")
                               .order_by(LtiPassbackRow.next_try_at).limit(1))
        except Exception:  # noqa: BLE001 - the server is starting or stopping
            return self.poll_s
        if nxt is None:
            return self.poll_s
        return min(self.poll_s, max(0.01, nxt - self.ctx.clock()))

    def run_due(self, client: httpx.Client, limit: int = 20) -> int:
        """Post the rows due now (at most ``limit``); returns how many were tried."""
        now = self.ctx.clock()
        with self.ctx.db()() as s:
            due = s.execute(select(LtiPassbackRow.id, LtiPassbackRow.next_try_at)
                            .where(LtiPassbackRow.status == "pending", LtiPassbackRow.next_try_at <= now)
                            .order_by(LtiPassbackRow.next_try_at).limit(limit)).all()
        tried = 0
        for row_id, next_try in due:
            if self._stop.is_set():
                break
            with self.ctx.db().begin() as s:
                claimed = s.execute(update(LtiPassbackRow).where(
                    LtiPassbackRow.id == row_id, LtiPassbackRow.status == "pending",
                    LtiPassbackRow.next_try_at == next_try).values(next_try_at=now + self.lease_s)).rowcount
            if claimed == 1:
                self._send(client, row_id)
                tried += 1
        return tried

    def _send(self, client: httpx.Client, row_id: str) -> None:
        with self.ctx.db()() as s:
            row = s.get(LtiPassbackRow, row_id)
            link = s.get(LtiContextRow, row.context_pk) if row is not None else None
            platform = s.get(LtiPlatformRow, link.platform_id) if link is not None else None
            if row is None or link is None or platform is None:
                return  # the registration was removed meanwhile (its rows with it)
            counted = counted_score(s, row.student_id, link.target_kind, link.target_id)
        given, maximum = counted if counted is not None else (row.score_given or 0.0, row.score_maximum or 0.0)
        error: Optional[PassbackError] = None
        try:
            self._post(client, platform, row, given, maximum)
        except PassbackError as exc:
            error = exc
            if exc.drop_token:
                self.tokens.drop(platform)
        now = self.ctx.clock()
        with self.ctx.db().begin() as s:
            r = s.get(LtiPassbackRow, row_id)
            if r is None:
                return
            r.attempts = (r.attempts or 0) + 1
            r.score_given, r.score_maximum, r.updated_at = given, maximum, now
            if error is None:
                r.status, r.sent_at, r.last_error = "sent", now, None
                log.info("lti passback: %s %s -> %s (%g/%g)", r.student_id, r.exercise_id, platform.issuer, given,
                         maximum)
            elif not error.retry or r.attempts >= self.max_attempts:
                r.status, r.last_error = "failed", str(error)
                log.warning("lti passback: gave up on %s after %d tries: %s", r.id, r.attempts, error)
            else:
                if r.status != "superseded":
                    r.status = "pending"
                r.last_error, r.next_try_at = str(error), now + self.delay(r.attempts)

    def _post(self, client: httpx.Client, platform: LtiPlatformRow, row: LtiPassbackRow, given: float,
              maximum: float) -> None:
        token = self.tokens.token(client, platform)
        url = scores_url(row.lineitem_url)
        try:
            resp = client.post(url, json=score_body(row.sub, given, maximum, row.submitted_at),
                               headers={"Authorization": f"Bearer {token}", "Content-Type": SCORE_MEDIA_TYPE})
        except httpx.HTTPError as exc:
            raise PassbackError(f"scores endpoint {url}: {exc.__class__.__name__}: {exc}") from None
        if 200 <= resp.status_code < 300:
            return
        code = resp.status_code
        retry = code in (401, 408, 429) or code >= 500
        raise PassbackError(f"scores endpoint {url}: {_short(resp)}", retry=retry, drop_token=code == 401)


# -- what the instructor sees ----------------------------------------------------------------------------------

def _row_dict(r: LtiPassbackRow, issuer: Optional[str]) -> dict[str, Any]:
    return {"id": r.id, "status": r.status, "attempts": r.attempts, "student_id": r.student_id,
            "exercise_id": r.exercise_id, "submission_id": r.submission_id, "platform": issuer,
            "lineitem_url": r.lineitem_url, "score_given": r.score_given, "score_maximum": r.score_maximum,
            "timestamp": iso_utc(r.submitted_at), "created_at": iso_utc(r.created_at),
            "next_try_at": iso_utc(r.next_try_at) if r.status == "pending" else None,
            "sent_at": iso_utc(r.sent_at) if r.sent_at is not None else None, "last_error": r.last_error}


def passback_rows(ctx: CourseContext, status: Optional[str] = None, limit: int = 200,
                  row_id: Optional[str] = None) -> list[dict[str, Any]]:
    """The passback rows, newest first (``status`` filters; ``row_id``: that one only), as
    ``GET /api/instructor/lti/passback`` shows them."""
    q = (select(LtiPassbackRow, LtiPlatformRow.issuer)
         .join(LtiContextRow, LtiContextRow.id == LtiPassbackRow.context_pk)
         .join(LtiPlatformRow, LtiPlatformRow.id == LtiContextRow.platform_id))
    if status is not None:
        q = q.where(LtiPassbackRow.status == status)
    if row_id is not None:
        q = q.where(LtiPassbackRow.id == row_id)
    q = q.order_by(LtiPassbackRow.created_at.desc(), LtiPassbackRow.id).limit(limit)
    with ctx.db()() as s:
        return [_row_dict(r, issuer) for r, issuer in s.execute(q).all()]


def retry_row(ctx: CourseContext, row_id: str) -> dict[str, Any]:
    """Try a ``failed`` row again now, its tries counted from zero (a row in another state is left as it is);
    the row as :func:`passback_rows` shows it (404 for an unknown id)."""
    now = ctx.clock()
    with ctx.db().begin() as s:
        r = s.get(LtiPassbackRow, row_id)
        if r is None:
            raise not_found(("path", "passback_id"), f"no passback row {row_id!r}")
        if r.status == "failed":
            r.status, r.attempts, r.next_try_at, r.updated_at = "pending", 0, now, now
    wake()
    return passback_rows(ctx, row_id=row_id)[0]
