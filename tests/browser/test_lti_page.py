"""The instructor page's LMS (LTI 1.3) section in a real browser, against a real server and the loopback platform
of tests/test_lti.py: the tool's values to paste, registering a platform (a wrong field is marked next to it),
a launched student's score that the LMS refuses, retried from the page once it accepts, and removing the platform.
"""

from __future__ import annotations

from typing import Iterator
from urllib.parse import parse_qs, urlsplit

import httpx
import pytest

from browser_support import INSTRUCTOR_TOKEN, _require_browser, run_server
from test_lti import EX, Platform, resource_link


@pytest.fixture(scope="module")
def lti_server() -> Iterator[str]:
    """A server of its own: the launched student and the platform stay out of the other pages' tests."""
    _require_browser()
    with run_server() as url:
        yield url


@pytest.fixture(scope="module")
def platform(lti_server) -> Iterator[Platform]:
    p = Platform()
    p.tool_jwks = lambda: httpx.get(f"{lti_server}/lti/jwks", timeout=30).json()
    yield p
    p.close()


def _launch_and_submit(server: str, platform: Platform) -> None:
    """A student launches resource link 1 from the platform (as a browser would) and submits."""
    with httpx.Client(base_url=server, timeout=120) as browser:
        r = browser.get("/lti/login", params={"iss": platform.issuer, "login_hint": "u1",
                                              "target_link_uri": f"{server}/exercises/{EX}"})
        assert r.status_code == 302, r.text
        q = {k: v[0] for k, v in parse_qs(urlsplit(r.headers["location"]).query).items()}
        token = platform.id_token(q["nonce"], sub="browser-student", **resource_link(1, platform=platform))
        r = browser.post("/lti/launch", data={"id_token": token, "state": q["state"]})
        assert r.status_code == 303 and r.headers["location"] == f"/exercises/{EX}", r.text
        me = browser.get("/api/auth/me").json()
        r = browser.post(f"/api/exercises/{EX}/submissions", json={"source": "x = 1\n"},
                         headers={"X-CSRF-Token": me["csrf_token"]})
        assert r.status_code == 201, r.text


def test_instructor_registers_an_lms_and_retries_a_refused_score(page, lti_server, platform, artifacts):
    page.goto(f"{lti_server}/instructor")
    page.wait_for_selector("body[data-ready='1']")
    page.fill("#token", INSTRUCTOR_TOKEN)
    page.click("#login-btn")
    page.wait_for_selector("body[data-lti-ready='1']", timeout=30_000)
    tool = page.inner_text("#lti-tool")
    assert "Login (OIDC initiation) URL" in tool and "Deep-linking URL" in tool
    assert page.locator(f"#lti-tool input[value='{lti_server}/lti/login']").count() == 1
    assert page.locator(f"#lti-tool input[value='{lti_server}/lti/jwks']").count() == 1
    assert "No LMS registered yet" in page.inner_text("#lti-platforms")

    # a wrong URL is marked next to its field; corrected, the platform is registered
    page.click("#lti-details summary")
    for name, value in platform.registration.items():
        page.fill(f"#lti-{name}", value)
    page.fill("#lti-key_set_url", "ftp://nowhere/jwks")
    page.click("#lti-register")
    page.wait_for_selector("[data-field='lti-key_set_url'].invalid")
    assert "http(s) URL" in page.inner_text("#err-lti-key_set_url")
    page.fill("#lti-key_set_url", platform.registration["key_set_url"])
    page.click("#lti-register")
    page.wait_for_selector("#lti-platforms [data-platform]")
    assert platform.issuer in page.inner_text("#lti-platforms")
    assert page.locator("[data-field='lti-key_set_url'].invalid").count() == 0

    # the LMS refuses the score: failed at once, shown with the reason; retried once it accepts
    platform.scores_refused = True
    _launch_and_submit(lti_server, platform)
    for _ in range(100):
        page.click("#lti-passback-refresh")
        if page.locator("#lti-passback tr[data-status='failed']").count():
            break
        page.wait_for_timeout(200)
    row = page.locator("#lti-passback tr[data-status='failed']")
    assert row.count() == 1 and "the line item is closed" in row.inner_text()
    page.screenshot(path=str(artifacts / "instructor-lti-1280.png"), full_page=True)
    platform.scores_refused = False
    row.locator("button", has_text="Retry").click()
    for _ in range(100):
        page.click("#lti-passback-refresh")
        if page.locator("#lti-passback tr[data-status='sent']").count():
            break
        page.wait_for_timeout(200)
    assert page.locator("#lti-passback tr[data-status='sent']").count() == 1
    assert platform.scores and platform.scores[-1]["userId"] == "browser-student"

    # removing the platform (after the confirmation) empties the list
    page.once("dialog", lambda d: d.accept())
    page.click("#lti-platforms button:has-text('Remove')")
    page.wait_for_selector("#lti-platforms >> text=No LMS registered yet")
    # (Chromium logs the deliberately refused registration's 422 as a failed load)
    assert [e for e in page.console_errors if "status of 422" not in e] == [], page.console_errors
