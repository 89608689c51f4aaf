"""Sign-in: who is calling (bearer token or session cookie), sessions, API tokens, the sign-in limits.

The instructor signs in with the credential settled at start (LAB_INSTRUCTOR_TOKEN, else a generated
file in the data dir: :func:`app.course.auth.instructor_token`), a student with their access code.
Sessions and API tokens are stored hashed; what each role may do is checked by the API's dependencies
(``app/api/deps.py``), not here.
"""

from __future__ import annotations

import hmac
import logging
import math
from pathlib import Path
from typing import Any, Optional

from sqlalchemy import delete

from app.course.auth import (LimitStorage, RateLimitUnavailable, hash_code, instructor_token, new_access_code,
                             new_token, token_digest, verify_code)
from app.course.context import ANONYMOUS, CourseContext, CourseError, Principal, iso_utc
from app.store.course_models import ApiTokenRow, SessionRow, StudentRow

__all__ = ["open_session", "SignInService", "first_start_message"]

log = logging.getLogger("app.course")

# Unknown student ids are verified against this, so the time a refusal takes does not reveal the roster.
_DUMMY_HASH = hash_code(new_access_code())


def first_start_message(token_file: Optional[Path], new: bool) -> str:
    """What the server prints about the instructor's credential: a few short lines, never the token itself
    (a log is read by more people than the instructor)."""
    if token_file is None:
        return "instructor: the credential is LAB_INSTRUCTOR_TOKEN; sign in at /instructor"
    lines = [f"instructor: {'a new credential was generated' if new else 'credential'} in {token_file}",
             f"  show it:  cat {token_file}",
             "  sign in at /instructor with it (scripts: 'Authorization: Bearer <token>')"]
    return "\n".join(lines)


def _storage_answers(limiter: Any) -> bool:
    """Whether a shared limiter's storage answers a ping (limits' ``Storage.check``); False on any error."""
    try:
        return bool(limiter.storage.check())
    except Exception:  # noqa: BLE001 - a health probe reports, it never raises
        return False


def _student_name(s: Any, student_id: Optional[str]) -> Optional[str]:
    if student_id is None:
        return None
    row = s.get(StudentRow, student_id)
    return row.name if row is not None else None


def open_session(s: Any, ctx: CourseContext, role: str, student_id: Optional[str], name: Optional[str]
                 ) -> tuple[Principal, str]:
    """Open a browser session in the transaction ``s``: ``(principal, cookie value)``, for a sign-in with a code
    or token and for an LTI launch alike (expired sessions are dropped on the way)."""
    cookie, csrf = new_token(), new_token()
    now = ctx.clock()
    s.execute(delete(SessionRow).where(SessionRow.expires_at <= now))
    s.add(SessionRow(id=token_digest(cookie), role=role, student_id=student_id, csrf_token=csrf, created_at=now,
                     expires_at=now + ctx.settings.session_lifetime_s))
    return Principal(role, student_id, name, csrf, token_digest(cookie), "cookie"), cookie



class SignInService:
    """Identities: resolve the caller, sign in and out, API tokens.

    Sign-in limits an attacker cannot turn against a user: failures count per (id, address) pair and
    per address; per id alone (an attacker spread over addresses) they only add a short, growing delay.
    LAB_RATE_LIMIT_STORAGE: in this process (memory://) or shared by every process using one Redis.

    Parameters
    ----------
    ctx
        The shared course state; the limits are made from its settings now.
    """

    def __init__(self, ctx: CourseContext):
        self.ctx = ctx
        st = ctx.settings
        limits = self._limits = LimitStorage(st.rate_limit_storage, st.rate_limit_key_prefix)
        self.pair_limiter = limits.rate_limiter("pair", st.login_max_failures, st.login_window_s)
        self.client_limiter = limits.rate_limiter("client", st.login_max_failures_per_client, st.login_window_s)
        self.id_delay = limits.failure_delay("id", st.login_max_failures, st.login_window_s)
        self._instructor_token: Optional[str] = None
        #: The file holding the generated instructor credential (None: it is LAB_INSTRUCTOR_TOKEN).
        self.instructor_token_file: Optional[Path] = None

    def start(self) -> str:
        """Settle the instructor credential; the lines to print about it (:func:`first_start_message`)."""
        token, path, new = instructor_token(self.ctx.settings.instructor_token, self.ctx.data_dir())
        self._instructor_token, self.instructor_token_file = token, path
        return first_start_message(path, new)

    def _is_instructor_token(self, token: str) -> bool:
        return bool(self._instructor_token) and hmac.compare_digest(token.encode(), self._instructor_token.encode())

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
            now = self.ctx.clock()
            with self.ctx.db()() as s:
                row = s.get(SessionRow, token_digest(cookie))
                if row is not None and row.expires_at > now:
                    return Principal(row.role, row.student_id, _student_name(s, row.student_id), row.csrf_token,
                                     row.id, "cookie")
        return ANONYMOUS

    def _bearer(self, token: str) -> Principal:
        if self._is_instructor_token(token):
            return Principal("instructor", via="bearer")
        with self.ctx.db()() as s:
            row = s.get(ApiTokenRow, token_digest(token))
            if row is None or row.expires_at <= self.ctx.clock():
                raise CourseError(401, ("header", "Authorization"), "the bearer token is not valid or has expired",
                                  "unauthorized")
            return Principal(row.role, row.student_id, _student_name(s, row.student_id), via="bearer")

    @staticmethod
    def _limited(keys: list[tuple[Any, str]]) -> None:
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
            ok = self._is_instructor_token(token)
            role, sid = "instructor", None
        else:
            with self.ctx.db()() as s:
                row = s.get(StudentRow, student_id) if student_id else None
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
        with self.ctx.db().begin() as s:
            return open_session(s, self.ctx, role, sid, _student_name(s, sid))

    def logout(self, p: Principal) -> None:
        """End the caller's session (a bearer caller has none: nothing happens)."""
        if p.session_id:
            with self.ctx.db().begin() as s:
                s.execute(delete(SessionRow).where(SessionRow.id == p.session_id))

    def create_api_token(self, p: Principal) -> dict[str, Any]:
        """A new API token for a signed-in caller (the route's dependency refuses anonymous ones)."""
        token, now = new_token(), self.ctx.clock()
        expires = now + self.ctx.settings.api_token_lifetime_s
        with self.ctx.db().begin() as s:
            s.add(ApiTokenRow(id=token_digest(token), role=p.role, student_id=p.student_id, created_at=now,
                              expires_at=expires))
        return {"token": token, "expires_at": iso_utc(expires)}

    def status(self) -> dict[str, Any]:
        """Where the sign-in limits count (``shared``: one Redis for every process) and whether that store
        answers now; sign-in fails closed (503) while it does not, so /api/health says so."""
        shared = self._limits.shared
        ok = not shared or all(_storage_answers(lim) for lim in (self.pair_limiter, self.client_limiter,
                                                                 self.id_delay))
        reason = ("counted in this process (LAB_RATE_LIMIT_STORAGE=memory://)" if not shared
                  else "counted in the shared Redis of LAB_RATE_LIMIT_STORAGE" if ok
                  else "the Redis of LAB_RATE_LIMIT_STORAGE does not answer: sign-in is refused (503) until it does")
        return {"shared": shared, "available": ok, "reason": reason}
