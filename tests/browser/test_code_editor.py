"""The exercise page's code editor is CodeMirror 6, served from /static/vendor/codemirror/ (no CDN).

Typing, auto-indent, bracket closing, the error line marked after a grading, long lines scrolling
instead of wrapping, the drag handle for its height; screenshots at a desktop and a phone size.
"""

from __future__ import annotations

from browser_support import painted, wait_js

EXERCISE = "exercise_10_10"
#: Runs, then raises in beta on line 9: a visible check's message names the line.
RAISES = '''import math


def alpha(x, xd):
    return 1.0


def beta(x, xd):
    return {"f": 5.0 * x * xd - 12.0}["g"]


def gains():
    return 20.0, 2.0 * math.sqrt(20.0)
'''
RAISES_LINE = 9
#: Does not even compile: the load error names line 4.
SYNTAX_ERROR = "import math\n\n\ndef alpha(x, xd)\n    return 1.0\n"
LONG = "def gains():\n    return 20.0, " + " + ".join(["0.0"] * 120) + "  # a very long line\n"
GRADE_TIMEOUT_MS = 150_000


def _open(page, server):
    page.goto(f"{server}/exercises/{EXERCISE}")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)


def _code(page) -> str:
    return page.evaluate("window.labExercise.editor.value")


def _run(page) -> None:
    before = int(page.evaluate("Number(document.body.dataset.graded || 0)"))
    page.click("#run-checks")
    wait_js(page, f"Number(document.body.dataset.graded || 0) > {before}", timeout=GRADE_TIMEOUT_MS)


def test_editor_is_codemirror_and_indents(page, server):
    _open(page, server)
    assert page.locator("#editor .cm-editor").count() == 1
    assert page.locator("#editor textarea").count() == 0  # the plain box of the first moments is gone
    # the editable element keeps the old textarea's id (the skip link's target) and label
    content = page.locator("#code")
    assert content.get_attribute("class").split()[0] == "cm-content"
    assert content.get_attribute("aria-label").startswith("Python code for Exercise 10.10")
    assert content.get_attribute("aria-describedby") == "code-help"
    # served by the app itself, as an ES module
    mods = page.evaluate("performance.getEntriesByType('resource').map(e => new URL(e.name).pathname)")
    assert "/static/vendor/codemirror/codemirror.min.js" in mods

    page.evaluate("window.labExercise.editor.value = ''")
    page.focus("#code")
    page.keyboard.type("def f(x):")
    page.keyboard.press("Enter")
    assert _code(page) == "def f(x):\n    "  # one level (4 spaces) in after the colon
    page.keyboard.type("return g(x")  # the bracket closes by itself ...
    assert _code(page) == "def f(x):\n    return g(x)"
    page.keyboard.type(")")  # ... and typing it steps over it
    assert _code(page) == "def f(x):\n    return g(x)"
    assert page.locator("#editor .cm-matchingBracket").count() == 2
    page.keyboard.press("Enter")
    page.keyboard.type("if x:")
    page.keyboard.press("Enter")
    page.keyboard.type("pass")
    assert _code(page).endswith("\n    if x:\n        pass")
    # the Python highlighting: keywords and the defined function's name
    assert page.locator("#editor .cm-line .tok-kw").count() >= 3
    assert page.locator("#editor .cm-line .tok-fn").inner_text() == "f"
    # Escape, then Tab, leaves the editor (Tab alone indents)
    page.keyboard.press("Escape")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "run-checks"
    # the draft is saved in the browser as before
    wait_js(page, f"localStorage.getItem('lab.code.{EXERCISE}') === window.labExercise.editor.value")
    page.evaluate(f"localStorage.removeItem('lab.code.{EXERCISE}')")
    assert not page.console_errors, page.console_errors


def test_long_lines_scroll_and_the_editor_resizes(page, server):
    _open(page, server)
    page.fill("#code", LONG)
    assert _code(page) == LONG
    scroller = "document.querySelector('#editor .cm-scroller')"
    sw, cw = page.evaluate(f"[{scroller}.scrollWidth, {scroller}.clientWidth]")
    assert sw > cw + 200, (sw, cw)  # the long line scrolls sideways ...
    assert page.locator("#editor .cm-lineWrapping").count() == 0  # ... it is not wrapped
    assert page.locator("#editor .cm-line").count() == 3  # three lines on screen, not more
    assert page.evaluate("document.documentElement.scrollWidth") <= 1280  # and the page does not widen

    # the bar under the editor drags its height, within bounds; the height is remembered
    box = page.locator("#editor").bounding_box()
    bar = page.locator("#editor .editor-resize").bounding_box()
    x, y = bar["x"] + bar["width"] / 2, bar["y"] + bar["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x, y + 120, steps=5)
    page.mouse.up()
    taller = page.locator("#editor").bounding_box()["height"]
    assert abs(taller - (box["height"] + 120)) < 3, (box["height"], taller)
    # the bar is now 120 px lower, maybe below the window: bring it into view and find it again
    page.locator("#editor .editor-resize").scroll_into_view_if_needed()
    bar = page.locator("#editor .editor-resize").bounding_box()
    x, y = bar["x"] + bar["width"] / 2, bar["y"] + bar["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x, y - 600, steps=5)  # past the minimum
    page.mouse.up()
    assert 150 <= page.locator("#editor").bounding_box()["height"] <= 170  # the minimum, ~160 px
    assert float(page.evaluate("localStorage.getItem('lab.editor.height')")) < 171
    page.dblclick("#editor .editor-resize")  # back to the default height
    assert abs(page.locator("#editor").bounding_box()["height"] - box["height"]) < 2
    page.evaluate(f"localStorage.removeItem('lab.code.{EXERCISE}')")
    assert not page.console_errors, page.console_errors


def test_error_line_marked_after_a_run(page, server, artifacts):
    _open(page, server)
    page.fill("#code", RAISES)
    assert _code(page) == RAISES
    _run(page)
    assert f"line {RAISES_LINE}" in page.inner_text("#report")
    marked = page.locator("#editor .cm-line.cm-error-line")
    assert marked.count() == 1 and "return {" in marked.inner_text()
    assert page.inner_text("#editor .cm-lineNumbers .cm-error-gutter") == str(RAISES_LINE)
    # screenshots with code loaded and the line marked: desktop and phone
    page.locator("#code-box").scroll_into_view_if_needed()
    painted(page)
    page.screenshot(path=str(artifacts / "editor-error-line-1280.png"))
    page.set_viewport_size({"width": 390, "height": 844})
    painted(page)
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
    page.locator("#code-box").scroll_into_view_if_needed()
    page.screenshot(path=str(artifacts / "editor-error-line-390.png"))
    page.screenshot(path=str(artifacts / "editor-error-line-390-full.png"), full_page=True)
    page.set_viewport_size({"width": 1280, "height": 800})
    # the next edit clears the mark
    page.focus("#code")
    page.keyboard.press("End")
    page.keyboard.type(" ")
    assert marked.count() == 0 and page.locator("#editor .cm-error-gutter").count() == 0

    # a file that does not compile: the load error names its line, and that line is marked
    page.fill("#code", SYNTAX_ERROR)
    _run(page)
    assert page.locator("#report .errorbox").count() == 1
    assert "line 4" in page.inner_text("#report")
    assert page.locator("#editor .cm-line.cm-error-line").inner_text() == "def alpha(x, xd)"
    # a run clears the mark when it starts; its report sets the line it names
    page.fill("#code", RAISES)
    page.evaluate("window.labExercise.editor.markError(4)")
    assert page.inner_text("#editor .cm-error-gutter") == "4"
    page.click("#run-checks")
    assert page.evaluate("document.querySelectorAll('#editor .cm-error-line').length") == 0
    wait_js(page, "document.body.dataset.graded === '3'", timeout=GRADE_TIMEOUT_MS)
    assert page.inner_text("#editor .cm-error-gutter") == str(RAISES_LINE)
    page.evaluate(f"localStorage.removeItem('lab.code.{EXERCISE}')")
    assert not page.console_errors, page.console_errors
