"""Unit tests of the design-exercise check types (app/grading/checks_design.py) beyond the WRONG table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.grading import grade
from app.grading.checks_design import _states, dual_rate_extra_error

ROOT = Path(__file__).resolve().parents[1]
QUESTION = "could these equations be a real system?"


def _source_10_5(choice: float, reason: int) -> str:
    src = (ROOT / "solutions" / "exercise_10_5.py").read_text()
    return (src.replace("def is_real_system():\n    return 0.0", f"def is_real_system():\n    return {choice}")
               .replace("def reason():\n    return 3", f"def reason():\n    return {reason}"))


def test_second_valid_reason_is_accepted() -> None:
    # eq. 10.49 fails at every parameter set as well: reason 4 is as good as reason 3
    (c,) = grade("exercise_10_5", _source_10_5(0.0, 4), only=[QUESTION]).checks
    assert c.passed and c.points == c.max_points


def test_reason_true_only_for_some_parameters_gets_the_choice_share() -> None:
    (c,) = grade("exercise_10_5", (ROOT / "tests/submissions/exercise_10_5/wrong_reason.py").read_text(),
                 only=[QUESTION]).checks
    assert not c.passed and c.points == pytest.approx(0.4 * c.max_points)
    assert "fails only for some parameter values" in c.message


@pytest.mark.parametrize("reason,words", [(42, "not one of the numbered reasons"), (1, "a reason for a real system"),
                                          (7, "finds 'dissipative friction' holds")])
def test_wrong_reasons_are_explained(reason: int, words: str) -> None:
    (c,) = grade("exercise_10_5", _source_10_5(0.0, reason), only=[QUESTION]).checks
    assert not c.passed and words in c.message


def test_update_rate_above_the_servo_rate_is_refused_without_simulating() -> None:
    src = (ROOT / "solutions" / "exercise_10_8.py").read_text().replace(
        "def update_rate(speed, tolerance):\n", "def update_rate(speed, tolerance):\n    return 1000.0\n")
    (c,) = grade("exercise_10_8", src, only=["update rate meets the tolerance and is not wasteful"]).checks
    assert c.points == 0 and "(0, 500] Hz" in c.message


def test_extra_error_vanishes_at_the_servo_rate_and_grows_with_the_hold() -> None:
    # Same clock, same model: at the servo rate the dual-rate law IS the single-rate law; a
    # longer hold only adds error (the rule the update_rate check relies on: monotone in the rate).
    args = ("joint", "two_link_arm", {}, [0.3, -0.8], [0.6, 0.5], 2.0)
    devs = [dual_rate_extra_error(*args, r) for r in (500.0, 125.0, 50.0)]
    assert devs[0] < 1e-12
    assert 0 < devs[1] < devs[2]


def test_sampled_states_keep_away_from_the_singularities() -> None:
    rng = np.random.default_rng(0)
    xs = _states({"theta1": (-3, 3), "theta2": (-3.1, 3.1), "thd1": (-1, 1), "thd2": (-1, 1)},
                 ("theta1", "theta2", "thd1", "thd2"), 200, rng, 0.25)
    assert xs.shape == (200, 4) and np.all(np.abs(np.sin(xs[:, 1])) >= 0.25)


def test_wrong_kinematics_cannot_hide_its_error() -> None:
    # The Cartesian error is measured with the TRUE kinematics: a law that regulates a shifted tip
    # point converges, but to the wrong place, and the check sees it.
    src = (ROOT / "solutions" / "exercise_10_4.py").read_text().replace(
        "                     l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1])])",
        "                     l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1]) + 0.02])")
    (c,) = grade("exercise_10_4", src, only=["Cartesian error critically damped at several configurations"]).checks
    assert not c.passed and "leaves the critically damped response" in c.message


def test_reason_table_names_the_plausibility_checkers_tests() -> None:
    # checks.toml reasons refer to the checker's tests by name: a rename there must fail here, not at grading
    from app.analysis.plausibility import check_plausibility
    from app.dynamics import get_model
    from app.grading.checks_design import PLAUSIBILITY_TESTS

    report = check_plausibility(get_model("exercise_10_5"), samples=10, runs=1)
    assert tuple(c.name for c in report.checks) == PLAUSIBILITY_TESTS
