"""Errors of the sandbox runner.

Two families, because a grader must treat them differently:

* :class:`SubmissionError` and its subclasses: the student's code failed
  (exception, bad return value, timeout, crash). The grader turns them into a
  failing check whose message is ``str(error)`` (== ``error.reason``) and
  records ``kind`` ("exception", "timeout", "bad_output", "crashed",
  "missing"). The grader's stand-in runner raises the same classes (under the
  names ``app.grading.runner.StudentCodeError``, ``StudentTimeout``, ...).
  They are ValueErrors, so that the simulator's controller-error handling
  ends a run cleanly when a sandboxed controller fails.
* :class:`SandboxError`: the sandbox itself could not run (bwrap missing when
  required, worker failed to start for a reason unrelated to the submission).
  Not the student's fault: report "could not grade", do not score it zero.
"""

from __future__ import annotations

__all__ = ["SandboxError", "SubmissionError", "SubmissionTimeout", "SubmissionCrashed",
           "BadReturnValue", "MissingFunction"]


class SandboxError(RuntimeError):
    """The confinement could not be set up or the worker could not be started."""


class SubmissionError(ValueError):
    """The submission failed; ``reason`` is a one-paragraph explanation for the student.

    Attributes
    ----------
    reason
        What went wrong, in words a student can act on (includes the line).
    function
        The submission function being called (``None`` for import time).
    student_traceback
        The traceback restricted to the student's own file, or ``""``.
    line
        Line number in the submission where it failed, when known.
    exc_type
        Name of the exception type raised by the student's code, or ``""``.
    kind
        Short code of the failure class (class attribute).
    """

    kind = "exception"

    def __init__(self, reason: str, *, function: str | None = None, student_traceback: str = "",
                 line: int | None = None, exc_type: str = ""):
        super().__init__(reason)
        self.reason = reason
        self.function = function
        self.student_traceback = student_traceback
        self.line = line
        self.exc_type = exc_type

    def __str__(self) -> str:
        return self.reason


class SubmissionTimeout(SubmissionError):
    """A call (or the whole submission) exceeded its wall-clock or CPU-time limit."""

    kind = "timeout"


class SubmissionCrashed(SubmissionError):
    """The worker process died (signal, exit, memory), or broke the protocol."""

    kind = "crashed"


class BadReturnValue(SubmissionError):
    """A function returned something other than finite float numbers of the expected shape."""

    kind = "bad_output"


class MissingFunction(SubmissionError):
    """The submission does not define a function the exercise calls."""

    kind = "missing"
