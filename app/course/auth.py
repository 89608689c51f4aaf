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
  address) in a sliding window, in the server's memory (one server process;
  several servers each keep their own count).
"""

from __future__ import annotations

import csv
import hashlib
import hmac
import io
import os
import re
import secrets
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

__all__ = ["FailureDelay", "hash_code", "verify_code", "new_access_code", "new_token", "token_digest", "instructor_token",
           "RateLimiter", "RosterEntry", "RosterError", "parse_roster", "STUDENT_ID"]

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
        wait = min(2.0 ** (len(times) - self.free), self.max_delay_s)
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
