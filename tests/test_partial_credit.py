"""Partial credit where a teacher gives it: per term of a closed-loop equation, per factor of a
closed-form answer, per condition of a yes/no answer -- and none for a difference nothing explains.

The term and factor fits are exact algebra on sampled values, so the tests use exact
coefficients (a missing term is c = -1 to 1e-9); the graded cases use the chapter's exercises.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from app.grading import grade, load_exercise
from app.grading.expr import Term, fit_factors, fit_terms
from app.grading.references import REFERENCES

RNG = np.random.default_rng(7)
X = {k: RNG.uniform(0.5, 2.0, 40) for k in ("a", "b", "c")}
TERMS = [Term("a", "a"), Term("b^2", "b**2"), Term("c/a", "c/a"),
         Term("c (not divided by a)", "c", in_model=False, variant_of="c/a"),
         Term("a b (extra)", "a*b", in_model=False)]


def _terms_fit(got: np.ndarray):
    truth = X["a"] + X["b"] ** 2 + X["c"] / X["a"]
    basis = np.column_stack([X["a"], X["b"] ** 2, X["c"] / X["a"], X["c"], X["a"] * X["b"]])
    return fit_terms(got - truth, basis, TERMS, "your f", float(np.max(np.abs(truth))) + 1.0)


def test_each_right_term_earns_its_share():
    missing = _terms_fit(X["a"] + X["b"] ** 2)
    assert missing.share == pytest.approx(2 / 3) and missing.wrong == ["c/a"]
    assert missing.notes == ["your f misses the term c/a"]
    sign = _terms_fit(-X["a"] + X["b"] ** 2 + X["c"] / X["a"])
    assert sign.share == pytest.approx(2 / 3) and "a with the wrong sign" in sign.notes[0]


def test_a_wrong_form_costs_only_the_term_it_replaces():
    fit = _terms_fit(X["a"] + X["b"] ** 2 + X["c"])
    assert fit.share == pytest.approx(2 / 3) and fit.wrong == ["c/a"]
    assert fit.notes == ["your f has c (not divided by a) where it should have c/a"]   # no "misses c/a" beside it


def test_an_extra_term_counts_against_the_answer():
    fit = _terms_fit(X["a"] + X["b"] ** 2 + X["c"] / X["a"] + X["a"] * X["b"])
    assert fit.share == pytest.approx(2 / 3) and "a term the model does not have" in fit.notes[0]


def test_a_difference_no_term_explains_earns_nothing():
    assert _terms_fit(X["a"] + X["b"] ** 2 + np.exp(X["c"])) is None


# -- products: e = psi g cos(theta) / (m l kp), as in Exercise 10.6 --------------------------------------
P = {"psi": RNG.uniform(0.2, 1.0, 30), "g": RNG.uniform(1.0, 10.0, 30), "th": RNG.uniform(-3, 3, 30),
     "m": RNG.uniform(0.5, 3.0, 30), "l": RNG.uniform(0.3, 2.0, 30), "kp": RNG.uniform(10, 400, 30)}
FACTORS = [Term("psi", "psi"), Term("g", "g"), Term("cos(theta)", "cos(th)"), Term("1/m", "1/m"),
           Term("1/l", "1/l"), Term("1/kp", "1/kp"),
           Term("sin(theta)", "sin(th)", in_model=False, variant_of="cos(theta)")]
VALUES = [P["psi"], P["g"], np.cos(P["th"]), 1 / P["m"], 1 / P["l"], 1 / P["kp"], np.sin(P["th"])]
TRUTH = P["psi"] * P["g"] * np.cos(P["th"]) / (P["m"] * P["l"] * P["kp"])


@pytest.mark.parametrize("got,share,words", [
    (TRUTH / P["l"], 5 / 6, "the factor 1/l twice"),
    (TRUTH * P["l"], 5 / 6, "misses the factor 1/l"),
    (TRUTH * P["m"] ** 2, 5 / 6, "the factor 1/m upside down"),
    (-TRUTH, 5 / 6, "the wrong sign"),
    (2 * TRUTH, 5 / 6, "a constant factor of about 2"),
    (TRUTH * np.tan(P["th"]), 5 / 6, "sin(theta) where the answer has cos(theta)"),
    (-2 * TRUTH / P["l"], 3 / 6, "twice"),
])
def test_each_right_factor_earns_its_share(got, share, words):
    fit = fit_factors(got, TRUTH, FACTORS, VALUES, "your answer")
    assert fit is not None and fit.share == pytest.approx(share)
    assert any(words in n for n in fit.notes), fit.notes


def test_a_product_the_factors_do_not_explain_earns_nothing():
    assert fit_factors(TRUTH + 0.01, TRUTH, FACTORS, VALUES, "your answer") is None
    assert fit_factors(np.full_like(TRUTH, 0.01), TRUTH, FACTORS, VALUES, "your answer") is None  # a constant
    assert fit_factors(TRUTH * np.sign(np.sin(P["th"])), TRUTH, FACTORS, VALUES, "your answer") is None


@pytest.mark.parametrize("ex_id", ["exercise_10_6", "exercise_10_15"])
def test_the_factors_multiply_to_the_simulated_answer(ex_id):
    """The instructor's factors are the closed form the simulation measures (to its 1e-6 settling)."""
    from app.grading.expr import evaluate

    for check in load_exercise(ex_id).checks:
        if check.type != "expression":
            continue
        assert check.factors, check.name
        for case in check.cases:
            args, expected, _ = REFERENCES[check.reference](case)
            product = np.prod([evaluate(f.expr, args) for f in check.factors if f.in_model])
            assert product == pytest.approx(expected, rel=1e-5), (check.name, case)


# -- graded: the sandbox, the exercises' own checks ------------------------------------------------------
def _grade(ex_id: str, source: str, only: list[str]):
    return grade(ex_id, textwrap.dedent(source), only=only)


def test_one_wrong_term_of_the_closed_loop_costs_one_sixth():
    report = _grade("exercise_10_18", """
        import math
        def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d, m, b, c, kp, kv):
            return (thdd_d + kv * (thd_d - thd) + kp * (theta_d - theta)
                    + (-math.sin(theta) - b * thd**2 - c * thd) / m)
    """, ["closed-loop acceleration matches the true closed loop", "closed-loop acceleration at more states"])
    for c in report.checks:
        assert c.points == pytest.approx(c.max_points * 5 / 6) and not c.passed
        assert "sin(theta)/m with the wrong sign (5 of 6 terms right)" in c.message


def test_a_steady_state_answer_with_one_wrong_factor_gets_partial_credit():
    report = _grade("exercise_10_6", """
        import math
        def steady_state_error(theta, m_hat, psi_m, l, g, kp):
            return psi_m * g * math.cos(theta) / ((m_hat + psi_m) * l * kp)   # the true mass, not m_hat
        def worst_angle():
            return 0.0
    """, ["steady-state error matches the simulated arm"])
    (c,) = report.checks
    assert c.points == pytest.approx(c.max_points * 5 / 6)
    assert "where the answer has 1/m_hat (5 of 6 factors right)" in c.message


def test_numbers_fitted_to_the_cases_shown_get_no_credit_per_case():
    """An answer right at one case of a check (the formula where m_hat = 2, a number elsewhere) would
    have earned half the check per case; no factor explains it, so it earns nothing."""
    (check,) = [c for c in load_exercise("exercise_10_6").checks if c.name == "steady-state error at other parameters"]
    assert [c["m_hat"] for c in check.cases] == [2.0, 0.5]  # the right formula at the first case only
    report = _grade("exercise_10_6", """
        import math
        def steady_state_error(theta, m_hat, psi_m, l, g, kp):
            if m_hat == 2.0:
                return psi_m * g * math.cos(theta) / (m_hat * l * kp)
            return 0.01
        def worst_angle():
            return 0.0
    """, [check.name])
    (c,) = report.checks
    assert "matches" not in c.message and "factors right" not in c.message and c.points == 0.0, c.message


@pytest.mark.parametrize("valid,share,missed", [
    ("1.0 if a * xd > 0 else 0.0", 0.5, "x != 0"),
    ("1.0 if x != 0 else 0.0", 0.5, "a xd > 0"),
    ("1.0", 0.0, "x != 0"),
    ("1.0 if a * x**2 * xd > 0 else 0.0", 1.0, None),
])
def test_each_condition_of_where_the_design_is_valid_earns_its_share(valid, share, missed):
    report = _grade("exercise_10_17", f"""
        def valid(x, xd, a):
            return {valid}
    """, ["where the design is valid"])
    (c,) = report.checks
    assert c.points == pytest.approx(share * c.max_points), c.message
    if missed:
        assert f"misses the condition {missed}" in c.message


def test_a_runaway_loop_is_named_as_such_not_as_a_bad_mass():
    source = (Path(__file__).parent / "submissions" / "exercise_10_2" / "wrong_sign_cubic.py").read_text()
    report = grade("exercise_10_2", source, only=["closed loop is critically damped (simulated)"])
    (c,) = report.checks
    assert "the motion ran away" in c.message and "closed loop is unstable" in c.message
    assert "is not positive" not in c.message
