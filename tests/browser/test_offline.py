"""The pages work offline: nothing is fetched from any host but the lab's own server.

Every request the browser makes to another host is recorded and aborted, as in a classroom
without internet; each page must still come up and work (its scripts, plotly and meshcat
loaded from the server, its data drawn) with no console error and no failed load.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import urlsplit

import pytest

from browser_support import wait_js

REPO = Path(__file__).resolve().parents[2]
EXERCISE = "exercise_10_10"
SOLUTION = (REPO / "solutions" / f"{EXERCISE}.py").read_text()
SLOW_MS = 150_000  # a playground run or a grading on 2 busy cores


class Guard:
    """Aborts and records every request to another host; records the server's own failed loads."""

    def __init__(self, page, server: str):
        self.own = urlsplit(server).netloc
        self.outside: list[str] = []
        self.failed: list[str] = []
        page.context.route("**/*", self._route)
        page.on("websocket", lambda ws: self.outside.append(ws.url) if self.foreign(ws.url) else None)
        page.on("requestfailed", lambda req: None if self.foreign(req.url) else self.failed.append(
            f"{req.url}: {req.failure}"))
        page.on("response", lambda r: self.failed.append(f"{r.url}: HTTP {r.status}") if r.status >= 400 else None)

    def foreign(self, url: str) -> bool:
        parts = urlsplit(url)
        return parts.scheme not in ("data", "blob", "about") and parts.netloc != self.own

    def _route(self, route) -> None:
        if self.foreign(route.request.url):
            self.outside.append(route.request.url)
            route.abort()
        else:
            route.continue_()


def _home(page, server: str) -> None:
    page.goto(f"{server}/")
    page.wait_for_selector("body[data-ready='1'] [data-section='10.9']", timeout=30_000)
    assert page.locator("[data-exercise]").count() > 0


def _playground(page, server: str) -> None:
    page.goto(f"{server}/playground#preset=programming_exercise")
    wait_js(page, "document.body.dataset.ready === '1' && window.lab && window.lab.view", timeout=30_000)
    assert page.evaluate("typeof window.MeshCat.Viewer === 'function'")
    # plotly is fetched once the page is usable, from this server too
    wait_js(page, "window.Plotly && typeof window.Plotly.react === 'function'", timeout=30_000)
    wait_js(page, "window.lab.view.viewer.scene_tree.find(['lab','robot']).children['link1'] !== undefined",
                           timeout=30_000)
    assert page.locator("canvas").count() >= 1  # meshcat's WebGL view
    page.click("#run")
    wait_js(page, "Number(document.body.dataset.runs || 0) >= 1", timeout=SLOW_MS)
    assert page.evaluate("document.getElementById('plot-error').data.length") > 0


def _exercise(page, server: str) -> None:
    page.goto(f"{server}/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    page.fill("#code", SOLUTION)
    page.click("#run-checks")
    wait_js(page, "Number(document.body.dataset.graded || 0) > 0", timeout=SLOW_MS)
    # the report's plots need plotly, which this page loads on demand
    wait_js(page, "[...document.querySelectorAll('#report .check-plot .gd')].some(g => g.data && g.data.length)",
                           timeout=30_000)
    assert page.evaluate("typeof window.Plotly.react === 'function'")


def _signin(page, server: str) -> None:
    page.goto(f"{server}/signin")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    assert page.is_visible("#signin #student_id") and page.is_visible("#signin-btn")


def _instructor(page, server: str, token: str) -> None:
    page.goto(f"{server}/instructor")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    page.fill("#token", token)
    page.click("#login-btn")
    page.wait_for_selector("body[data-instructor='1']", timeout=30_000)
    wait_js(page, "window.Plotly && typeof window.Plotly.react === 'function'", timeout=30_000)


def _docs(page, server: str) -> None:
    page.goto(f"{server}/docs")
    page.wait_for_selector(".swagger-ui .opblock", timeout=30_000)
    assert page.evaluate("typeof window.SwaggerUIBundle === 'function'")
    assert "/api/simulations" in page.inner_text(".swagger-ui")


def _redoc(page, server: str) -> None:
    page.goto(f"{server}/redoc")
    wait_js(page, "document.body.innerText.includes('/api/simulations')", timeout=30_000)
    wait_js(page, "document.body.innerText.includes('API docs by Redocly')", timeout=30_000)  # the sidebar
    assert page.evaluate("typeof window.Redoc === 'object'")


PAGES = {"home": _home, "playground": _playground, "exercise": _exercise, "signin": _signin,
         "instructor": _instructor, "docs": _docs, "redoc": _redoc}
# /redoc included: the ReDoc bundle's hard-coded logo address is replaced when served (app/api/pages.py).
@pytest.mark.parametrize("name", list(PAGES))
def test_page_works_with_no_internet(page, server, instructor_token, name: str) -> None:
    guard = Guard(page, server)
    if name == "instructor":
        _instructor(page, server, instructor_token)
    else:
        PAGES[name](page, server)
    page.wait_for_load_state("networkidle")
    page.wait_for_timeout(1500)  # late loads (images of what was just drawn, deferred scripts) must be seen too
    assert guard.outside == [], f"{name} asked other hosts for {guard.outside}"
    assert guard.failed == [], f"{name}: failed loads {guard.failed}"
    assert not page.console_errors, page.console_errors


_OUTSIDE_FETCH = "fetch('https://cdn.example.org/lib.js').catch(() => null)"
_OUTSIDE_SCRIPT = ("new Promise(r => { const s = document.createElement('script'); s.src = "
                   "'http://203.0.113.7/x.js'; s.onerror = r; document.head.append(s); })")


def test_the_guard_catches_a_request_to_another_host(browser, server) -> None:
    # the test above is only worth something if an outside request would be seen: with the pages'
    # Content-Security-Policy bypassed (it would stop these before the network), the guard sees both
    ctx = browser.new_context(bypass_csp=True)
    try:
        page = ctx.new_page()
        guard = Guard(page, server)
        page.goto(f"{server}/signin")
        page.wait_for_selector("body[data-ready='1']", timeout=30_000)
        page.evaluate(_OUTSIDE_FETCH)
        page.evaluate(_OUTSIDE_SCRIPT)
        assert guard.outside == ["https://cdn.example.org/lib.js", "http://203.0.113.7/x.js"]
    finally:
        ctx.close()


def test_the_pages_policy_stops_outside_requests_before_the_network(page, server) -> None:
    # a second line: under the CSP, script injected into a page cannot even ask another host
    guard = Guard(page, server)
    page.goto(f"{server}/signin")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    page.evaluate(_OUTSIDE_FETCH)
    page.evaluate(_OUTSIDE_SCRIPT)
    assert guard.outside == []
    refused = [e for e in page.console_errors if "Content Security Policy" in e]
    assert len(refused) >= 2, page.console_errors
