"""Reports in the formats that course platforms import.

* :func:`to_gradescope` -- the ``results.json`` of a Gradescope autograder;
* :func:`to_prairielearn` -- PrairieLearn's external-grader ``results.json``;
* :func:`gradebook_row` / :func:`write_gradebook` -- one CSV row per student.

Gradescope and hidden checks
----------------------------
What Gradescope's autograder specification
(https://gradescope-autograders.readthedocs.io/en/latest/specs/) says about
``results.json``, in short:

* each test, and the result as a whole, may carry a ``visibility``:
  ``visible`` (the default: always shown), ``after_due_date`` (shown once the
  assignment's due date has passed), ``after_published`` (shown once the
  instructor publishes the grades) or ``hidden`` (never shown to students).
  The top-level value is the default of every test; a test's own value
  overrides it. Instructors always see everything;
* a top-level ``score`` replaces the sum of the tests' scores;
* while a test is held back (``after_due_date`` / ``after_published``), the
  student does not see the total score either. ``hidden`` tests are the
  exception: they do not hold the total back, because they are meant for
  tests that carry no points -- so a ``hidden`` test that carries points
  would leak into the total the student sees at once;
* the top-level ``output`` is text about the whole submission, meant for
  the student; ``stdout`` (what the autograder printed) is shown to
  instructors only, unless ``stdout_visibility`` says otherwise.

Hence, here:

* every check that is not ``visible`` -- ``after_due_date`` and also
  ``hidden`` (our hidden checks all carry points) -- becomes a test with
  ``visibility: after_due_date``: its score, status and message appear after
  the deadline, and until then Gradescope also withholds the total score;
* the top-level ``score`` is the full score (for the gradebook); the
  top-level ``visibility`` is ``after_due_date`` as soon as one check is held
  back (``visible`` otherwise), so nothing defaults to being shown early;
  visible checks say ``visible`` themselves;
* the top-level ``output`` states the visible checks' points only, and how
  many points the held-back checks are worth (their number and maximum, not
  their result);
* a truly ``hidden`` check's output is, even after the deadline, only
  "passed/failed (hidden test)" (:meth:`Report.for_student` with
  ``after_due_date=True``): its message may name hidden parameters, which
  must not reach students at any time. ``after_due_date`` checks keep their
  full message, shown after the deadline;
* ``stdout_visibility`` stays ``hidden``.

PrairieLearn has no per-test or due-date visibility and shows its score at
once, so it receives the student view (:meth:`Report.for_student`): hidden
checks keep their name, points and pass/fail (as on the lab's own pages)
but not their messages. Each test's ``description`` says in a sentence what
its check tests (:data:`CHECK_DESCRIPTIONS`), not the check type's id.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

from app.grading.report import CheckResult, Report
from app.spreadsheet import write_csv

__all__ = ["to_gradescope", "to_prairielearn", "CHECK_DESCRIPTIONS", "describe_check", "GRADEBOOK_FIELDS",
           "gradebook_row", "write_gradebook", "VARIANT_FIELD"]

#: Columns of the gradebook CSV.
GRADEBOOK_FIELDS = ["student_id", "last_name", "first_name", "email", "raw_score", "late_submission_penalty",
                    "score", "max_score"]

#: The optional last gradebook column: the numbers a submission was graded against (per-student variants).
VARIANT_FIELD = "variant"

#: What each check type (the registry of :data:`app.grading.checks.CHECK_TYPES`) tests, as a sentence.
CHECK_DESCRIPTIONS: dict[str, str] = {
    "alpha_beta_model": "Checks that your alpha and beta give the true model's mass matrix and its remaining "
                        "terms (velocity, gravity and friction) at sampled states.",
    "gains_critical": "Checks that your gains give the servo stiffness asked for with critical damping "
                      "(kv = 2 sqrt(kp)).",
    "critically_damped_response": "Simulates the true plant under your controller and checks that the servo "
                                  "error decays as a critically damped response.",
    "tracking": "Simulates the true plant under your controller along desired trajectories and checks that "
                "the tracking error stays within its bound.",
    "expression": "Checks your formula against a trusted reference at several parameter values.",
    "argmax": "Checks that your answer is where the quantity asked about is largest.",
    "closed_loop_ode": "Checks your closed-loop acceleration against the true closed loop at sampled states.",
    "predicate": "Checks your yes-or-no answer (for example, where a design is valid) at sampled states.",
    "cartesian_model": "Checks your kinematics, Jacobian and Cartesian-space alpha and beta of the arm at "
                       "sampled states.",
    "cartesian_critically_damped": "Simulates the arm under your Cartesian controller and checks that the "
                                   "Cartesian error decays as a critically damped response.",
    "sensitivity": "Checks your sensitivity of the actuator torques to the joint angles against numerical "
                   "differentiation at sampled states.",
    "update_rate": "Checks the model update rate you chose by simulating the servo with the model computed "
                   "at that rate.",
    "plausibility_answer": "Checks your answer to whether the equations could describe a real system, and "
                           "the reason you give.",
    "lyapunov_control_law": "Checks that your control law equals the book's law at sampled states.",
    "lyapunov_positive": "Checks that your Lyapunov function is zero at the equilibrium and positive "
                         "everywhere else in the region.",
    "lyapunov_decrease": "Checks that your Lyapunov function does not increase along the true closed loop at "
                         "sampled states.",
    "lyapunov_runs": "Checks that your Lyapunov function does not increase along simulated runs of the true "
                     "closed loop.",
    "lyapunov_rate": "Checks that your rate function equals the rate of change of your Lyapunov function "
                     "along the true closed loop.",
    "lyapunov_converges": "Simulates the true plant under your control law and checks that it comes to rest "
                          "at the equilibrium.",
}


def describe_check(check: CheckResult) -> str:
    """What the check tests, as a sentence (a check type without a description: from its name)."""
    text = CHECK_DESCRIPTIONS.get(check.type)
    if text:
        return text
    name = check.name.strip().rstrip(".") or "the submission"
    return f"Checks {name}."


def _held_back(check: CheckResult) -> bool:
    return check.visibility != "visible"


def to_gradescope(report: Report) -> dict[str, Any]:
    """Gradescope ``results.json``: score, max_score, execution_time, output, visibility and tests[].

    See the module docstring for how hidden and after-due-date checks are
    kept from students until the due date.
    """
    # what a student may see after the deadline: never a hidden check's message
    after = report.for_student(after_due_date=True).checks
    tests = []
    for i, (c, late) in enumerate(zip(report.checks, after), 1):
        tests.append({"name": c.name, "number": str(i), "score": c.points, "max_score": c.max_points,
                      "status": "passed" if c.passed else "failed", "output": late.message,
                      "output_format": "text", "tags": [c.type],
                      "visibility": "after_due_date" if _held_back(c) else "visible"})
    shown = [c for c in report.checks if not _held_back(c)]
    held = [c for c in report.checks if _held_back(c)]
    if held:
        shown_score = round(sum(c.points for c in shown), 6)
        shown_max = round(sum(c.max_points for c in shown), 6)
        held_max = round(sum(c.max_points for c in held), 6)
        summary = (f"{report.title}: visible checks {shown_score:g} / {shown_max:g}; "
                   f"{len(held)} more check{'s' if len(held) != 1 else ''} ({held_max:g} points) "
                   f"graded now, shown with the total after the due date")
    else:
        summary = f"{report.title}: {report.score:g} / {report.max_score:g}"
    if report.variant is not None:
        summary += f"\nYour numbers: {report.variant_label()}"
    if report.load_error:
        summary += f"\n{report.load_problem()}"
    out = {"score": report.score, "max_score": report.max_score, "execution_time": report.execution_time,
           "output": summary, "output_format": "text", "visibility": "after_due_date" if held else "visible",
           "stdout_visibility": "hidden", "tests": tests}
    if report.variant is not None:  # Gradescope keeps extra_data with the result for the instructor
        out["extra_data"] = {"variant": dict(report.variant)}
    return out


def to_prairielearn(report: Report) -> dict[str, Any]:
    """PrairieLearn results: gradable, score in [0, 1], message, output and tests[] (student view).

    A submission that cannot be loaded is still ``gradable`` (it is the
    student's error and scores 0); ``gradable: false`` is for grader faults.
    Each test's ``description`` is a sentence saying what it checks.
    """
    view = report.for_student()
    score = view.score / view.max_score if view.max_score > 0 else 0.0
    tests = [{"name": c.name, "description": describe_check(c), "points": c.points, "max_points": c.max_points,
              "message": c.message, "output": ""} for c in view.checks]
    message = (view.load_problem() if view.load_error
               else f"{view.score:g} / {view.max_score:g} points")
    if view.variant is not None:
        message += f" (your numbers: {view.variant_label()})"
    out = {"gradable": True, "score": min(1.0, max(0.0, score)), "message": message,
           "output": view.to_text(), "tests": tests}
    if view.variant is not None:
        out["variant"] = dict(view.variant)
    return out


def gradebook_row(report: Report, student: Mapping[str, str], late_penalty: float = 0.0) -> dict[str, Any]:
    """One gradebook row; ``student`` gives student_id, last_name, first_name and email."""
    missing = [k for k in GRADEBOOK_FIELDS[:4] if k not in student]
    if missing:
        raise ValueError(f"student is missing {', '.join(missing)}")
    if not 0.0 <= late_penalty <= report.max_score:
        raise ValueError(f"late_penalty must be in [0, {report.max_score:g}], got {late_penalty}")
    row = {**{k: student[k] for k in GRADEBOOK_FIELDS[:4]}, "raw_score": report.score,
           "late_submission_penalty": late_penalty, "score": round(max(0.0, report.score - late_penalty), 6),
           "max_score": report.max_score}
    if report.variant is not None:
        row[VARIANT_FIELD] = report.variant_label()
    return row


def write_gradebook(rows: Iterable[Mapping[str, Any]]) -> str:
    """The rows as CSV text with the :data:`GRADEBOOK_FIELDS` header (formula-like text neutralised), and a
    last :data:`VARIANT_FIELD` column when some row was graded against a variant."""
    rows = list(rows)
    fields = GRADEBOOK_FIELDS + ([VARIANT_FIELD] if any(r.get(VARIANT_FIELD) for r in rows) else [])
    return write_csv(fields, ([r.get(f, "") for f in fields] for r in rows))
