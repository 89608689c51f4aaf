"""The autograder: exercises described declaratively, student code run out of process.

Design
------
* **Exercise folders** ``exercises/<id>/`` hold ``statement.md`` (the task
  in Markdown with $...$ LaTeX, saying what the grader checks and what it
  cannot, e.g. a drawing or a proof), ``starter.py`` (the file the student
  edits: the required functions with docstrings and ``raise
  NotImplementedError``) and ``checks.toml`` (metadata, required functions
  and a list of checks; see :mod:`app.grading.exercise`). The reference
  solution is ``solutions/<id>.py``, in the same form as a student's file;
  solutions and checks.toml are never served to students (checks.toml may
  hold hidden parameters).
* **Student code never runs in the grader's process.** The grader talks to
  a :class:`~app.grading.runner.Runner` (``start(source) -> Session``;
  ``session.call(name, *float64 arrays, expect_shape=...)``, ``call_many``,
  ``defined``, ``close()``). The default is
  :class:`~app.grading.runner.SandboxAdapter` around the project's sandbox
  (:mod:`app.sandbox`: namespaces, seccomp, an unprivileged uid, rlimits);
  :class:`~app.grading.runner.SubprocessRunner` is an unconfined runner for
  trusted code (a separate ``python -I`` process with rlimits, binary
  framing over pipes, wall-clock time-outs, kill on hang; the server uses it
  only with ``LAB_GRADER_RUNNER=unconfined`` and
  ``LAB_ALLOW_UNCONFINED_GRADING=true``). When the sandbox cannot run,
  grading fails closed (:class:`~app.grading.runner.GradingUnavailable`).
  Every simulating check starts from a freshly loaded file in a process of its own (the process
  that loaded the file then also runs the checks that only evaluate functions); two groups of
  checks run at a time.
* **Check types** (:mod:`app.grading.checks`), all trusted code:
  ``alpha_beta_model`` (alpha, beta vs M and V + G + F at sampled states of
  the valid domain, feedback naming the wrong or missing term),
  ``gains_critical`` (kp = k_CL, kv = 2 sqrt(k_CL)),
  ``critically_damped_response`` (the true plant simulated under the
  student's alpha/beta/gains or own control law; E(t) against
  (e0 + (ed0 + w e0) t) exp(-w t), w = sqrt(k_CL)), ``tracking`` (error
  bounds, overshoot, disturbance rejection, deviation from a trusted
  reference law, comparison with a simpler law), ``expression`` (a formula
  against a reference measured by simulation), ``argmax``, ``closed_loop_ode``
  and ``predicate``. The student's code supplies only function values; the
  plant, the simulation and the score are computed here.
* **Report** (:mod:`app.grading.report`): score, max and per check name,
  points, max_points, passed, message, visibility, plot data.
  :meth:`Report.for_student` strips hidden checks to pass/fail. Grading is
  deterministic (seeded sampling). Exceptions (with the student's line),
  NaN, wrong shapes, time-outs and crashes become failed checks.
* **Exports** (:mod:`app.grading.export`): Gradescope, PrairieLearn, CSV.
* **CLI**: ``python -m app grade EXERCISE SUBMISSION.py [--format text|gradescope|prairielearn]``.
* **Examples** (:mod:`app.grading.examples`): the book's worked Examples 10.1-10.6 as ungraded
  demonstrations, ``exercises/example_10_N/{statement.md, example.toml, scenario.json}``
  (no checks.toml, so :func:`list_exercises` does not list them; :func:`list_examples` does).
* **Lyapunov checks** (:mod:`app.grading.checks_lyapunov`, Exercises 10.11-10.16): the student's
  law against the book's, v > 0, dv/dt <= 0 measured along the true closed loop, convergence.
"""

from app.grading.exercise import Exercise, ExerciseNotFound, list_exercises, load_exercise
from app.grading.examples import Example, ExampleNotFound, list_examples, load_example
from app.grading.grade import grade, grade_file
from app.grading.report import CheckResult, Report
from app.grading.runner import (GradingUnavailable, Runner, SandboxAdapter, Session, StudentCodeError,
                                SubprocessRunner, default_runner, grading_availability)

__all__ = ["Exercise", "ExerciseNotFound", "list_exercises", "load_exercise", "grade", "grade_file",
           "CheckResult", "Report", "Runner", "Session", "StudentCodeError", "SubprocessRunner", "SandboxAdapter",
           "default_runner", "GradingUnavailable", "grading_availability", "Example", "ExampleNotFound", "list_examples", "load_example"]
