"""The course pages in a real browser: exercise page, sign-in, submissions, the instructor's tools.

Grading uses Exercise 10.10 (a one-coordinate system, a few seconds per submission). The reference
solution is read from ``solutions/`` by the test itself -- the server never serves it -- and the
wrong one from ``tests/submissions/``. Screenshots go to tests/browser/artifacts/.
"""

from __future__ import annotations

import csv
import io
import re
import time
import zipfile
from pathlib import Path

import pytest

from browser_support import wait_js

REPO = Path(__file__).resolve().parents[2]
EXERCISE = "exercise_10_10"
SOLUTION = (REPO / "solutions" / f"{EXERCISE}.py").read_text()
WRONG = (REPO / "tests" / "submissions" / EXERCISE / "constant_wrong_sign.py").read_text()
#: Raises in alpha, on line 6 of the file: the report must name that line and the editor mark it.
RAISES = '''"""Raises: alpha divides by zero."""
import math


def alpha(x, xd):
    return 2.0 / (x - x)


def beta(x, xd):
    return 5.0 * x * xd - 12.0


def gains():
    return 20.0, 2.0 * math.sqrt(20.0)
'''
RAISES_LINE = 6
GRADE_TIMEOUT_MS = 150_000


@pytest.fixture(scope="module")
def students(server, instructor_token, api_call) -> dict[str, str]:
    """Two students created through the API (roster import with the instructor token): id -> access code."""
    roster = "student_id,name,email\ns101,Ada Lovelace,ada@example.edu\ns102,Alan Turing,alan@example.edu\n"
    res = api_call(server, "POST", "/api/instructor/roster", roster, token=instructor_token, content_type="text/csv")
    codes = {s["student_id"]: s["code"] for s in res["students"] if s.get("code")}
    assert set(codes) == {"s101", "s102"}, res
    return codes


def _sign_in(page, server, sid, code, next_path="/"):
    page.goto(f"{server}/signin?next={next_path}#student={sid}&code={code}")
    page.wait_for_url(f"{server}{next_path}*", timeout=30_000)


def _open_exercise(page, server, exercise=EXERCISE):
    page.goto(f"{server}/exercises/{exercise}")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)


def _code(page) -> str:
    """The text in the exercise page's code editor (CodeMirror: read through the page's editor object)."""
    return page.evaluate("window.labExercise.editor.value")


def _grade(page, button: str) -> None:
    before = int(page.evaluate("Number(document.body.dataset.graded || 0)"))
    page.click(button)
    # while grading: the buttons are disabled and a spinner with the elapsed time shows
    wait_js(page, f"Number(document.body.dataset.graded || 0) > {before}", timeout=GRADE_TIMEOUT_MS)


def test_exercise_page_usable_and_accessible(page, server, artifacts):
    _open_exercise(page, server)
    # the statement's math is MathML rendered by the server; the checks are listed, the hidden one counted
    assert page.locator("#statement math").count() > 0
    assert "alpha and beta cancel the model" in page.inner_text("#checks")
    assert "1 hidden check" in page.inner_text("#hidden-note")
    # the starter code is in the editor (CodeMirror), highlighted, with line numbers
    assert page.locator("#editor .cm-editor #code.cm-content").count() == 1
    code = _code(page)
    assert "def alpha(x: float, xd: float)" in code
    assert page.locator("#editor .tok-kw").count() > 3
    assert page.inner_text("#editor .cm-lineNumbers").split()[:3] == ["1", "2", "3"]
    # anonymous: Submit says sign-in is needed, with a link
    assert "sign-in" in page.inner_text("#signin-note")
    # every control is labelled
    unlabelled = page.evaluate("""() => [...document.querySelectorAll('input, select, textarea, button')]
        .filter(e => e.offsetParent !== null)
        .filter(e => !(e.labels && e.labels.length) && !e.getAttribute('aria-label') && !(e.textContent || '').trim())
        .map(e => e.id || e.outerHTML.slice(0, 80))""")
    assert unlabelled == []
    # Tab indents inside the editor (4 spaces to the next stop); Escape then Tab leaves it for the buttons
    page.fill("#code", "def f():\nreturn 1\n")
    page.focus("#code")
    page.evaluate("window.labExercise.editor.view.dispatch({selection: {anchor: 9}})")
    page.keyboard.press("Tab")
    assert _code(page) == "def f():\n    return 1\n"
    page.keyboard.press("Shift+Tab")
    assert _code(page) == "def f():\nreturn 1\n"
    page.keyboard.press("Escape")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "run-checks"
    # the code is kept in the browser (saved shortly after the last edit): a reload restores it
    wait_js(page, f"localStorage.getItem('lab.code.{EXERCISE}') === 'def f():\\nreturn 1\\n'")
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    assert _code(page) == "def f():\nreturn 1\n"
    page.evaluate(f"localStorage.removeItem('lab.code.{EXERCISE}')")
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    page.screenshot(path=str(artifacts / "exercise-1280.png"), full_page=True)
    page.set_viewport_size({"width": 800, "height": 900})
    assert page.evaluate("document.documentElement.scrollWidth") <= 800
    page.screenshot(path=str(artifacts / "exercise-800.png"), full_page=True)
    assert not page.console_errors, page.console_errors


def test_anonymous_submit_asks_for_sign_in(page, server):
    _open_exercise(page, server)
    page.click("#submit")
    box = page.locator("#action-error")
    assert box.is_visible() and "sign in" in box.inner_text().lower()
    assert box.locator("a[href^='/signin']").count() == 1
    # running the visible checks needs no sign-in; the hidden check is only announced
    page.fill("#code", SOLUTION)
    _grade(page, "#run-checks")
    assert page.locator("#report .check.passed").count() == 3
    assert "run only when you submit" in page.inner_text("#report .hidden-summary")
    page.evaluate(f"localStorage.removeItem('lab.code.{EXERCISE}')")
    assert not page.console_errors, page.console_errors


def test_a_lyapunov_exercise_draws_the_level_sets_of_the_students_own_v(page, server, artifacts):
    """Issue 19: on a "prove stable" exercise the decrease check draws the level sets of the v handed in over a
    joint's state plane (a slice through the equilibrium for the two-link arm) with red crosses where it rises
    along the true closed loop: the energy of Example 10.6, wrong for Exercise 10.13, rises at many states."""
    _open_exercise(page, server, "exercise_10_13")
    page.fill("#code", (REPO / "tests" / "submissions" / "exercise_10_13" / "energy_v_of_example_10_6.py").read_text())
    _grade(page, "#run-checks")
    check = page.locator("#report .check", has_text="vdot <= 0")
    assert check.count() == 1 and "failed" in check.get_attribute("class")
    wait_js(page, "[...document.querySelectorAll('#report .check-plot .gd')].some(g => g.data && "
                  "g.data.some(t => t.type === 'contour'))", timeout=30_000)
    kinds = page.evaluate("[...document.querySelectorAll('#report .check-plot .gd')].flatMap(g => (g.data || [])"
                          ".map(t => t.name))")
    assert "level sets of your v" in kinds and "v rises here (v̇ > 0)" in kinds, kinds
    assert "level sets of your v over theta" in check.inner_text()
    check.scroll_into_view_if_needed()
    check.screenshot(path=str(artifacts / "exercise-10-13-level-sets-1280.png"))
    page.evaluate("localStorage.removeItem('lab.code.exercise_10_13')")
    assert not page.console_errors, page.console_errors


def test_student_submits_reference_solution_full_marks(page, server, students, artifacts):
    _sign_in(page, server, "s101", students["s101"], f"/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']")
    assert "Ada Lovelace" in page.inner_text("#whoami")
    page.fill("#code", SOLUTION)
    _grade(page, "#submit")
    assert page.locator("#action-error").is_hidden(), page.inner_text("#action-error")
    report = page.locator("#report .report")
    score, max_score = float(report.get_attribute("data-score")), float(report.get_attribute("data-max"))
    assert max_score == 12.0 and score == max_score, (score, max_score)
    assert page.locator("#report .check.failed, #report .check.partial").count() == 0
    # the hidden check is counted, its details are not shown
    assert "Hidden checks: 1 of 1 passed" in page.inner_text("#report .hidden-summary")
    # the simulated-response check has a plot of the student's error against the expected one
    wait_js(page, "[...document.querySelectorAll('#report .check-plot .gd')].some(g => g.data && g.data.length >= 2)",
                           timeout=30_000)
    # the submission is listed
    page.wait_for_selector("#subs table.subs tbody tr")
    assert "12 / 12" in page.inner_text("#subs")
    page.screenshot(path=str(artifacts / "exercise-full-marks-1280.png"), full_page=True)
    # the chapter map shows the score for this student
    page.goto(f"{server}/")
    page.wait_for_selector("body[data-ready='1']")
    assert "12 / 12" in page.inner_text(f"[data-exercise='{EXERCISE}']")
    assert "not tried" in page.inner_text("[data-exercise='exercise_10_1']")
    page.screenshot(path=str(artifacts / "home-signed-in-1280.png"), full_page=True)
    assert not page.console_errors, page.console_errors


def test_wrong_solution_message_and_error_line(page, server, students, artifacts):
    _sign_in(page, server, "s102", students["s102"], f"/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']")
    page.fill("#code", WRONG)
    _grade(page, "#run-checks")
    failed = page.locator("#report [data-check='alpha and beta cancel the model']")
    assert "failed" in failed.get_attribute("class") or "partial" in failed.get_attribute("class")
    assert "wrong sign" in failed.inner_text()
    assert "not recorded" in page.inner_text("#report .score")
    page.screenshot(path=str(artifacts / "exercise-wrong-1280.png"), full_page=True)

    # a submission that raises: the report names the line and the editor marks it
    page.fill("#code", RAISES)
    _grade(page, "#submit")
    assert f"line {RAISES_LINE}" in page.inner_text("#report")
    assert page.inner_text("#editor .cm-lineNumbers .cm-error-gutter") == str(RAISES_LINE)
    assert page.locator("#editor .cm-line.cm-error-line").inner_text().strip() == "return 2.0 / (x - x)"
    page.click(f"#report button:has-text('Show line {RAISES_LINE}')")
    assert page.evaluate("document.activeElement.id") == "code"
    page.wait_for_selector("#subs table.subs tbody tr")
    # an earlier submission opens with its report
    page.click("#subs button:has-text('View')")
    page.wait_for_selector("#report button:has-text('Load this submission')")
    page.screenshot(path=str(artifacts / "exercise-error-line-1280.png"), full_page=True)
    assert not page.console_errors, page.console_errors


def test_example_opens_guided_demo_in_playground(page, server, artifacts):
    _open_exercise(page, server, "example_10_1")
    assert page.is_visible("#example-box") and page.is_hidden("#code-box")
    href = page.get_attribute("#open-playground", "href")
    assert href.startswith("/playground#s=")
    page.screenshot(path=str(artifacts / "example-1280.png"), full_page=True)
    page.click("#open-playground")
    wait_js(page, "document.body.dataset.ready === '1' && window.lab && window.lab.view", timeout=30_000)
    scenario = page.evaluate("window.lab.buildScenario()")
    assert scenario["model"]["name"] == page.evaluate("document.getElementById('model-name').value")
    assert not page.console_errors, page.console_errors


def _batch_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr(f"b201/{EXERCISE}.py", SOLUTION)
        z.writestr(f"b202/{EXERCISE}.py", WRONG)
    return buf.getvalue()


def test_instructor_roster_batch_gradebook_csv(page, server, instructor_token, artifacts, tmp_path: Path):
    page.goto(f"{server}/instructor")
    page.wait_for_selector("body[data-ready='1']")
    # a wrong token: the message is next to the field
    page.fill("#token", "not-the-token-at-all")
    page.click("#login-btn")
    page.wait_for_selector("[data-field='instructor_token'].invalid")
    assert "not the instructor token" in page.inner_text("#err-instructor_token")
    page.fill("#token", instructor_token)
    page.click("#login-btn")
    page.wait_for_selector("body[data-instructor='1']", timeout=30_000)

    # roster import: the access codes are shown once, with sign-in links
    page.fill("#roster-text", "student_id,last_name,first_name,email\nb201,Hopper,Grace,grace@example.edu\n"
                              "b202,Noether,Emmy,emmy@example.edu\nb203,Hamilton,Margaret,margaret@example.edu\n")
    page.click("#roster-btn")
    page.wait_for_selector("#codes-table tbody tr")
    assert page.locator("#codes-table tbody tr").count() == 3  # b203 hands nothing in: a blank gradebook cell
    assert page.locator("#codes-table a[href*='/signin#student=b201&code=']").count() == 1
    page.screenshot(path=str(artifacts / "instructor-roster-1280.png"), full_page=True)

    # batch: upload a zip, watch the progress bar, see the results
    zpath = tmp_path / "batch.zip"
    zpath.write_bytes(_batch_zip())
    page.set_input_files("#batch-file", str(zpath))
    t0 = time.monotonic()
    page.click("#batch-btn")
    page.wait_for_selector("#batch-progress:not([hidden])", timeout=30_000)
    wait_js(page, "document.body.dataset.batchStatus", timeout=GRADE_TIMEOUT_MS)
    assert page.evaluate("document.body.dataset.batchStatus") == "done"
    assert page.evaluate("[document.getElementById('batch-bar').value, document.getElementById('batch-bar').max]") == [2, 2]
    results = page.inner_text("#batch-results")
    assert "b201" in results and "b202" in results
    print(f"batch of 2 graded in the browser in {time.monotonic() - t0:.1f} s")

    # the gradebook lists the batch's scores; the CSV downloads
    wait_js(page, "document.querySelector('#grades table') && document.querySelector('#grades').innerText.includes('b201')")
    with page.expect_download() as dl:
        page.click("#grades-csv")
    csv_path = artifacts / "gradebook.csv"
    dl.value.save_as(str(csv_path))
    rows = list(csv.DictReader(io.StringIO(csv_path.read_text())))
    by_id = {r["student_id"]: r for r in rows}
    assert {"b201", "b202"} <= set(by_id)
    assert float(by_id["b201"][EXERCISE]) == 12.0
    assert float(by_id["b202"][EXERCISE]) < 12.0
    assert by_id["b203"][EXERCISE] == ""  # not submitted: blank, as Gradescope and PrairieLearn leave it

    # an assignment: a missing due date is reported next to its field; then created, with its own CSV
    page.click("#assign-details summary")
    page.fill("#a-id", "hw1")
    page.fill("#a-title", "Homework 1")
    page.check(f"#a-exercises input[value='{EXERCISE}']")  # checkboxes, not a Ctrl/Shift multi-select
    page.fill("#a-submission_limit", "5")
    page.click("#assign-btn")
    assert "due date" in page.inner_text("#err-a-due_at")
    page.fill("#a-due_at", "2099-06-30T23:59")
    page.fill("#a-per_day", "7")  # not a share: the server's message goes next to the field
    page.click("#assign-btn")
    page.wait_for_selector("[data-field='a-per_day'].invalid .error:not(:empty)")
    assert "1" in page.inner_text("#err-a-per_day")
    page.fill("#a-per_day", "0.1")
    page.click("#assign-btn")
    page.wait_for_selector("[data-assignment='hw1']")
    # the form is cleared for the next assignment
    assert page.input_value("#a-id") == "" and page.locator("#a-exercises input:checked").count() == 0
    # readable headers with points; a student who handed nothing in has a dash, not 0
    wait_js(page, "document.querySelector('#grades table thead').innerText.includes('Homework 1 – score (12 pts)')")
    heads = page.locator("#grades table thead th")
    assert "hw1:late_submission_penalty" not in page.inner_text("#grades table thead")
    assert heads.nth(heads.count() - 1).inner_text() == "Total"
    b203 = page.locator("#grades tbody tr", has_text="b203")
    assert b203.locator("td.blank").count() >= 1 and b203.locator("td.blank").first.inner_text() == "—"
    # the last column is on screen or reachable by scrolling the table, never cut off
    wrap = page.evaluate("(() => { const w = document.getElementById('grades'); const r = w.getBoundingClientRect();"
                         " return [r.right, w.scrollWidth, w.clientWidth, document.documentElement.clientWidth]; })()")
    assert wrap[0] <= wrap[3] + 1, wrap
    page.locator("#grades").screenshot(path=str(artifacts / "instructor-gradebook-1280.png"))
    with page.expect_download() as dl:
        page.click("[data-assignment='hw1'] a:has-text('gradebook CSV')")
    hw1 = list(csv.reader(io.StringIO(Path(dl.value.path()).read_text())))
    assert hw1[0] == ["student_id", "last_name", "first_name", "email", "raw_score", "late_submission_penalty", "score", "max_score"]

    # near-identical submissions: s101 (signed in, reference solution) and b201 (batch, the same file)
    page.select_option("#sim-exercise", EXERCISE)
    page.click("#sim-btn")
    page.wait_for_selector("#sim table tbody tr")
    assert {"s101", "b201"} <= set(page.inner_text("#sim table tbody tr").split())

    # one student's submissions, with code, report and export links
    page.select_option("#student-pick", "b202")
    page.click("#student-btn")
    page.wait_for_selector("#student-subs details")
    page.click("#student-subs details summary")
    page.wait_for_selector("#student-subs .codebox")
    assert "12.0" in page.inner_text("#student-subs .codebox")  # the wrong sign of the constant force
    assert "wrong sign" in page.inner_text("#student-subs .report")
    # the full report (the instructor sees the hidden check too) with the response plots drawn
    assert page.locator("#student-subs .check").count() == 4
    wait_js(page, "[...document.querySelectorAll('#student-subs .check-plot .gd')].every(g => g.data && g.data.length >= 2)",
                           timeout=30_000)
    href = page.get_attribute("#student-subs a:has-text('Gradescope JSON')", "href")
    gs = page.evaluate("async (u) => (await fetch(u)).json()", href)
    assert "tests" in gs and "score" in gs
    page.screenshot(path=str(artifacts / "instructor-1280.png"), full_page=True)
    page.set_viewport_size({"width": 800, "height": 900})
    # plotly follows the window's size (debounced): wait for the page to fit, on state
    wait_js(page, "document.documentElement.scrollWidth <= 800", timeout=10_000)
    page.screenshot(path=str(artifacts / "instructor-800.png"), full_page=True)
    # Chromium logs the answers to the wrong token (401) and to the bad late penalty (422) itself
    unexpected = [e for e in page.console_errors if "status of 401" not in e and "status of 422" not in e]
    assert not unexpected, unexpected


def test_student_sees_assignment_due_date_and_limit(page, server, students):
    _sign_in(page, server, "s101", students["s101"], f"/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']")
    text = page.inner_text("#assignment")
    assert "Homework 1" in text and "2099" in text and "submissions left" in text, text
    # a submission counts against the limit at once, without a reload
    left = int(re.search(r"(\d+) submissions? left", text).group(1))
    page.fill("#code", WRONG)
    _grade(page, "#submit")
    wait_js(page, f"document.getElementById('assignment').textContent.includes('{left - 1} submission')",
            timeout=10_000)
    assert not page.console_errors, page.console_errors


def test_block_diagram_and_unknown_exercise(page, server, artifacts):
    _open_exercise(page, server, "exercise_10_3")
    assert page.is_visible("#diagram-box") and page.locator("#diagram svg").count() == 1
    box = page.locator("#diagram svg").bounding_box()
    assert box["width"] > 200 and box["height"] > 50, box
    page.screenshot(path=str(artifacts / "exercise-diagram-1280.png"), full_page=True)
    assert not page.console_errors, page.console_errors
    page.goto(f"{server}/exercises/no_such_exercise")
    page.wait_for_selector("#load-error:not([hidden])")
    assert "no_such_exercise" in page.inner_text("#load-error")


def test_sign_in_form_reports_a_wrong_code_next_to_the_field(page, server, students, artifacts):
    page.goto(f"{server}/signin?next=/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']")
    assert page.evaluate("document.activeElement.id") == "student_id"
    page.click("#signin-btn")  # empty: both fields say what is missing, without a request
    assert "student ID" in page.inner_text("#err-student_id") and "access code" in page.inner_text("#err-code")
    page.fill("#student_id", "s101")
    page.fill("#code", "wrong-code")
    page.keyboard.press("Enter")
    page.wait_for_selector("[data-field='code'].invalid .error:not(:empty)")
    assert "do not match" in page.inner_text("#err-code")
    assert page.get_attribute("#code", "aria-invalid") == "true"
    page.screenshot(path=str(artifacts / "signin-error-1280.png"), full_page=True)
    page.fill("#code", students["s101"])
    page.keyboard.press("Enter")
    page.wait_for_url(f"{server}/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']")
    assert "s101" in page.inner_text("#whoami")
    # in a long file, a marked error line far down is scrolled into view, its line number beside it
    page.fill("#code", "\n".join(f"x{i} = {i}" for i in range(200)))
    page.evaluate("window.labExercise.editor.markError(180)")
    wait_js(page, "document.querySelector('#editor .cm-scroller').scrollTop > 1000", timeout=10_000)
    assert page.locator("#editor .cm-line.cm-error-line").inner_text() == "x179 = 179"
    assert page.inner_text("#editor .cm-error-gutter") == "180"
    page.evaluate(f"localStorage.removeItem('lab.code.{EXERCISE}')")
    unexpected = [e for e in page.console_errors if "status of 401" not in e]  # the wrong code's answer
    assert not unexpected, unexpected


# -- wall-clock goals: deselected by default, run with pytest -m timing ----------------------------

@pytest.mark.timing
def test_pages_usable_within_goal(page, server, students):
    """The goal: usable within 1.5 s in headless Chromium, measured in the page from navigation start
    (about 0.3 s idle): the exercise page for a visitor, and the home page for a signed-in student,
    whose chapter map carries the statuses."""
    page.goto(f"{server}/api/health")  # warm the browser: the measure is the page, not Chromium's start-up
    _open_exercise(page, server)
    ready_ms = float(page.evaluate("document.body.dataset.readyMs"))
    slow = page.evaluate("""performance.getEntriesByType('resource').filter(e => e.duration > 100)
        .map(e => `${new URL(e.name).pathname} ${Math.round(e.startTime)}+${Math.round(e.duration)} ms`)""")
    print(f"exercise page: usable {ready_ms:.0f} ms after navigation start (slow requests: {slow})")
    assert ready_ms < 1500, f"exercise page took {ready_ms:.0f} ms"
    _sign_in(page, server, "s102", students["s102"])
    page.wait_for_selector("body[data-ready='1'] [data-exercise]")
    page.reload()  # the measured visit: signed in, statuses fetched
    page.wait_for_selector("body[data-ready='1'] [data-exercise]")
    home_ms = float(page.evaluate("document.body.dataset.readyMs"))
    print(f"home page (signed-in student, with statuses): usable {home_ms:.0f} ms after navigation start")
    assert home_ms < 1500, f"home page took {home_ms:.0f} ms"
