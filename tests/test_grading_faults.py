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
