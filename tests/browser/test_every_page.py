"""Every page at the two sizes students and instructors use (desktop 1280x800, phone 390x844): it loads
without a console error, nothing is wider than the window (no sideways scrolling of the whole page; wide
tables and diagrams scroll in their own boxes), every control is labelled, and a screenshot of it is kept
in ``tests/browser/artifacts/pages/`` to be looked at (issue 19).
"""

from __future__ import annotations

import pytest

from browser_support import ARTIFACTS, painted, wait_js

SIZES = {"1280": (1280, 800), "390": (390, 844)}
#: path, name of the screenshot, what says the page is ready
PAGES = [
    ("/", "home", "document.body.dataset.ready === '1'"),
    ("/playground", "playground", "document.body.dataset.ready === '1'"),
    ("/exercises/exercise_10_10", "exercise-10-10", "document.body.dataset.ready === '1'"),
    ("/exercises/exercise_10_3", "exercise-10-3", "document.body.dataset.ready === '1'"),
    ("/exercises/example_10_6", "example-10-6", "document.body.dataset.ready === '1'"),
    ("/signin", "signin", "document.body.dataset.ready === '1'"),
    ("/instructor", "instructor-signed-out", "document.body.dataset.ready === '1'"),
    ("/no/such/page", "not-found", "document.readyState === 'complete'"),
]
OUT = ARTIFACTS / "pages"


@pytest.mark.parametrize("size", list(SIZES))
@pytest.mark.parametrize("path, name, ready", PAGES, ids=[p[1] for p in PAGES])
def test_every_page_at_both_sizes(browser, server, path, name, ready, size):
    w, h = SIZES[size]
    ctx = browser.new_context(viewport={"width": w, "height": h})
    page = ctx.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(f"{server}{path}")
        wait_js(page, ready, timeout=30_000)
        painted(page)
        # the page itself never scrolls sideways (wide content scrolls inside its own box)
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= w, (path, size, width)
        # every form control has a label (or an aria-label)
        unlabelled = page.evaluate("""[...document.querySelectorAll('input:not([type=hidden]), select, textarea')]
            .filter(e => !e.closest('[hidden]') && e.offsetParent !== null)
            .filter(e => !(e.labels && e.labels.length) && !e.getAttribute('aria-label')
                         && !e.getAttribute('aria-labelledby') && !e.closest('label'))
            .map(e => e.id || e.name || e.outerHTML.slice(0, 80))""")
        assert unlabelled == [], (path, unlabelled)
        OUT.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(OUT / f"{name}-{size}.png"), full_page=True)
        expected = ["status of 404"] if name == "not-found" else []  # Chromium logs the page's own 404
        unexpected = [e for e in errors if not any(x in e for x in expected)]
        assert not unexpected, (path, unexpected)
    finally:
        ctx.close()
