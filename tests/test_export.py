"""The platform exports keep hidden results from students until the due date (issue 14, item 6).

Gradescope's rules (its autograder specification, see app/grading/export.py)
are modelled by :func:`gradescope_student_view`: a test is shown according to
its own ``visibility`` (default: the top-level one), the top-level ``output``
is shown, and the total score is withheld while any test is held back until
the due date or publication -- ``hidden`` tests do not withhold it.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace

import pytest

from app.grading.checks import CHECK_TYPES
from app.grading.export import CHECK_DESCRIPTIONS, describe_check, to_gradescope, to_prairielearn
from app.grading.report import CheckResult, Report

HELD = ("after_due_date", "after_published")


def gradescope_student_view(out: dict, after_due_date: bool = False) -> dict:
    """What a student sees of a Gradescope ``results.json`` before (or after) the due date."""
    default = out.get("visibility", "visible")
    shown = ("visible", "after_due_date") if after_due_date else ("visible",)
    withheld = HELD[1:] if after_due_date else HELD
    tests = [t for t in out["tests"] if t.get("visibility", default) in shown]
    view = {"output": out.get("output"), "tests": tests}
    if not any(t.get("visibility", default) in withheld for t in out["tests"]):
        view["score"] = out["score"]
    if out.get("stdout_visibility", "hidden") in shown:
        view["stdout"] = "shown"
    return view


def check(name, points, max_points, passed, message, visibility="visible", type_="tracking"):
    return CheckResult(name, type_, points, max_points, passed, message, visibility,
                       plot={"t": [0.0, 1.0], "series": {"e": [0.0, 0.0]}}, details={"secret_gain": 42.0})


def report(hidden_pass=True, late_pass=True, load_error=None) -> Report:
    """Visible, hidden and after_due_date checks, passing and failing; hidden messages are marked."""
    checks = (
        check("steady state", 2.0, 2.0, True, "within 1 mrad."),
        check("overshoot", 0.0, 1.0, False, "overshoots by 12 %."),
        check("payload case", 4.0 if hidden_pass else 0.0, 4.0, hidden_pass,
              f"SECRET payload 1.7 kg {'ok' if hidden_pass else 'off by 3 mrad'}", "hidden"),
        check("noise case", 0.0 if hidden_pass else 5.0, 5.0, not hidden_pass,
              f"SECRET noise std 0.02 {'off' if hidden_pass else 'ok'}", "hidden", "critically_damped_response"),
        check("fast path", 1.5 if late_pass else 0.0, 1.5, late_pass,
              f"LATER 2 of 2 speeds {'ok' if late_pass else 'failed'}", "after_due_date", "update_rate"),
        check("slow path", 0.5, 2.0, False, "LATER 1 of 4 speeds", "after_due_date", "update_rate"),
    )
    return Report("exercise_x", "Exercise X", checks, execution_time=3.5, load_error=load_error)


# -- Gradescope -----------------------------------------------------------------------------------
def test_held_back_checks_are_shown_after_the_due_date_and_withhold_the_total():
    rep = report()
    out = to_gradescope(rep)
    json.dumps(out)
    by_name = {t["name"]: t for t in out["tests"]}
    for c in rep.checks:
        # "hidden" would not withhold the total (Gradescope reserves it for tests without points)
        assert by_name[c.name]["visibility"] == ("visible" if c.visibility == "visible" else "after_due_date")
    assert out["visibility"] == "after_due_date" and out["stdout_visibility"] == "hidden"
    # the gradebook still gets the full score, carried by the top-level score
    assert out["score"] == rep.score == 8.0 and out["max_score"] == rep.max_score == 15.5
    assert sum(t["score"] for t in out["tests"]) == pytest.approx(out["score"])
    assert "score" not in gradescope_student_view(out)  # withheld until the due date


@pytest.mark.parametrize("hidden_pass, late_pass", [(True, True), (False, False), (True, False), (False, True)])
def test_nothing_about_held_back_checks_is_visible_before_the_due_date(hidden_pass, late_pass):
    """What students see before the deadline is the same whatever the hidden checks scored or said."""
    base = gradescope_student_view(to_gradescope(report()))
    view = gradescope_student_view(to_gradescope(report(hidden_pass, late_pass)))
    assert view == base
    text = json.dumps(view)
    for secret in ("SECRET", "LATER", "payload case", "noise case", "fast path", "slow path", "42"):
        assert secret not in text
    # the summary states the visible checks' points (and what the others are worth), not a total
    assert view["output"].startswith("Exercise X: visible checks 2 / 3;")
    assert "12.5 points" in view["output"]
    assert not re.search(r"\b8 / 15\.5\b", view["output"]) and "passed" not in view["output"]
    assert [t["name"] for t in view["tests"]] == ["steady state", "overshoot"]


def test_after_the_due_date_hidden_checks_show_their_result_but_never_their_message():
    rep = report(hidden_pass=False)
    view = gradescope_student_view(to_gradescope(rep), after_due_date=True)
    assert view["score"] == rep.score
    by_name = {t["name"]: t for t in view["tests"]}
    assert set(by_name) == {c.name for c in rep.checks}
    assert by_name["payload case"]["output"] == "failed (hidden test)"
    assert by_name["payload case"]["status"] == "failed" and by_name["payload case"]["score"] == 0.0
    assert by_name["noise case"]["output"] == "passed (hidden test)"
    assert "SECRET" not in json.dumps(view)
    assert by_name["fast path"]["output"] == "LATER 2 of 2 speeds ok"  # after_due_date: the full message
    assert by_name["steady state"]["output"] == "within 1 mrad."


def test_a_report_without_held_back_checks_shows_its_total():
    rep = replace(report(), checks=report().checks[:2])
    out = to_gradescope(rep)
    assert out["visibility"] == "visible" and {t["visibility"] for t in out["tests"]} == {"visible"}
    assert out["output"] == "Exercise X: 2 / 3"
    assert gradescope_student_view(out)["score"] == 2.0


def test_a_file_that_fails_to_load_says_so_without_revealing_more():
    rep = report(load_error="your file failed while loading (line 2): NameError: x")
    rep = replace(rep, checks=tuple(replace(c, points=0.0, passed=False) for c in rep.checks))
    out = to_gradescope(rep)
    assert out["output"].splitlines() == ["Exercise X: visible checks 0 / 3; 4 more checks (12.5 points) graded "
                                          "now, shown with the total after the due date",
                                          "Your file failed while loading (line 2): NameError: x"]
    assert "score" not in gradescope_student_view(out)


# -- PrairieLearn ---------------------------------------------------------------------------------
def _is_sentence(text: str) -> bool:
    return bool(re.fullmatch(r"[A-Z][^\n]*[a-z)][.]", text)) and len(text.split()) >= 5


def test_every_registered_check_type_has_a_sentence_not_its_id():
    assert set(CHECK_DESCRIPTIONS) == set(CHECK_TYPES)
    for type_id, text in CHECK_DESCRIPTIONS.items():
        assert _is_sentence(text), (type_id, text)
        assert "_" not in text and text.rstrip(".").lower() != type_id, (type_id, text)  # no identifiers


def test_prairielearn_descriptions_are_sentences_for_every_check_type():
    checks = tuple(check(f"check {i}", 1.0, 1.0, True, "ok.", type_=t) for i, t in enumerate(sorted(CHECK_TYPES)))
    out = to_prairielearn(Report("exercise_x", "Exercise X", checks))
    assert len(out["tests"]) == len(CHECK_TYPES)
    for t, c in zip(out["tests"], checks):
        assert t["description"] == CHECK_DESCRIPTIONS[c.type] and t["description"] != c.type
        assert _is_sentence(t["description"])
    # a type without a description (e.g. a newer check stored in an old report) is described by its name
    assert describe_check(check("steady state", 1.0, 1.0, True, "", type_="unknown_type")) == "Checks steady state."


def test_prairielearn_gets_the_student_view():
    rep = report()
    out = to_prairielearn(rep)
    assert out["score"] == pytest.approx(rep.score / rep.max_score)
    text = json.dumps(out)
    assert "SECRET" not in text and "LATER" not in text and "secret_gain" not in text
