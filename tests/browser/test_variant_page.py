"""A student's own numbers on the exercise page, in a real browser (issue 15).

Exercise 10.17 is stated by the book in letters; in an assignment with variants a student gets the
exercise for one system (its ``numbers/`` folder): the page says these are the student's own numbers,
the statement and the starter carry them, the functions take the state alone, "try my numbers" opens the
playground on that plant, and the answer written for those numbers passes every check. Signed out, the
same page keeps the book's letters.
"""

from __future__ import annotations

from pathlib import Path

from browser_support import painted, wait_js

from app.grading.variants import substitute_text

REPO = Path(__file__).resolve().parents[2]
EXERCISE = "exercise_10_17"
ANSWER = (REPO / "tests" / "variant_solutions" / f"{EXERCISE}.py").read_text()
STUDENT = "s401"
ASSIGNMENT = "hw-variants-1017"


def test_a_student_sees_and_answers_their_own_numbers(page, server, instructor_token, api_call, artifacts):
    res = api_call(server, "POST", "/api/instructor/roster", f"student_id,name,email\n{STUDENT},Emmy Noether,"
                   "emmy@example.edu\n", token=instructor_token, content_type="text/csv")
    code = next(s["code"] for s in res["students"] if s["student_id"] == STUDENT)
    api_call(server, "POST", "/api/instructor/assignments", {"id": ASSIGNMENT, "title": "Variants", "exercises":
             [EXERCISE], "due_at": "2040-01-01T00:00:00Z", "variants": True}, token=instructor_token)

    book = api_call(server, "GET", f"/api/exercises/{EXERCISE}")  # signed out: the book's letters
    assert book["variant"] is None and book["functions"][0]["signature"] == "alpha(x, xd, a, b, c)"

    page.goto(f"{server}/signin?next=/exercises/{EXERCISE}#student={STUDENT}&code={code}")
    page.wait_for_url(f"{server}/exercises/{EXERCISE}*", timeout=30_000)
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    mine = page.evaluate(f"fetch('/api/exercises/{EXERCISE}').then(r => r.json())")
    numbers = mine["variant"]["values"]
    assert set(numbers) == {"a", "b", "c", "k_cl"} and not mine["variant"]["book"]
    assert [f["signature"] for f in mine["functions"]] == ["alpha(x, xd)", "beta(x, xd)", "gains()", "valid(x, xd)"]

    assert page.is_visible("#variant-note") and "your own numbers" in page.inner_text("#variant-note")
    statement = page.inner_text("#statement")
    assert "Your version has numbers" in statement and page.locator("#statement math").count() > 0
    assert f"{numbers['k_cl']:g}" in statement
    starter = page.evaluate("window.labExercise.editor.value")
    assert "def alpha(x: float, xd: float)" in starter and f"{numbers['a']:g} x^2 xd xdd" in starter
    assert page.get_attribute("#try-link", "href").startswith("/playground#s=")
    assert "Try my numbers" in page.inner_text("#try-link")

    page.fill("#code", substitute_text(ANSWER, numbers))
    before = int(page.evaluate("Number(document.body.dataset.graded || 0)"))
    page.click("#run-checks")
    wait_js(page, f"Number(document.body.dataset.graded || 0) > {before}", timeout=150_000)
    visible = sum(c["points"] for c in mine["checks"])  # Run checks runs the visible ones
    assert float(page.evaluate("document.body.dataset.reportScore")) == visible, page.inner_text("#report")
    painted(page)
    page.screenshot(path=str(artifacts / "exercise-own-numbers-1280.png"), full_page=True)

    # the playground opens on the student's plant
    page.click("#try-link")
    wait_js(page, "document.body.dataset.ready === '1' && window.lab && window.lab.view", timeout=30_000)
    assert page.input_value("#model-name") == "exercise_10_17"
    assert float(page.input_value("[data-path='model.params.a']")) == numbers["a"]
    assert not page.console_errors, page.console_errors
