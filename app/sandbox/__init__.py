"""Running untrusted student code: one confined worker process per submission.

The trusted simulator, hidden scenario parameters and scoring stay in the
server's process; the student's file runs in a separate process confined by
the OS (see :mod:`app.sandbox.confinement` and docs/security.md) and only
answers calls "function NAME with these float64 arrays -> an array".

Public API::

    from app.sandbox import SandboxRunner, Limits, SandboxedController, confinement_report

    with SandboxRunner(source, Limits(call_timeout_s=2)) as r:
        tau = r.call("control", t, q, qd, q_d, qd_d, qdd_d, expect_shape=(3,))

Errors a grader turns into failing checks: :class:`SubmissionError` and its
subclasses (``reason`` is the message for the student). :class:`SandboxError`
means the sandbox itself failed (not the student's fault).

Python-level restrictions are not used as a security boundary anywhere here.
"""

from app.sandbox.confinement import BUBBLEWRAP, LEVELS, RLIMITS
from app.sandbox.controller import SandboxedController, SandboxedControllerParams
from app.sandbox.errors import (BadReturnValue, MissingFunction, SandboxError, SubmissionCrashed,
                                SubmissionError, SubmissionTimeout)
from app.sandbox.limits import Limits
from app.sandbox import protocol
from app.sandbox.runner import (Availability, SandboxRunner, SandboxSessionRunner, availability, confinement_report,
                                detect_level)

__all__ = ["SandboxRunner", "SandboxSessionRunner", "Limits", "SandboxedController", "SandboxedControllerParams",
           "Availability", "availability", "confinement_report", "detect_level", "SandboxError", "SubmissionError",
           "SubmissionTimeout", "SubmissionCrashed", "BadReturnValue", "MissingFunction",
           "BUBBLEWRAP", "RLIMITS", "LEVELS"]
