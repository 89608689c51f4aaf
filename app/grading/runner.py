"""Running student code outside the grader's process.

The grader sees student code only through the :class:`Runner` protocol::

    session = runner.start(source)          # load the file in a fresh process
    y = session.call("beta", x, xd, expect_shape=(1,))
    session.close()

Arguments and results are float64 arrays; a 0-d array reaches the student's
function as a plain ``float``. A student function that raises, returns
something that is not an array of the expected size, returns NaN/inf, or
does not answer within the time limit raises a :class:`StudentCodeError`
subclass whose message is meant for the student (it names the function and,
for an exception, the line of their file).

:class:`SandboxAdapter` wraps the project's sandbox (``app.sandbox``:
bubblewrap namespaces, seccomp, an unprivileged uid, rlimits) and is the
default. :class:`SubprocessRunner` is an UNCONFINED runner for trusted code
(tests of the grader itself, an instructor's own files): it starts
``python -I`` on ``_worker.py`` with resource limits (address space, CPU
time, file size, no core files) in its own process group and talks to it
over pipes. It does not drop privileges, block the network or hide the file
system, so the server uses it only with LAB_GRADER_RUNNER=unconfined and
LAB_ALLOW_UNCONFINED_GRADING=true. When the sandbox cannot start, grading
fails closed: :class:`GradingUnavailable`, and nothing is recorded.

Framing (both directions): a 4-byte big-endian header length, a UTF-8 JSON
header, then for each shape in ``header["arrays"]`` the array's raw
little-endian float64 bytes.
"""

from __future__ import annotations

import json
import os
import select
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np

from app.sandbox.errors import (BadReturnValue, MissingFunction, SandboxError, SubmissionCrashed, SubmissionError,
                                SubmissionTimeout)
from app.settings import SandboxSettings, UnconfinedRefused

__all__ = ["StudentCodeError", "StudentException", "StudentTimeout", "StudentBadOutput", "StudentCrashed",
           "Session", "Runner", "SubprocessRunner", "SubprocessSession", "SandboxAdapter", "default_runner",
           "check_output", "GradingUnavailable", "grading_availability"]

_WORKER = Path(__file__).with_name("_worker.py")


# One hierarchy for both runners: the grader's names for the sandbox's failure classes. ``str(exc)``
# (== ``exc.reason``) is the message for the student, ``exc.kind`` the short code reports record
# ("exception", "timeout", "bad_output", "crashed", "missing"). They are ValueErrors, so that the
# simulator's controller-error handling ends a run cleanly when a student controller fails inside it.
StudentCodeError = SubmissionError
StudentException = SubmissionError  # the student's function (or module) raised
StudentTimeout = SubmissionTimeout  # did not answer in time and was killed
StudentBadOutput = BadReturnValue  # wrong shape, not a number, NaN or inf
StudentCrashed = SubmissionCrashed  # the process died (memory limit, os._exit, segfault ...)

#: The class names a failure shows up under in a simulator message ("...: SubmissionTimeout: ..."),
#: as a regular-expression alternation, so the grader can strip them from what the student reads.
STUDENT_ERROR_NAMES = "|".join(sorted({c.__name__ for c in (SubmissionError, SubmissionTimeout, SubmissionCrashed,
                                                          BadReturnValue, MissingFunction)}))


class Session(Protocol):
    """One loaded submission."""

    defined: list[str]

    def call(self, name: str, *args: np.ndarray | float, expect_shape: Sequence[int] | None = None,
             timeout: float | None = None) -> np.ndarray:
        """Call the student's function ``name``; result reshaped to ``expect_shape``."""
        ...

    def call_many(self, names: Sequence[str], *args: np.ndarray | float,
                  expect_shapes: Sequence[Sequence[int] | None] | None = None,
                  timeout: float | None = None) -> list[np.ndarray]:
        """Several functions with the same arguments (one round trip if the runner can)."""
        ...

    def close(self) -> None:
        ...

    # Optional: ``renew(timeout=None)`` gives the session a freshly loaded process of the same submission
    # cheaply (the sandbox forks its worker's clean parent); the grader falls back to a new session without it.


class Runner(Protocol):
    """Starts sessions: each is a fresh process holding one submission."""

    def start(self, source: str, timeout: float | None = None) -> Session:
        ...


def check_output(name: str, value: np.ndarray, expect_shape: Sequence[int] | None) -> np.ndarray:
    """Validate a student's return value (shared by every runner).

    The size must match ``expect_shape`` (a scalar may stand for a 1 x 1
    array and a flat list for a vector of the same size); every entry must
    be finite.
    """
    value = np.asarray(value, dtype=float)
    if expect_shape is not None:
        expect = tuple(int(s) for s in expect_shape)
        size = 1
        for s in expect:
            size *= s
        if value.size != size:
            want = "a number" if size == 1 else f"an array of shape {expect}"
            if value.size == 0:
                raise StudentBadOutput(f"{name}() returned nothing (None or an empty list); expected {want}")
            raise StudentBadOutput(f"{name}() returned an array of shape {value.shape}; expected {want}")
        value = value.reshape(expect)
    if not np.isfinite(value).all():  # method form: this runs at every servo tick
        shown = value.tolist() if value.size <= 9 else f"an array with {int((~np.isfinite(value)).sum())} bad entries"
        raise StudentBadOutput(f"{name}() returned {shown}: NaN or infinite values are not allowed")
    return value


def _apply_limits(pid: int, memory_bytes: int, cpu_seconds: int) -> None:
    """Resource limits of the child, set from the parent before any student code is sent.

    (``prlimit`` from the parent instead of a ``preexec_fn``, which is not
    safe when the grader runs checks in threads.)
    """
    import resource

    for res, value in ((resource.RLIMIT_AS, memory_bytes), (resource.RLIMIT_CPU, cpu_seconds),
                       (resource.RLIMIT_FSIZE, 1 << 20), (resource.RLIMIT_CORE, 0)):
        resource.prlimit(pid, res, (value, value))


_lib_dir: str | None = None


def _student_lib_dir() -> str:
    """A directory (made once per process) holding ``lab``, a link to app/arms: the name student code
    imports the arms by, here as in the sandbox."""
    global _lib_dir
    if _lib_dir is None or not os.path.isdir(_lib_dir):
        import atexit
        import shutil

        d = tempfile.mkdtemp(prefix="lab-student-lib-")
        os.symlink(Path(__file__).resolve().parents[1] / "arms", os.path.join(d, "lab"))
        atexit.register(shutil.rmtree, d, True)
        _lib_dir = d
    return _lib_dir


class SubprocessSession:
    """A submission loaded in a child interpreter (see the module docstring)."""

    def __init__(self, source: str, *, timeout: float, memory_bytes: int, cpu_seconds: int):
        self._stderr = tempfile.TemporaryFile()
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "OMP_NUM_THREADS": "1",
               "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        self._proc = subprocess.Popen(
            [sys.executable, "-I", str(_WORKER), "--path", _student_lib_dir()], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr, env=env, close_fds=True, start_new_session=True)
        try:
            _apply_limits(self._proc.pid, memory_bytes, cpu_seconds)
        except (OSError, ValueError):
            self.close()
            raise
        self._in = self._proc.stdout.fileno()
        self._out = self._proc.stdin.fileno()
        self.dead: str | None = None
        self.defined: list[str] = []
        self.calls = 0
        reply, _ = self._request({"op": "load", "source": source}, (), timeout, "loading your file")
        if not reply["ok"]:
            self.close()
            raise StudentException(_format_exception("your file failed while loading", reply))
        self.defined = list(reply["defined"])

    # -- framing ------------------------------------------------------------------
    def _send(self, header: dict, arrays: Sequence[np.ndarray]) -> None:
        header = dict(header, arrays=[list(a.shape) for a in arrays])
        h = json.dumps(header).encode()
        data = struct.pack(">I", len(h)) + h + b"".join(a.astype("<f8").tobytes() for a in arrays)
        view = memoryview(data)
        while view:
            view = view[os.write(self._out, view):]

    def _read_exact(self, n: int, deadline: float) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._in], [], [], left)[0]:
                raise TimeoutError
            chunk = os.read(self._in, n - len(buf))
            if not chunk:
                raise EOFError
            buf += chunk
        return bytes(buf)

    def _request(self, header: dict, arrays: Sequence[np.ndarray], timeout: float,
                 what: str) -> tuple[dict, list[np.ndarray]]:
        if self.dead:
            raise StudentCrashed(self.dead)
        deadline = time.monotonic() + timeout
        try:
            self._send(header, arrays)
            (hlen,) = struct.unpack(">I", self._read_exact(4, deadline))
            if hlen > 1 << 20:
                raise EOFError
            reply = json.loads(self._read_exact(hlen, deadline))
            out = []
            for shape in reply.get("arrays", []):
                size = int(np.prod(shape)) if shape else 1
                if size > 1 << 20:
                    raise EOFError
                out.append(np.frombuffer(self._read_exact(8 * size, deadline), dtype="<f8").reshape(shape))
            return reply, out
        except TimeoutError:
            self.dead = f"{what} did not finish within {timeout:.3g} s (an endless loop?); your code was stopped"
            self.close()
            raise StudentTimeout(self.dead) from None
        except (EOFError, BrokenPipeError, OSError, ValueError):
            try:
                code = self._proc.wait(timeout=1.0)  # EOF arrives just before the exit status
            except subprocess.TimeoutExpired:
                code = None
            detail = f" (exit status {code})" if code is not None else ""
            self.dead = (f"your code's process ended while {what}{detail}: it may have exceeded the memory "
                         "or CPU limit, or called exit()")
            self.close()
            raise StudentCrashed(self.dead) from None

    # -- the Session protocol ---------------------------------------------------------
    def call(self, name: str, *args: np.ndarray | float, expect_shape: Sequence[int] | None = None,
             timeout: float | None = None) -> np.ndarray:
        return self.call_many([name], *args, expect_shapes=[expect_shape], timeout=timeout)[0]

    def call_many(self, names: Sequence[str], *args: np.ndarray | float,
                  expect_shapes: Sequence[Sequence[int] | None] | None = None,
                  timeout: float | None = None) -> list[np.ndarray]:
        """Call several functions with the same arguments in one round trip."""
        arrays = [np.asarray(a, dtype=float) for a in args]
        label = " and ".join(f"{n}()" for n in names)
        reply, out = self._request({"op": "call", "names": list(names)}, arrays,
                                   10.0 if timeout is None else timeout, label)
        self.calls += 1
        if not reply["ok"]:
            raise StudentException(_format_exception(f"{reply.get('name', label)}() raised an exception", reply))
        shapes = expect_shapes if expect_shapes is not None else [None] * len(names)
        return [check_output(n, o, s) for n, o, s in zip(names, out, shapes)]

    def stderr_tail(self, limit: int = 2000) -> str:
        """The last ``limit`` characters the student's code printed."""
        try:
            self._stderr.seek(0, os.SEEK_END)
            size = self._stderr.tell()
            self._stderr.seek(max(0, size - limit))
            return self._stderr.read().decode(errors="replace")
        except (OSError, ValueError):
            return ""

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)  # its own session and process group
            except (ProcessLookupError, PermissionError):
                self._proc.kill()
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        for f in (self._proc.stdin, self._proc.stdout):
            try:
                f.close()
            except OSError:
                pass

    def __enter__(self) -> "SubprocessSession":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
        self._stderr.close()


def _format_exception(prefix: str, reply: dict) -> str:
    msg = f"{prefix}: {reply.get('error', 'unknown error')}"
    if reply.get("where"):
        msg += f" ({reply['where']})"
    return msg


class SubprocessRunner:
    """Fallback runner where ``app.sandbox`` cannot be imported: one child interpreter per session.

    Parameters
    ----------
    memory_mb
        Address-space limit of the child (numpy needs a few hundred MB).
    cpu_seconds
        CPU-time limit of the child (a backstop; the wall-clock timeouts of
        :meth:`SubprocessSession.call` normally fire first).
    load_timeout
        Seconds allowed to import the submission.
    """

    def __init__(self, memory_mb: int = 1024, cpu_seconds: int = 120, load_timeout: float = 20.0):
        self.memory_bytes = int(memory_mb) << 20
        self.cpu_seconds = int(cpu_seconds)
        self.load_timeout = float(load_timeout)

    def start(self, source: str, timeout: float | None = None) -> SubprocessSession:
        t = self.load_timeout if timeout is None else min(timeout, self.load_timeout)
        return SubprocessSession(source, timeout=t, memory_bytes=self.memory_bytes, cpu_seconds=self.cpu_seconds)


class SandboxAdapter:
    """The project's sandbox (:mod:`app.sandbox`, OS-level confinement) as a grading :class:`Runner`.

    Its sessions already speak the :class:`Session` protocol and raise the
    same error classes, so nothing is translated.

    Parameters
    ----------
    limits
        An ``app.sandbox.Limits``; default: the sandbox's defaults.
    spares
        Workers started ahead of demand (default LAB_SANDBOX_SPARES).
    """

    def __init__(self, limits: Any = None, spares: int | None = None):
        from app.sandbox import SandboxSessionRunner

        if spares is None:
            spares = SandboxSettings().sandbox_spares
        self._runner = SandboxSessionRunner(limits, spares=spares)

    def warm(self) -> None:
        """Start the spare workers now (the server calls this at start-up)."""
        self._runner.warm()

    def start(self, source: str, timeout: float | None = None) -> Session:
        try:
            return self._runner.start(source, timeout=timeout)
        except SandboxError as exc:  # the sandbox's fault, never the student's: grade nothing
            raise GradingUnavailable(f"the sandbox could not start: {exc}") from None
        except SubmissionError:
            raise  # its message already says what went wrong while loading, in one sentence


class GradingUnavailable(RuntimeError):
    """Student code cannot be run here (no confinement, a sandbox fault): nothing may be graded or recorded.

    ``reason`` is one sentence for the operator and the API's 503 answer.
    """

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def grading_availability(refresh: bool = False) -> dict[str, Any]:
    """``{"available", "level", "required", "reason"}``: whether :func:`default_runner` can grade here.

    The sandbox's answer (:func:`app.sandbox.availability`) under
    LAB_SANDBOX_LEVEL; with LAB_GRADER_RUNNER=unconfined (allowed by
    LAB_ALLOW_UNCONFINED_GRADING) the level is ``"none"`` and the reason says so.
    """
    from app.sandbox import availability

    try:
        unconfined = SandboxSettings().unconfined()
    except UnconfinedRefused as exc:
        return {"available": False, "level": None, "required": "unconfined", "reason": str(exc)}
    if unconfined:
        return {"available": True, "level": "none", "required": "unconfined",
                "reason": "LAB_GRADER_RUNNER=unconfined: student code runs WITHOUT confinement"}
    return availability(refresh).as_dict()


def default_runner() -> Runner:
    """The runner the grader uses when none is given: the project's sandbox (:class:`SandboxAdapter`).

    LAB_GRADER_RUNNER=unconfined, allowed by LAB_ALLOW_UNCONFINED_GRADING=true,
    gives the unconfined :class:`SubprocessRunner` instead (trusted code only).

    Raises
    ------
    GradingUnavailable
        LAB_GRADER_RUNNER=unconfined without the permission to use it.
    """
    try:
        if SandboxSettings().unconfined():
            return SubprocessRunner()
    except UnconfinedRefused as exc:
        raise GradingUnavailable(str(exc)) from None
    return SandboxAdapter()
