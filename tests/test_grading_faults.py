"""Grader faults fail closed: a check the grader cannot evaluate is never a free pass."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from app.grading import grade, load_exercise
from app.grading import checks as checks_mod
from app.grading.runner import SubprocessRunner

ROOT = Path(__file__).resolve().parents[1]
PULSE = "suppresses a force pulse on mass 1"  # exercise_10_7: tracking with reference_controller + max_deviation


@pytest.fixture(scope="module")
def ex107():
    return load_exercise("exercise_10_7")


@pytest.fixture(scope="module")
def solution() -> str:
    return (ROOT / "solutions" / "exercise_10_7.py").read_text()


def test_max_deviation_check_passes_with_a_working_reference(ex107, solution) -> None:
    check = next(c for c in ex107.checks if c.name == PULSE)
    assert check.max_deviation is not None and check.reference_controller is not None
    (c,) = grade(ex107, solution, runner=SubprocessRunner(), only=[PULSE]).checks
    assert c.passed and c.points == c.max_points, c.message


@pytest.mark.parametrize("breakage", ["diverged", "truncated"])
def test_max_deviation_check_fails_closed_when_the_reference_run_fails(ex107, solution, monkeypatch,
                                                                      breakage: str) -> None:
    real = checks_mod.simulate_trusted

    def broken_reference(*args, **kwargs):
        res = real(*args, **kwargs)
        if kwargs.get("controller_obj") is not None:  # the student's own run stays as it is
            return res
        if breakage == "diverged":
            return replace(res, status="diverged", message="RuntimeError: reference blew up at t = 0.5 s")
        return replace(res, t=res.t[:10], q=res.q[:10], q_d=res.q_d[:10])

    monkeypatch.setattr(checks_mod, "simulate_trusted", broken_reference)
    (c,) = grade(ex107, solution, runner=SubprocessRunner(), only=[PULSE]).checks
    assert not c.passed and c.points == 0.0
    assert c.details.get("reason") == "grader_error"
    assert "not your fault" in c.message and "instructor" in c.message
    error = c.details["error"]
    assert "trusted reference run failed" in error and "max_deviation could not be evaluated" in error
    assert ("reference blew up" if breakage == "diverged" else "10 ticks instead of") in error


def test_a_file_that_fails_to_load_is_told_so_once_in_one_sentence():
    # no stacked prefixes ("Your file could not be used: your file could not be loaded: your file failed ...")
    from app.grading import grade
    from app.grading.export import to_gradescope, to_prairielearn

    report = grade("exercise_10_10", "import math\nx = undefined_name + 1\n")
    assert report.score == 0.0
    assert report.load_error.startswith("your file failed while loading (line 2): NameError"), report.load_error
    texts = [report.to_text(), to_gradescope(report)["output"], to_prairielearn(report)["message"]]
    for text in texts:
        for line in text.lower().splitlines():
            assert line.count("your file") <= 1 and "could not be" not in line, text
    assert to_prairielearn(report)["message"].startswith("Your file failed while loading (line 2)")


def test_steady_state_feedback_says_how_far_off_without_the_expected_number():
    # the visible message used to print the simulated value itself ("the arm rests with e = 0.0474456"),
    # which a student could copy into a lookup table
    from app.grading import grade, load_exercise
    from app.grading.checks import _how_far_off

    assert _how_far_off(2.0, 1.0) == "about 100% too large in size"
    assert _how_far_off(0.5, 1.0) == "about 50% too small in size"
    assert _how_far_off(-0.5, 1.0) == "it has the wrong sign"
    assert _how_far_off(0.0, 1.0) == "it should not be zero here"
    ex = load_exercise("exercise_10_15")
    src = (ROOT / "tests" / "submissions" / "exercise_10_15" / "sine_not_cosine.py").read_text()
    report = grade(ex, src, only=["steady-state error matches the simulated arm"])
    msg = report.checks[0].message
    assert "rests with e =" not in msg and "0.0474456" not in msg and "too small in size" in msg, msg
    zero = "def steady_state_error(theta, m, l, g, kp):\n    return 0.0\n"
    msg = grade(ex, zero, only=["steady-state error matches the simulated arm"]).checks[0].message
    assert "-0 times" not in msg and "0 times" not in msg and "should not be zero" in msg, msg
