"""Identity: the instructor credential, hashed access codes, tokens, the sign-in rate limit, roster CSV.

* The instructor credential comes from ``LAB_INSTRUCTOR_TOKEN``; when unset,
  :func:`instructor_token` generates one at first start and keeps it in
  ``<data dir>/instructor_token`` (mode 0600). There is no built-in default.
* Access codes are random (``secrets``) and stored as scrypt hashes
  (:func:`hashlib.scrypt`, memory-hard, per-code salt); comparisons are
  constant-time.
* Session cookies and API tokens are random 256-bit values; the database
  keeps only their SHA-256 digest, so a leaked database opens no session.
* :class:`RateLimiter` counts failed sign-ins per key (student id, client
  address) in a sliding window; :class:`FailureDelay` turns the failures of a
  student id into a short, growing wait; both count in this process's memory.
  :class:`LimitStorage` (``LAB_RATE_LIMIT_STORAGE``) picks the implementation:
  ``memory://`` gives those two (each server process counts on its own);
  ``redis://...`` gives :class:`SharedRateLimiter` and
  :class:`SharedFailureDelay`, the same rules with the counts in Redis (the
  :pypi:`limits` library's ``RedisStorage`` and moving-window strategy), so
  every process and host using that Redis shares them. When that Redis cannot
  be reached they raise :class:`RateLimitUnavailable`: sign-in fails closed
  (503), it never goes on unlimited.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import hmac
import io
import logging
import math
import os
import re
import secrets
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator
from urllib.parse import urlsplit

__all__ = ["FailureDelay", "hash_code", "verify_code", "new_access_code", "new_token", "token_digest", "instructor_token",
           "RateLimiter", "SharedRateLimiter", "SharedFailureDelay", "LimitStorage", "RateLimitUnavailable",
           "RosterEntry", "RosterError", "parse_roster", "STUDENT_ID"]

log = logging.getLogger("app.course")

#: Allowed student ids (they appear in URLs and file names of batch uploads).
STUDENT_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._@-]{0,63}$")

# scrypt cost: n = 2**14, r = 8 (16 MiB, tens of ms): the codes are random, so this mainly slows down
# an attacker holding a copy of the database.
_N, _R, _P = 2 ** 14, 8, 1
# Unambiguous alphabet (no 0/O, 1/l/I) for codes typed by hand.
_ALPHABET = "abcdefghijkmnpqrstuvwxyz23456789"


def new_access_code(length: int = 12) -> str:
    """A random access code (12 characters of a 32-letter alphabet: 60 bits)."""
    return "".join(secrets.choice(_ALPHABET) for _ in range(length))


def hash_code(code: str) -> str:
    """``scrypt$n$r$p$salt$hash`` of an access code (random salt)."""
    salt = secrets.token_bytes(16)
    digest = hashlib.scrypt(code.encode(), salt=salt, n=_N, r=_R, p=_P, dklen=32)
    return f"scrypt${_N}${_R}${_P}${salt.hex()}${digest.hex()}"


def verify_code(code: str, stored: str) -> bool:
    """Whether ``code`` matches a :func:`hash_code` string (constant-time comparison)."""
    try:
        scheme, n, r, p, salt, digest = stored.split("$")
        if scheme != "scrypt":
            return False
        got = hashlib.scrypt(code.encode(), salt=bytes.fromhex(salt), n=int(n), r=int(r), p=int(p),
                             dklen=len(digest) // 2)
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got.hex(), digest)


def new_token() -> str:
    """A random URL-safe token (256 bits)."""
    return secrets.token_urlsafe(32)


def token_digest(token: str) -> str:
    """SHA-256 hex digest of a token: what the database keeps (the tokens are random, so no salt is needed)."""
    return hashlib.sha256(token.encode()).hexdigest()


def instructor_token(configured: str | None, data_dir: Path) -> tuple[str, Path | None, bool]:
    """The instructor credential: ``(token, file or None, newly_generated)``.

    ``configured`` (``LAB_INSTRUCTOR_TOKEN``) wins; otherwise the token kept
    in ``data_dir/instructor_token`` is used, generated there (mode 0600) on
    the first start.
    """
    if configured:
        return configured, None, False
    path = data_dir / "instructor_token"
    if path.is_file():
        token = path.read_text().strip()
        if len(token) >= 16:
            return token, path, False
    data_dir.mkdir(parents=True, exist_ok=True)
    token = new_token()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, path, True


class FailureDelay:
    """A growing wait between attempts for a key with many recent failures (never a long lockout).

    The first ``free`` failures in ``window_s`` cost nothing; after that each further attempt must wait
    ``min(2 ** (n - free), max_delay_s)`` seconds after the last failure (n failures in the window). Used
    per student id across all addresses: an attacker spread over many addresses is slowed to one guess
    a minute per id, while the student, whoever failed before, waits at most ``max_delay_s``.
    """

    def __init__(self, free: int, window_s: float, max_delay_s: float = 60.0,
                 clock: Callable[[], float] = time.monotonic):
        self.free, self.window_s, self.max_delay_s = free, window_s, max_delay_s
        self._limiter = RateLimiter(10**9, window_s, clock)  # only its sliding window of failure times

    @property
    def clock(self) -> Callable[[], float]:
        return self._limiter.clock

    @clock.setter
    def clock(self, value: Callable[[], float]) -> None:
        self._limiter.clock = value

    def retry_after(self, key: str) -> float:
        times = self._limiter.recent(key)
        if len(times) < self.free or not times:
            return 0.0
        wait = _delay(len(times) - self.free, self.max_delay_s)
        return max(0.0, times[-1] + wait - self.clock())

    def fail(self, key: str) -> None:
        self._limiter.fail(key)

    def reset(self, key: str) -> None:
        self._limiter.reset(key)

    def clear(self) -> None:
        self._limiter.clear()


class RateLimiter:
    """At most ``limit`` failures per key in any ``window_s`` seconds (sliding window).

    Parameters
    ----------
    limit, window_s
        Failures allowed, and the window they are counted in.
    clock
        Time source (seconds); injectable for tests.
    """

    def __init__(self, limit: int, window_s: float, clock: Callable[[], float] = time.monotonic):
        self.limit, self.window_s, self.clock = limit, window_s, clock
        self._failures: dict[str, deque[float]] = defaultdict(deque)
        self._lock = threading.Lock()

    def _prune(self, key: str, now: float) -> deque[float]:
        q = self._failures[key]
        while q and q[0] <= now - self.window_s:
            q.popleft()
        return q

    def retry_after(self, key: str) -> float:
        """0 if ``key`` may try now, else the seconds until it may."""
        with self._lock:
            now = self.clock()
            q = self._prune(key, now)
            if len(q) < self.limit:
                if not q:
                    self._failures.pop(key, None)
                return 0.0
            return max(0.0, q[0] + self.window_s - now)

    def recent(self, key: str) -> list[float]:
        """The times of ``key``'s failures still in the window, oldest first."""
        with self._lock:
            return list(self._prune(key, self.clock()))

    def fail(self, key: str) -> None:
        with self._lock:
            now = self.clock()
            self._prune(key, now).append(now)
            if len(self._failures) > 10_000:  # many distinct keys (guessed ids): drop the expired ones
                for k in list(self._failures):
                    if not self._prune(k, now):
                        del self._failures[k]

    def reset(self, key: str) -> None:
        with self._lock:
            self._failures.pop(key, None)

    def clear(self) -> None:
        """Forget every failure."""
        with self._lock:
            self._failures.clear()



def _delay(excess: int, max_delay_s: float) -> float:
    """``min(2 ** excess, max_delay_s)`` (without overflowing however many failures there are)."""
    return min(2.0 ** min(excess, 64), max_delay_s)


class RateLimitUnavailable(RuntimeError):
    """The shared storage of the sign-in limits (LAB_RATE_LIMIT_STORAGE) failed: sign-in is to be refused (503).

    The message is for the client (it names no host, address or password); the cause is logged.
    """


#: When the last "storage failed" warning was logged (at most one a minute: a down Redis must not flood the log).
_last_warning = [-math.inf]


@contextlib.contextmanager
def _storage_errors() -> Iterator[None]:
    """Turn an error of the shared storage into :class:`RateLimitUnavailable` (and a throttled warning)."""
    from limits.errors import StorageError

    try:
        yield
    except (StorageError, OSError) as exc:
        cause = getattr(exc, "storage_error", exc)
        now = time.monotonic()
        if now - _last_warning[0] >= 60.0:
            _last_warning[0] = now
            log.warning("sign-in refused with 503: the storage of the sign-in limits (LAB_RATE_LIMIT_STORAGE) "
                        "failed: %s: %s", type(cause).__name__, cause)
        raise RateLimitUnavailable(
            "sign-in is unavailable: the server cannot reach the shared storage of its sign-in limits "
            "(LAB_RATE_LIMIT_STORAGE); no attempt is checked until it is back; try again later") from exc


def _whole_seconds(window_s: float) -> int:
    # limits' windows are whole seconds (the Redis keys expire after them)
    return max(1, math.ceil(window_s))


def _digest(key: str) -> str:
    # The shared storage keeps digests, not student ids or client addresses (and short keys, whatever the id).
    return hashlib.sha256(key.encode()).hexdigest()


class SharedRateLimiter:
    """:class:`RateLimiter`'s rule (at most ``limit`` failures per key in any ``window_s``), counted in a
    :pypi:`limits` storage that several processes share.

    The failures are the entries of limits' moving window (:class:`limits.strategies.MovingWindowRateLimiter`:
    one Redis list per key, changed by atomic Lua scripts). Times are each process's ``time.time()`` (hosts
    sharing a Redis need synchronised clocks, e.g. NTP); the window is rounded up to whole seconds.
    Every method raises :class:`RateLimitUnavailable` when the storage fails.

    Parameters
    ----------
    limit, window_s
        Failures allowed, and the window they are counted in.
    storage
        A limits storage with moving-window support (``RedisStorage``; ``MemoryStorage`` in tests). Its
        ``reset()`` is :meth:`clear`, so give each limiter a storage (key prefix) of its own.
    """

    def __init__(self, limit: int, window_s: float, storage: Any):
        from limits import RateLimitItemPerSecond
        from limits.strategies import MovingWindowRateLimiter

        self.limit, self.window_s, self.storage = limit, _whole_seconds(window_s), storage
        self._item = RateLimitItemPerSecond(limit, self.window_s, namespace="fail")
        self._strategy = MovingWindowRateLimiter(storage)

    @property
    def clock(self) -> Callable[[], float]:
        """The time the storage's entries are stamped with (limits uses ``time.time``; not replaceable)."""
        return time.time

    def retry_after(self, key: str) -> float:
        """0 if ``key`` may try now, else the seconds until it may."""
        with _storage_errors():
            stats = self._strategy.get_window_stats(self._item, _digest(key))
        if stats.remaining > 0:
            return 0.0
        return max(0.0, stats.reset_time - time.time())  # reset_time: the oldest failure kept + the window

    def fail(self, key: str) -> None:
        with _storage_errors():
            # not recorded only when the window is full already (then retry_after is > 0 anyway)
            self._strategy.hit(self._item, _digest(key))

    def reset(self, key: str) -> None:
        with _storage_errors():
            self._strategy.clear(self._item, _digest(key))

    def clear(self) -> None:
        """Forget every failure of this limiter (every process's: the keys under the storage's prefix)."""
        with _storage_errors():
            self.storage.reset()


class SharedFailureDelay:
    """:class:`FailureDelay`'s rule (after ``free`` failures in the window, wait ``min(2 ** (n - free),
    max_delay_s)`` after the last one) with the failures in a shared :pypi:`limits` storage.

    Two moving windows per key: one holds the failure times (``n``), the other only the newest one. An
    attempt is checked against both, so a student id's failures on any process slow it down on all.
    Raises :class:`RateLimitUnavailable` when the storage fails.
    """

    #: Failures kept per key and window: far more than the delays let through in a window.
    CAP = 1_000_000

    def __init__(self, free: int, window_s: float, storage: Any, max_delay_s: float = 60.0):
        from limits import RateLimitItemPerSecond
        from limits.strategies import MovingWindowRateLimiter

        self.free, self.max_delay_s, self.window_s, self.storage = free, max_delay_s, _whole_seconds(window_s), storage
        self._failures = RateLimitItemPerSecond(self.CAP, self.window_s, namespace="fail")
        self._newest = RateLimitItemPerSecond(1, self.window_s, namespace="last")
        self._strategy = MovingWindowRateLimiter(storage)

    @property
    def clock(self) -> Callable[[], float]:
        """The time the storage's entries are stamped with (limits uses ``time.time``; not replaceable)."""
        return time.time

    def retry_after(self, key: str) -> float:
        k = _digest(key)
        with _storage_errors():
            n = self.CAP - self._strategy.get_window_stats(self._failures, k).remaining
            if n < self.free or n == 0:
                return 0.0
            newest = self._strategy.get_window_stats(self._newest, k)
        now = time.time()
        # missing only for the instant another process replaces it (fail() below): count that failure as now
        last = newest.reset_time - self.window_s if newest.remaining == 0 else now
        return max(0.0, last + _delay(n - self.free, self.max_delay_s) - now)

    def fail(self, key: str) -> None:
        k = _digest(key)
        with _storage_errors():
            self._strategy.hit(self._failures, k)
            self._strategy.clear(self._newest, k)
            self._strategy.hit(self._newest, k)

    def reset(self, key: str) -> None:
        k = _digest(key)
        with _storage_errors():
            self._strategy.clear(self._failures, k)
            self._strategy.clear(self._newest, k)

    def clear(self) -> None:
        """Forget every failure of this delay (every process's: the keys under the storage's prefix)."""
        with _storage_errors():
            self.storage.reset()


class LimitStorage:
    """Where the sign-in limits count: ``LAB_RATE_LIMIT_STORAGE`` (``memory://`` or a Redis URL).

    :meth:`rate_limiter` and :meth:`failure_delay` make the limits. With ``memory://`` they are the
    in-process :class:`RateLimiter` and :class:`FailureDelay` (each server process counts on its own); with
    ``redis://``, ``rediss://`` or ``redis+unix://`` they are :class:`SharedRateLimiter` and
    :class:`SharedFailureDelay` on a :class:`limits.storage.RedisStorage` each (keys
    ``<key_prefix>:<name>:...``), shared by every process using that Redis and prefix. Nothing connects
    here: an unreachable Redis shows at the first sign-in, as a 503 (:class:`RateLimitUnavailable`).
    """

    #: Options of the Redis client (a query string in the URL, e.g. ``?socket_timeout=5``, wins): a sign-in
    #: waits a few seconds at most for a Redis that does not answer, then is refused.
    REDIS_OPTIONS: dict[str, Any] = {"socket_connect_timeout": 2.0, "socket_timeout": 2.0}

    def __init__(self, url: str = "memory://", key_prefix: str = "lab-signin"):
        self.url, self.key_prefix = url, key_prefix
        self.shared = urlsplit(url).scheme.lower() != "memory"

    def storage(self, name: str) -> Any:
        """A limits storage for the limit ``name`` (its keys under ``<key_prefix>:<name>``)."""
        from limits.storage import storage_from_string
        from redis.backoff import ExponentialBackoff
        from redis.retry import Retry

        # two quick retries (a restarting Redis, a dropped connection), not redis-py's default ten
        return storage_from_string(self.url, key_prefix=f"{self.key_prefix}:{name}", wrap_exceptions=True,
                                   retry=Retry(ExponentialBackoff(cap=0.5, base=0.05), 2), **self.REDIS_OPTIONS)

    def rate_limiter(self, name: str, limit: int, window_s: float) -> RateLimiter | SharedRateLimiter:
        if not self.shared:
            return RateLimiter(limit, window_s)
        return SharedRateLimiter(limit, window_s, self.storage(name))

    def failure_delay(self, name: str, free: int, window_s: float, max_delay_s: float = 60.0
                      ) -> FailureDelay | SharedFailureDelay:
        if not self.shared:
            return FailureDelay(free, window_s, max_delay_s)
        return SharedFailureDelay(free, window_s, self.storage(name), max_delay_s)

@dataclass(frozen=True)
class RosterEntry:
    student_id: str
    name: str
    last_name: str
    first_name: str
    email: str


class RosterError(ValueError):
    """A roster CSV that cannot be imported; ``errors`` are ``(line, column, message)``."""

    def __init__(self, errors: list[tuple[int, str, str]]):
        self.errors = errors
        super().__init__("; ".join(f"line {ln}, {col}: {msg}" if col else f"line {ln}: {msg}"
                                   for ln, col, msg in errors))


_ALIASES = {"student_id": "student_id", "studentid": "student_id", "student": "student_id", "id": "student_id",
            "sid": "student_id", "name": "name", "full_name": "name", "email": "email", "e-mail": "email",
            "email_address": "email", "last_name": "last_name", "lastname": "last_name", "surname": "last_name",
            "family_name": "last_name", "first_name": "first_name", "firstname": "first_name",
            "given_name": "first_name"}


def _split_name(name: str) -> tuple[str, str]:
    """(last, first) of a full name: "Last, First" or "First ... Last"."""
    if "," in name:
        last, first = name.split(",", 1)
        return last.strip(), first.strip()
    parts = name.split()
    if len(parts) < 2:
        return name.strip(), ""
    return parts[-1], " ".join(parts[:-1])


def parse_roster(text: str) -> list[RosterEntry]:
    """Students of a roster CSV with a header row.

    Columns (case and spaces ignored): ``student_id`` and ``email``, and
    either ``name`` or ``last_name`` + ``first_name`` (both forms may be
    present). Raises :class:`RosterError` naming the line and column of
    every problem.
    """
    text = text.lstrip("\ufeff")
    if not text.strip():
        raise RosterError([(1, "", "the roster is empty; expected a header row student_id,name,email")])
    try:
        dialect = csv.Sniffer().sniff(text.split("\n", 1)[0], delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    raw = csv.reader(io.StringIO(text, newline=""), dialect)
    rows: list[list[str]] = []
    try:
        for row in raw:
            rows.append(row)
    except csv.Error as exc:  # e.g. a stray carriage return outside quotes
        raise RosterError([(raw.line_num, "", f"not a readable CSV file: {exc}")]) from None
    reader = iter(rows)
    header = next(reader)
    cols = [_ALIASES.get(h.strip().lower().replace(" ", "_"), "") for h in header]
    if "student_id" not in cols:
        raise RosterError([(1, "student_id", f"the header must have a student_id column; got {header}")])
    if "name" not in cols and not ("last_name" in cols and "first_name" in cols):
        raise RosterError([(1, "name", "the header needs a name column or last_name and first_name columns")])
    errors: list[tuple[int, str, str]] = []
    out: list[RosterEntry] = []
    seen: set[str] = set()
    for line_no, row in enumerate(reader, start=2):
        if not any(cell.strip() for cell in row):
            continue
        rec = {c: row[i].strip() if i < len(row) else "" for i, c in enumerate(cols) if c}
        sid = rec.get("student_id", "")
        if not STUDENT_ID.match(sid):
            errors.append((line_no, "student_id", f"{sid!r} is not a valid id (letters, digits, . _ @ -; "
                                                  "at most 64 characters, starting with a letter or digit)"))
            continue
        if sid in seen:
            errors.append((line_no, "student_id", f"{sid!r} appears twice"))
            continue
        seen.add(sid)
        email = rec.get("email", "")
        if email and "@" not in email:
            errors.append((line_no, "email", f"{email!r} is not an e-mail address"))
            continue
        last, first = rec.get("last_name", ""), rec.get("first_name", "")
        name = rec.get("name", "") or " ".join(p for p in (first, last) if p)
        if not (last or first) and name:
            last, first = _split_name(name)
        out.append(RosterEntry(sid, name, last, first, email))
    if errors:
        raise RosterError(errors)
    if not out:
        raise RosterError([(2, "", "the roster has a header but no students")])
    return out
