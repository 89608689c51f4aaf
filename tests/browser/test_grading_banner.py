"""Grading fails closed, in the browser: a server without bubblewrap shows every page a banner that
says why, and the exercise page's Run answers with the server's 503 reason instead of a score."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from browser_support import ARTIFACTS, _require_browser, run_server
from test_api_support import path_without_bwrap

EX = "exercise_10_10"


@pytest.fixture(scope="module")
def server_without_bwrap():
    _require_browser()
    bindir = Path(tempfile.mkdtemp(prefix="lab-nobwrap-"))
    try:
        with run_server(PATH=path_without_bwrap(bindir), LAB_SANDBOX_LEVEL="bubblewrap") as url:
            yield url
    finally:
        shutil.rmtree(bindir, ignore_errors=True)


@pytest.mark.parametrize("path", ["/", f"/exercises/{EX}", "/playground"])
def test_every_page_shows_why_grading_is_unavailable(server_without_bwrap, page, path):
    page.goto(server_without_bwrap + path)
    banner = page.locator("#service-banner")
    banner.wait_for(state="visible", timeout=30_000)
    text = banner.inner_text()
    assert "Grading is unavailable on this server" in text and "bwrap is not on PATH" in text, text
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"banner{path.replace('/', '_') or '_home'}.png"))


def test_run_on_the_exercise_page_gets_the_reason_not_a_score(server_without_bwrap, page):
    page.goto(f"{server_without_bwrap}/exercises/{EX}")
    page.locator("#run-checks").wait_for(state="visible", timeout=30_000)
    page.click("#run-checks")
    box = page.locator("#action-error")
    box.wait_for(state="visible", timeout=30_000)
    assert "grading is unavailable" in box.inner_text().lower(), box.inner_text()
    assert page.locator("#report .score, .report-score").count() == 0
    page.screenshot(path=str(ARTIFACTS / "banner_run_refused.png"), full_page=False)
