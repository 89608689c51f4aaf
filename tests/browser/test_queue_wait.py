"""The exercise page shows the wait (issue 16, item 3): its place in the grading queue, then a live
progress line, then the report.

The server runs in this process (``live_server``) so that the test can hand the service a stub grader
that holds each grading until the test releases it: one grading thread, two students' submissions
ahead of the page's anonymous run (signed-in work goes first), so the page waits at position 2; then it
runs, reporting each check, and the page says which one. Screenshots: tests/browser/artifacts/.
"""

from __future__ import annotations

import re
import threading
from collections import defaultdict
from typing import Any, Callable, Iterator, Optional

import httpx
import pytest

from app.grading import Report, load_exercise
from app.grading.report import CheckResult
from app.main import create_app
from browser_support import ARTIFACTS, _require_browser, painted, wait_js
from test_api_support import live_server, settings_for, wait_until

EX = "exercise_10_10"
_EXERCISE = load_exercise(EX)
N_ALL = len(_EXERCISE.checks)
VISIBLE = [c for c in _EXERCISE.checks if c.visibility == "visible"]
TOKEN = "queue-wait-test-instructor-token-0123456789"


class HeldGrader:
    """``TAG=name`` in the source names a grading (the page's starter code has none: "page"); each grading
    waits for :meth:`release` of its name, then reports every check and waits for ``name:i`` at check i."""

    def __init__(self) -> None:
        self.started: list[str] = []
        self._gates: dict[str, threading.Event] = defaultdict(threading.Event)
        self._lock = threading.Lock()

    def release(self, *names: str) -> None:
        with self._lock:
            for n in names:
                self._gates[n].set()

    def release_all(self) -> None:
        with self._lock:
            for g in self._gates.values():
                g.set()

    def _gate(self, name: str) -> threading.Event:
        with self._lock:
            return self._gates[name]

    def __call__(self, ex: Any, source: str, only: Optional[list[str]], time_limit: Optional[float] = None,
                 progress: Optional[Callable[..., None]] = None) -> Report:
        m = re.search(r"TAG=(\w+)", source)
        tag = m.group(1) if m else "page"
        self.started.append(tag)
        assert self._gate(tag).wait(120), f"{tag} was never released"
        checks = [c for c in ex.checks if only is None or c.name in only]
        out = []
        for i, c in enumerate(checks):
            if progress is not None:
                progress(i, len(checks), c.name)
            assert self._gate(f"{tag}:{i}").wait(120), f"{tag} check {i} was never released"
            out.append(CheckResult(c.name, c.type, float(c.points), float(c.points), True, "ok", c.visibility))
        return Report(ex.id, ex.meta.title, tuple(out), 0.01)


@pytest.fixture(scope="module")
def held_server(tmp_path_factory) -> Iterator[tuple[str, Any, HeldGrader]]:
    _require_browser()
    tmp = tmp_path_factory.mktemp("queue_wait")
    app = create_app(settings_for(tmp, workers=1, grading_threads=1, instructor_token=TOKEN, resume_jobs=False))
    with live_server(app.state.settings, app) as url:
        svc = app.state.course
        grader = HeldGrader()
        svc.gradings.grader = grader
        try:
            yield url, svc, grader
        finally:
            grader.release_all()


def _new_student(url: str, sid: str) -> str:
    """A student added through the roster API; their access code."""
    inst = {"Authorization": f"Bearer {TOKEN}"}
    r = httpx.post(f"{url}/api/instructor/roster", content=f"student_id,name,email\n{sid},Student {sid},{sid}@x.org\n",
                   headers={**inst, "content-type": "text/csv"}, timeout=30)
    return r.json()["students"][0]["code"]


def _student_token(url: str, sid: str) -> str:
    code = _new_student(url, sid)
    with httpx.Client(base_url=url, timeout=30) as c:
        login = c.post("/api/auth/login", json={"student_id": sid, "code": code}).json()
        return c.post("/api/auth/token", headers={"X-CSRF-Token": login["csrf_token"]}).json()["token"]


def _submit_async(url: str, token: str, tag: str) -> dict:
    r = httpx.post(f"{url}/api/exercises/{EX}/submissions?wait=false", json={"source": f"# TAG={tag}\n"},
                   headers={"Authorization": f"Bearer {token}"}, timeout=30)
    assert r.status_code == 202, r.text
    return r.json()


def _all(tag: str) -> list[str]:
    """The gate of a grading and of each of its checks."""
    return [tag] + [f"{tag}:{i}" for i in range(N_ALL)]


def _status_text(page: Any) -> str:
    return page.evaluate("document.getElementById('status').textContent")


def test_page_shows_queue_position_then_progress_then_the_report(held_server, page):
    url, svc, grader = held_server
    first = _submit_async(url, _student_token(url, "q1"), "first")
    wait_until(lambda: "first" in grader.started, 30, "the first submission started")
    second = _submit_async(url, _student_token(url, "q2"), "second")
    assert second["position"] == 1

    page.goto(f"{url}/exercises/{EX}")
    wait_js(page, "document.body.dataset.ready === '1'", timeout=30_000)
    page.click("#run-checks")
    wait_js(page, "document.body.dataset.gradingState === 'queued'", timeout=30_000)
    wait_js(page, "document.getElementById('status').textContent.includes('position 2 in the queue')",
            timeout=30_000)
    text = _status_text(page)
    assert re.search(r"Waiting: position 2 in the queue, about \d+ s", text), text
    assert page.locator("#run-checks").is_disabled() and page.locator("#submit").is_disabled()
    ARTIFACTS.mkdir(exist_ok=True)
    painted(page)
    page.locator(".ex-right").screenshot(path=str(ARTIFACTS / "queue_wait_position.png"))

    grader.release(*_all("first"))
    wait_js(page, "document.getElementById('status').textContent.includes('position 1 in the queue')",
            timeout=30_000)
    grader.release(*_all("second"), "page")
    n = len(VISIBLE)
    wait_js(page, f"document.getElementById('status').textContent.includes('Running check 1 of {n}')",
            timeout=30_000)
    assert f"Running check 1 of {n}: {VISIBLE[0].name}" in _status_text(page)
    grader.release("page:0")
    wait_js(page, f"document.getElementById('status').textContent.includes('Running check 2 of {n}')",
            timeout=30_000)
    assert f"Running check 2 of {n}: {VISIBLE[1].name}" in _status_text(page)
    painted(page)
    page.locator(".ex-right").screenshot(path=str(ARTIFACTS / "queue_wait_running.png"))

    before = int(page.evaluate("Number(document.body.dataset.graded || 0)"))
    grader.release(*_all("page"))
    wait_js(page, f"Number(document.body.dataset.graded || 0) > {before}", timeout=30_000)
    assert _status_text(page) == "Visible checks done (not recorded)."
    assert page.evaluate("document.body.dataset.reportScore") == f"{sum(c.points for c in VISIBLE):g}"
    note = page.locator("#grading-note").inner_text()
    assert "anonymous runs get 10 s" in note, note
    painted(page)
    page.locator(".ex-right").screenshot(path=str(ARTIFACTS / "queue_wait_done.png"))
    assert not page.console_errors, page.console_errors
    for g in (first, second):
        st = httpx.get(f"{url}{g['status_url']}", headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30).json()
        assert st["state"] == "done" and st["result"]["score"] == _EXERCISE.max_score


def test_page_says_which_limit_when_the_client_has_a_run_in_flight(held_server, page):
    url, svc, grader = held_server
    # an anonymous run from this address (the page's too: 127.0.0.1) is held in the queue
    r = httpx.post(f"{url}/api/exercises/{EX}/run?wait=false", json={"source": "# TAG=other\n"}, timeout=30)
    assert r.status_code == 202, r.text
    try:
        page.goto(f"{url}/exercises/{EX}")
        wait_js(page, "document.body.dataset.ready === '1'", timeout=30_000)
        page.click("#run-checks")
        box = page.locator("#action-error")
        box.wait_for(state="visible", timeout=30_000)
        assert "one anonymous run at a time per client address" in box.inner_text(), box.inner_text()
        assert not page.locator("#run-checks").is_disabled()  # the page is usable again
        page.locator(".ex-right").screenshot(path=str(ARTIFACTS / "queue_wait_refused.png"))
    finally:
        grader.release("other", *_all("other"))
    wait_until(lambda: svc.gradings.queue.stats()["running"] == 0, 30, "the held run ended")


def test_signed_in_submission_through_the_queue_is_recorded(held_server, page):
    url, svc, grader = held_server
    code = _new_student(url, "q3")
    grader.release("page", *_all("page"))  # the starter code's grading goes through
    page.goto(f"{url}/signin?next=/exercises/{EX}#student=q3&code={code}")
    page.wait_for_url(f"{url}/exercises/{EX}*", timeout=30_000)
    wait_js(page, "document.body.dataset.ready === '1'", timeout=30_000)
    before = int(page.evaluate("Number(document.body.dataset.graded || 0)"))
    page.click("#submit")
    wait_js(page, f"Number(document.body.dataset.graded || 0) > {before}", timeout=30_000)
    assert _status_text(page) == "Submitted and graded.", page.locator("#action-error").inner_text()
    assert page.evaluate("document.body.dataset.reportScore") == f"{_EXERCISE.max_score:g}"
    assert page.locator("#grading-note").count() == 0  # signed in: the exercise's own time limit
    page.locator("#subs table tbody tr").first.wait_for(timeout=30_000)
    assert page.locator("#subs table tbody tr").count() == 1
    assert not page.console_errors, page.console_errors


def test_page_without_progress_reports_shows_running_and_the_estimate(held_server, page):
    """The default grader (app.grading.grade) reports no progress per check: the page says how many checks
    run and about how long is left."""
    url, svc, grader = held_server
    release = threading.Event()

    def quiet(ex: Any, source: str, only: Optional[list[str]]) -> Report:  # no ``progress``, like grade()
        assert release.wait(120)
        return Report(ex.id, ex.meta.title, ())

    svc.gradings.grader = quiet
    try:
        page.goto(f"{url}/exercises/{EX}")
        wait_js(page, "document.body.dataset.ready === '1'", timeout=30_000)
        page.click("#run-checks")
        wait_js(page, "document.body.dataset.gradingState === 'running'", timeout=30_000)
        text = _status_text(page)
        assert re.match(rf"Running {len(VISIBLE)} checks(, about \d+ s left)?", text), text
        painted(page)
        page.locator(".ex-right").screenshot(path=str(ARTIFACTS / "queue_wait_running_no_progress.png"))
        release.set()
        wait_js(page, "document.getElementById('status').textContent.startsWith('Visible checks done')",
                timeout=30_000)
    finally:
        release.set()
        svc.gradings.grader = grader
